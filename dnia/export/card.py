"""The dataset card (``README.md``) of an ``hf`` export, filled from the data.

The template is ``cards/dataset_card.md`` (stdlib :class:`string.Template`,
``$name`` placeholders).  Every figure in it (counts per LU/VU and label,
durations, levels, cue statistics, rows per config and split) is computed here
from the tables being exported; the YAML front matter carries the ``configs:``
block ``datasets`` reads (``data_files`` per split, default config ``clips``)
and no ``dataset_info`` (a partial one fails to load).
"""

from __future__ import annotations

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
from dnia.export.common import concat_splits, uncertainty_names
from dnia.schema import LETTERS

TEMPLATE_NAME = "dataset_card.md"


def template_path() -> Path:
    """The card template: ``dnia/cards/`` in a wheel, ``cards/`` in a source checkout."""
    packaged = Path(str(resources.files("dnia") / "cards" / TEMPLATE_NAME))
    if packaged.is_file():
        return packaged
    here = Path(__file__).resolve().parent.parent.parent / "cards" / TEMPLATE_NAME
    if here.is_file():
        return here
    raise DniaError(
        f"the dataset card template {TEMPLATE_NAME} is not installed (looked in {packaged} "
        f"and {here}); reinstall dnia"
    )


def front_matter(data_files: Mapping[str, Mapping[str, str]], n_clips: int) -> str:
    """The card's YAML metadata (without the ``---`` fences).

    Parameters
    ----------
    data_files:
        Config -> split -> path pattern relative to the export folder.
    n_clips:
        Number of clips (for ``size_categories``).
    """
    import yaml

    configs = []
    for name, splits in data_files.items():
        entry: dict[str, Any] = {"config_name": name}
        if name == "clips":
            entry["default"] = True
        entry["data_files"] = [{"split": s, "path": p} for s, p in splits.items()]
        configs.append(entry)
    meta = {
        "license": "apache-2.0",
        "language": ["en"],
        "pretty_name": "DNIA: Disfluent Navigational Instruction Audio",
        "size_categories": [_size_category(n_clips)],
        "task_categories": ["multiple-choice", "audio-classification"],
        "tags": [
            "speech",
            "disfluency",
            "uncertainty",
            "prosody",
            "robot-navigation",
            "human-robot-interaction",
        ],
        "configs": configs,
    }
    return yaml.safe_dump(meta, sort_keys=False, allow_unicode=True, width=100).strip()


def _size_category(n: int) -> str:
    if n < 1000:
        return "n<1K"
    if n < 10_000:
        return "1K<n<10K"
    return "10K<n<100K"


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
    """Rows per config and split, and the columns of each config."""
    lines = ["| config | rows per split | columns |", "| --- | --- | --- |"]
    for name, b in built.items():
        rows = ", ".join(f"{s}: {t.num_rows}" for s, t in b.splits.items())
        cols = ", ".join(f"`{c}`" for c in next(iter(b.splits.values())).column_names)
        lines.append(f"| {name}{' (default)' if name == 'clips' else ''} | {rows} | {cols} |")
    return "\n".join(lines)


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
        "positive probability; where vote counts were supplied it is the normalised counts. "
        f"`label_source` says which, here: {listed}."
    )


def render(
    built: Mapping[str, Any],
    data_files: Mapping[str, Mapping[str, str]],
    *,
    load_path: str = "dnia",
) -> str:
    """The card's Markdown for the configs in ``built`` written to ``data_files``."""
    from dnia.loader import CITATION

    clips = concat_splits(built["clips"])
    kinds = Counter(uncertainty_names(clips.column("uncertainty").to_pylist()))
    extra = (
        ", `cue_text` (the cue block the prompts embed)" if "cue_text" in clips.column_names else ""
    )
    values = {
        "front_matter": front_matter(data_files, clips.num_rows),
        "toolkit_version": __version__,
        "n_clips": clips.num_rows,
        "n_lu": kinds.get("LU", 0),
        "n_vu": kinds.get("VU", 0),
        "load_path": load_path,
        "configs_table": configs_table(built),
        "splits_text": splits_text(built["clips"]),
        "clips_extra": extra,
        "label_table": label_table(clips),
        "audio_text": audio_text(clips),
        "peak_text": peak_text(clips),
        "cue_text": cue_text(built),
        "label_source_text": label_source_text(clips),
        "citation": CITATION,
    }
    text = template_path().read_text(encoding="utf-8")
    try:
        return Template(text).substitute(values)
    except (KeyError, ValueError) as exc:
        raise DniaError(
            f"{template_path()}: bad placeholder in the card template ({exc})"
        ) from None
