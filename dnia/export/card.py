"""The dataset card (``README.md``) of an ``hf`` export, filled from the data.

What the export holds decides what the card says about it, and that is told
from the data, never from a marker a copy could lose or keep wrongly
(:func:`dnia.export.card_origin.identify`):

``release``
    Every clip's annotation row matches the pinned DNIA release row by row
    (the ``annotation_sha256`` column of the release manifest that ships with
    the toolkit, ``data_manifest.csv``; the hash is
    :meth:`dnia.sources.ClipRecord.content_sha256`) and no clip's audio is the
    embedded sample's synthetic speech.  Only then does the card describe the
    real DNIA (its speakers, consent, curators).
``sample``
    Every clip's annotation row matches the embedded sample's own
    (``dnia/sample/``, synthetic espeak-ng speech).  The card says so from the
    title on, and takes the synthesis facts (espeak-ng version, voices, the
    cues put in and their times) from the sample's ``ground_truth.csv``.
``other``
    Anything else (an early or edited release, a mix, a user's own
    recordings): "a dataset in the DNIA layout", described neutrally with its
    counts and how many rows match either, ``license: unknown``, and a request
    to fill in source, speakers, consent and licence.  A clip whose audio
    bytes are the sample's is named as synthetic.

Templates: ``cards/dataset_card.md`` is the card's skeleton (the shared
sections) and ``cards/origin_<kind>.md`` holds each origin's own sections
(title, intro, description, uses, creation, bias, privacy, licence) between
``<!-- section: NAME -->`` lines; both are :class:`string.Template` text with
``$name`` placeholders.  Every figure (counts per LU/VU and label, durations,
levels, cue statistics, rows per config and split) is computed here from the
tables being exported, and each config's columns are listed with their
feature and the description and unit their Arrow field metadata carries
(:mod:`dnia.schema`).

The YAML front matter (:mod:`dnia.export.card_meta`) carries what the Hub's own
cards carry: ``pretty_name``, ``license``, ``language``, the creators,
``multilinguality``, ``size_categories``, ``source_datasets``, the task
categories and ids, the ``configs:`` block ``datasets`` reads (``data_files``
per split, default config ``clips``) and a complete ``dataset_info`` per
config: the features read from the exported tables' schemas (so they follow
:func:`dnia.tables.hf_features`), the rows and in-memory bytes per split,
the Parquet bytes (``download_size``) and ``dataset_size``.  ``datasets``
checks the rows per split against the data when it loads the folder.
"""

from __future__ import annotations

import re
import statistics
from collections import Counter
from collections.abc import Mapping, Sequence
from importlib import resources
from pathlib import Path
from string import Template
from typing import Any

import pyarrow as pa

from dnia import __version__
from dnia.errors import DniaError
from dnia.export.built import concat_splits, uncertainty_names
from dnia.export.card_meta import dataset_infos, front_matter, metadata
from dnia.export.card_origin import (
    ORIGINS,
    OTHER,
    RELEASE,
    SAMPLE,
    Origin,
    cue_list,
    identify,
    join_words,
    match_text,
    release_audio_text,
    sample_ground_truth,
    votes_text,
)
from dnia.export.card_votes import agreement_text
from dnia.loader import CITATION
from dnia.vocabulary import LETTERS

__all__ = [
    "ORIGINS",
    "OTHER",
    "RELEASE",
    "SAMPLE",
    "Origin",
    "dataset_infos",
    "front_matter",
    "identify",
    "metadata",
    "read_sections",
    "render",
]

TEMPLATE_NAME = "dataset_card.md"

#: The sections every ``cards/origin_<kind>.md`` must hold.
SECTIONS: tuple[str, ...] = (
    "title",
    "intro",
    "description",
    "uses",
    "answer_meaning",
    "creation",
    "bias",
    "privacy",
    "citation_note",
    "license",
)

_SECTION_LINE = re.compile(r"^<!-- section: ([a-z_]+) -->[ \t]*\n", re.MULTILINE)


def template_path(name: str = TEMPLATE_NAME) -> Path:
    """A card template: ``dnia/cards/`` in a wheel, ``cards/`` in a source checkout."""
    packaged = Path(str(resources.files("dnia") / "cards" / name))
    if packaged.is_file():
        return packaged
    here = Path(__file__).resolve().parent.parent.parent / "cards" / name
    if here.is_file():
        return here
    raise DniaError(
        f"the dataset card template {name} is not installed (looked in {packaged} "
        f"and {here}); reinstall dnia"
    )


def origin_template(kind: str) -> Path:
    """The template of an origin's own sections, ``cards/origin_<kind>.md``."""
    if kind not in ORIGINS:
        raise DniaError(f"unknown card origin {kind!r}; expected one of {', '.join(ORIGINS)}")
    return template_path(f"origin_{kind}.md")


def read_sections(path: Path) -> dict[str, str]:
    """The ``<!-- section: NAME -->`` sections of an origin template, by name.

    Text before the first section line is the file's own note and is dropped;
    each section runs to the next section line, surrounding blank lines removed.

    Raises
    ------
    DniaError
        When a section of :data:`SECTIONS` is missing, doubled or unknown.
    """
    parts = _SECTION_LINE.split(path.read_text(encoding="utf-8"))
    sections: dict[str, str] = {}
    for name, text in zip(parts[1::2], parts[2::2]):
        if name not in SECTIONS:
            raise DniaError(f"{path}: unknown section {name!r}; the sections are {SECTIONS}")
        if name in sections:
            raise DniaError(f"{path}: section {name!r} appears twice")
        sections[name] = text.strip()
    missing = [s for s in SECTIONS if s not in sections]
    if missing:
        raise DniaError(f"{path}: lacks the section(s) {', '.join(missing)}")
    return sections


def origin_values(origin: Origin, clips: pa.Table) -> dict[str, str]:
    """The placeholders of the origin templates, computed from ``origin`` and the clips."""
    # deferred: the dnia.download package loads dnia.ingest and the transfer code (tqdm)
    from dnia.download.settings import ANNOTATION_COMMIT, ANNOTATION_PATH, ANNOTATION_REPO

    ids = clips.column("clip_id").to_pylist()
    n_audio = sum(1 for s in clips.column("audio_sha256").to_pylist() if s is not None)
    values = {
        "release_repo": ANNOTATION_REPO,
        "release_commit": ANNOTATION_COMMIT,
        "release_path": ANNOTATION_PATH,
        "release_total": str(origin.release_total),
        "levels_text": levels_text(clips),
        "votes_text": votes_text(clips),
        "match_text": match_text(origin),
        "audio_origin_text": release_audio_text(clips),
    }
    truth = sample_ground_truth(ids) if origin.kind == SAMPLE else []
    values["espeak_versions"] = join_words(sorted({r["espeak_ng"] for r in truth})) or "(unknown)"
    values["voices"] = (
        join_words([f"`{v}`" for v in sorted({r["voice"] for r in truth})]) or "(unknown)"
    )
    values["cue_list"] = cue_list(truth)
    synthetic = len(origin.synthetic_audio)
    if not n_audio:
        values["sample_audio_text"] = "No clip has audio in this export."
    elif synthetic == n_audio:
        values["sample_audio_text"] = (
            f"All {synthetic} clips with audio are byte-identical to the synthetic clips "
            "the toolkit ships."
        )
    else:
        values["sample_audio_text"] = (
            f"{synthetic} of the {n_audio} clips with audio are byte-identical to the "
            f"synthetic clips the toolkit ships; the audio of the other {n_audio - synthetic} "
            "was changed or replaced after synthesis (dnia cannot tell how)."
        )
    return values


def label_table(clips: pa.Table) -> str:
    """The paper's "Human Choices Distribution" table, from the ``answer`` column."""
    answers = clips.column("answer").to_pylist()
    kinds = uncertainty_names(clips.column("uncertainty").to_pylist())
    rows = [("Total", Counter(answers))]
    for kind in ("LU", "VU"):
        rows.append((kind, Counter(a for a, k in zip(answers, kinds) if k == kind)))
    head = "| | " + " | ".join(LETTERS) + " | total |"
    rule = "| --- |" + " ---: |" * (len(LETTERS) + 1)
    body = [
        f"| {label} | " + " | ".join(str(c.get(x, 0)) for x in LETTERS) + f" | {sum(c.values())} |"
        for label, c in rows
    ]
    return "\n".join([head, rule, *body])


def _fmt_s(x: float) -> str:
    return f"{x:.1f} s"


def audio_text(clips: pa.Table) -> str:
    """Durations, rates and channels of the clips with audio."""
    n = clips.num_rows
    durations = [d for d in clips.column("duration_s").to_pylist() if d is not None]
    if not durations:
        return f"none of the {n} clips has audio in this export."
    rates = sorted({r for r in clips.column("sample_rate").to_pylist() if r is not None})
    channels = sorted({c for c in clips.column("channels").to_pylist() if c is not None})
    total = sum(durations)
    parts = [
        f"{len(durations)} of {n} clips have audio, {total / 60:.1f} minutes in all",
        f"durations {_fmt_s(min(durations))} to {_fmt_s(max(durations))} "
        f"(mean {_fmt_s(statistics.fmean(durations))}, "
        f"median {_fmt_s(statistics.median(durations))})",
        "sample rate " + ", ".join(f"{r} Hz" for r in rates),
        "channels " + ", ".join(str(c) for c in channels),
    ]
    return "; ".join(parts) + "."


def peak_text(clips: pa.Table) -> str:
    """What the exported audio's peak levels say about the -2 dB normalisation claim."""
    peaks = [p for p in clips.column("peak_dbfs").to_pylist() if p is not None]
    if not peaks:
        return "this export holds no audio to check that claim against."
    near = sum(1 for p in peaks if abs(p + 2.0) <= 0.1)
    return (
        f"in this export the clips' peaks range from {min(peaks):.1f} to {max(peaks):.1f} dBFS "
        f"and {near} of {len(peaks)} are within 0.1 dB of -2 dBFS, so check `peak_dbfs` "
        "before relying on levels."
    )


def cue_text(built: Mapping[str, Any]) -> str:
    """Statistics of the cue tables being exported (or how to compute them)."""
    parts = []
    if "cues" in built:
        cues = concat_splits(built["cues"])
        n = cues.num_rows
        loud = sum(1 for t in cues.column("loudness_time").to_pylist() if t is not None)
        pitch = sum(1 for t in cues.column("pitch_time").to_pylist() if t is not None)
        th_l = sorted(set(cues.column("loudness_threshold").to_pylist()))
        th_p = sorted(set(cues.column("pitch_threshold_hz").to_pylist()))
        edge = sorted(set(cues.column("edge_exclusion_s").to_pylist()))
        parts.append(
            f"Vocal cues (Algorithm 1, loudness threshold {_join(th_l)}, pitch threshold "
            f"{_join(th_p)} Hz, changes in the first and last {_join(edge)} s ignored): "
            f"{loud} of {n} clips have a large loudness change, {pitch} of {n} a large "
            "pitch change."
        )
    if "segments" in built:
        seg = concat_splits(built["segments"])
        per_clip = Counter(seg.column("clip_id").to_pylist())
        long_ = sum(1 for v in seg.column("is_long").to_pylist() if v)
        durs = seg.column("duration_s").to_pylist()
        if per_clip:
            parts.append(
                f"Sub-instructions: {seg.num_rows} in {len(per_clip)} clips "
                f"({statistics.fmean(per_clip.values()):.1f} per clip), "
                f"{long_} marked long; durations {min(durs):.2f} to {max(durs):.2f} s."
            )
    if "words" in built:
        words = concat_splits(built["words"])
        status = Counter(words.column("status").to_pylist())
        parts.append(
            f"Words: {words.num_rows} ("
            + ", ".join(f"{status.get(s, 0)} {s}" for s in ("aligned", "interpolated", "missing"))
            + ")."
        )
    if not parts:
        return (
            "No derived tables were exported (the source root had none): compute the word "
            "alignment and the vocal cues with `dnia precompute-cues ROOT` and export again."
        )
    return "\n\n".join(parts)


def _join(values: Sequence[Any]) -> str:
    return ", ".join(f"{v:g}" for v in values) if values else "n/a"


def configs_table(built: Mapping[str, Any]) -> str:
    """Rows per config and split, and how many columns each config has."""
    lines = ["| config | rows per split | columns |", "| --- | --- | ---: |"]
    for name, b in built.items():
        rows = ", ".join(f"{s}: {t.num_rows}" for s, t in b.splits.items())
        cols = next(iter(b.splits.values())).num_columns
        lines.append(f"| {name}{' (default)' if name == 'clips' else ''} | {rows} | {cols} |")
    return "\n".join(lines)


def feature_text(feature: Any) -> str:
    """A ``datasets`` feature in a few words (``class label: LU, VU``, ``list of float64``)."""
    import datasets  # deferred: datasets

    if isinstance(feature, datasets.ClassLabel):
        return "class label: " + ", ".join(f"{i} = {n}" for i, n in enumerate(feature.names))
    if isinstance(feature, datasets.Audio):
        return "audio" + (", not decoded" if not feature.decode else "")
    if isinstance(feature, datasets.Value):
        return feature.dtype
    inner = getattr(feature, "feature", None)
    if inner is not None:
        return f"list of {feature_text(inner)}"
    if isinstance(feature, list | tuple) and feature:
        return f"list of {feature_text(feature[0])}"
    if isinstance(feature, dict):
        return "struct"
    return type(feature).__name__


#: What the embedded sample's card adds to its label columns: its labels are the
#: synthetic ground truth, not a person's choice (``dnia/sample/ground_truth.csv``).
SAMPLE_COLUMNS: dict[str, str] = {
    name: "On this sample: the ground truth its synthetic speech was made to match "
    "(ground_truth.csv), not a person's choice."
    for name in ("answer", "label", "label_distribution")
}


def columns_text(built: Mapping[str, Any], notes: Mapping[str, str] | None = None) -> str:
    """Every config's columns: feature and description (with unit) from the tables' schemas.

    The descriptions are the Arrow field metadata (``description``, ``unit``)
    the toolkit's tables carry (:mod:`dnia.schema`), followed by the column's
    note in ``notes`` where it has one (:data:`SAMPLE_COLUMNS` on the sample's
    card); a column without a description is listed with its feature only.
    """
    blocks = []
    for name, b in built.items():
        schema = next(iter(b.splits.values())).schema
        features = b.features
        lines = [f"**{name}**", "", "| column | feature | description |", "| --- | --- | --- |"]
        for f in schema:
            meta = f.metadata or {}
            desc = meta.get(b"description", b"").decode("utf-8")
            unit = meta.get(b"unit", b"").decode("utf-8")
            if unit:
                desc = f"{desc} Unit: {unit}." if desc else f"Unit: {unit}."
            if (notes or {}).get(f.name):
                desc = f"{desc} {notes[f.name]}" if desc else notes[f.name]
            desc = desc.replace("|", "\\|")
            lines.append(f"| `{f.name}` | {feature_text(features[f.name])} | {desc} |")
        blocks.append("\n".join(lines))
    return "\n\n".join(blocks)


def splits_text(clips_built: Any) -> str:
    splits = list(clips_built.splits)
    if splits == ["train"] and all(
        v is None for v in clips_built.splits["train"].column("split").to_pylist()
    ):
        return (
            "The source root had no splits table, so every clip is in the single split "
            "`train` (the name `datasets` gives a data set without declared splits; the "
            "paper evaluates on all clips). `dnia split ROOT` cuts reproducible stratified "
            "splits."
        )
    return "Splits (from `dnia split`): " + ", ".join(
        f"`{s}` {t.num_rows} clips" for s, t in clips_built.splits.items()
    )


def label_source_text(clips: pa.Table) -> str:
    sources = Counter(clips.column("label_source").to_pylist())
    listed = "; ".join(f"{n} clips: `{s}`" for s, n in sources.most_common())
    return (
        "Where only the majority label is known, `label_distribution` is a smoothed one-hot "
        "(1 - eps on the label, eps/4 on each other option) so that every option keeps a "
        "positive probability; where listeners' votes were supplied it is the normalised counts "
        "(smoothed the same way where an option got no vote) or their Dawid-Skene posterior. "
        f"`label_source` says which, here: {listed}."
    )


def levels_text(clips: pa.Table) -> str:
    """The clips' sample peaks (dBFS), and how many are at full scale."""
    peaks = [p for p in clips.column("peak_dbfs").to_pylist() if p is not None]
    if not peaks:
        return "this export holds no audio."
    full = sum(1 for p in peaks if p >= -0.1)
    return (
        f"the clips' sample peaks range from {min(peaks):.1f} to {max(peaks):.1f} dBFS, "
        f"{full} of {len(peaks)} within 0.1 dB of full scale; check `peak_dbfs` before "
        "relying on levels."
    )


def render(
    built: Mapping[str, Any],
    data_files: Mapping[str, Mapping[str, str]],
    *,
    load_path: str = "dnia",
    folder: str | Path | None = None,
) -> str:
    """The card's Markdown for the configs in ``built`` written to ``data_files``.

    Parameters
    ----------
    built:
        Config name -> the built config being exported.
    data_files:
        Config -> split -> path pattern relative to the export folder.
    load_path:
        The name the card's examples load the folder by.
    folder:
        The (staged) export folder, where its Parquet files are already
        written: ``dataset_info`` then reads their schemas and sizes.

    Raises
    ------
    DniaError
        When a template is missing or holds a bad placeholder or section.
    """

    clips = concat_splits(built["clips"])
    origin = identify(clips)
    kinds = Counter(uncertainty_names(clips.column("uncertainty").to_pylist()))
    values: dict[str, Any] = {
        "toolkit_version": __version__,
        "n_clips": clips.num_rows,
        "n_lu": kinds.get("LU", 0),
        "n_vu": kinds.get("VU", 0),
        "n_audio": sum(1 for s in clips.column("audio_sha256").to_pylist() if s is not None),
        "load_path": load_path,
        "configs_table": configs_table(built),
        "columns_text": columns_text(built, SAMPLE_COLUMNS if origin.kind == SAMPLE else None),
        "splits_text": splits_text(built["clips"]),
        "label_table": label_table(clips),
        "agreement_text": agreement_text(clips),
        "audio_text": audio_text(clips),
        "peak_text": peak_text(clips),
        "cue_text": cue_text(built),
        "label_source_text": label_source_text(clips),
        "citation": CITATION,
        **origin_values(origin, clips),
    }
    own = origin_template(origin.kind)
    for name, text in read_sections(own).items():
        values[name] = _substitute(own, text, values)
    values["front_matter"] = front_matter(
        built, data_files, origin, Path(folder) if folder is not None else None
    )
    skeleton = template_path()
    return _substitute(skeleton, skeleton.read_text(encoding="utf-8"), values)


def _substitute(path: Path, text: str, values: Mapping[str, Any]) -> str:
    try:
        return Template(text).substitute(values)
    except (KeyError, ValueError) as exc:
        raise DniaError(f"{path}: bad placeholder in the card template ({exc})") from None
