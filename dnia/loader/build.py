"""Building one config of one root as Arrow tables with ``datasets`` features (what the cache holds)."""

from __future__ import annotations

import importlib.util
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia.annotate.evidence import label_inputs
from dnia.errors import DependencyError, DniaError, StaleTableError
from dnia.loader.cache import measure_cached
from dnia.loader.configs import CONFIGS, DEFAULT_CONFIG, LONE_SPLIT, SPLIT_ORDER
from dnia.prompting.modes import ablation_modes, parse_modes
from dnia.prompting.prompts import JOIN, SCORING_SYSTEM_PROMPT, build_prompts
from dnia.root import Root, open_root
from dnia.schema import PROMPTS
from dnia.store import check_fresh, read_table
from dnia.tables import hf_features, with_descriptions
from dnia.vocabulary import UNCERTAINTY_TYPES


@dataclass
class BuiltConfig:
    """One config of one root, as Arrow tables ready for ``datasets``.

    Attributes
    ----------
    name:
        The config name.
    splits:
        Split name -> Arrow table whose schema carries the ``datasets``
        features (schema metadata key ``huggingface``).
    messages:
        ``(warning class name, text)`` pairs to show the user.
    audio_sha256:
        Clip id -> sha256 of the audio the tables were built from (None: absent).
    """

    name: str
    splits: dict[str, pa.Table]
    messages: list[tuple[str, str]] = field(default_factory=list)
    audio_sha256: dict[str, str | None] = field(default_factory=dict)

    @property
    def features(self) -> Any:
        import datasets  # deferred: datasets

        first = next(iter(self.splits.values()))
        return datasets.Features.from_arrow_schema(first.schema)


def _split_order(names: Iterable[str]) -> list[str]:
    names = set(names)
    head = [s for s in SPLIT_ORDER if s in names]
    return head + sorted(names - set(head))


def _read_derived(root: Path, name: str, current: Mapping[str, str | None]) -> pa.Table | None:
    """Derived table ``name`` checked fresh against ``current`` audio sha256, or None if absent."""
    path = Root(root).derived(name)
    if not path.is_file():
        return None
    check_fresh(path, current)
    table, _ = read_table(path, name)
    return table


def _splits_of(root: Path, clip_ids: Sequence[str]) -> dict[str, str] | None:
    """Split by clip id from ``derived/splits.parquet``, checked to cover the annotation."""
    from dnia.clips_table import read_splits  # deferred: soundfile via dnia.audio.facts

    path = Root(root).derived("splits")
    if not path.is_file():
        return None
    splits = read_splits(path)
    missing = [c for c in clip_ids if c not in splits]
    extra = sorted(set(splits) - set(clip_ids))
    if missing or extra:
        what = (
            f"assigns no split to {_few(missing)}"
            if missing
            else f"names clips the annotation lacks ({_few(extra)})"
        )
        raise StaleTableError(
            f"{path}: {what}; it was made for another annotation, rerun 'dnia split {root}'"
        )
    return splits


def _few(items: Sequence[str], n: int = 5) -> str:
    items = list(items)
    more = f" and {len(items) - n} more" if len(items) > n else ""
    return ", ".join(items[:n]) + more


def _audio_column(
    root: Path, records: Sequence[Any], facts: Mapping[str, Any], embed: bool
) -> pa.Array:
    r = Root(root)
    values: list[dict[str, Any] | None] = []
    for rec in records:
        if facts.get(rec.clip_id) is None:
            values.append(None)
            continue
        path = r.audio_path(rec)
        if embed:
            try:
                data = path.read_bytes()
            except OSError as exc:
                raise DniaError(f"{path}: cannot read ({exc.strerror or exc})") from None
            values.append({"bytes": data, "path": rec.audio_name})
        else:
            values.append({"bytes": None, "path": str(path.resolve())})
    return pa.array(values, pa.struct([("bytes", pa.binary()), ("path", pa.string())]))


def _uncertainty_index(column: pa.ChunkedArray | pa.Array) -> pa.Array:
    return pa.array(
        [None if v is None else UNCERTAINTY_TYPES.index(v) for v in column.to_pylist()],
        pa.int64(),
    )


def _with_features(columns: Mapping[str, Any], features: Any, table: str) -> pa.Table:
    """A table of ``columns`` with exactly the arrow schema (and metadata) of ``features``.

    Each field carries the description and unit :mod:`dnia.schema` declares
    for it in table ``table`` (``features.arrow_schema`` has no field metadata).
    """
    schema = with_descriptions(features.arrow_schema, table)
    arrays = []
    for f in schema:
        col = columns[f.name]
        if isinstance(col, pa.ChunkedArray):
            col = col.combine_chunks()
        arrays.append(col.cast(f.type))
    return pa.Table.from_arrays(arrays, schema=schema)


def _partition(table: pa.Table, split_of: Mapping[str, str] | None) -> dict[str, pa.Table]:
    """Rows of ``table`` by the split of their ``clip_id`` (all in :data:`LONE_SPLIT` without)."""
    if split_of is None:
        return {LONE_SPLIT: table}
    names = [split_of.get(c) for c in table.column("clip_id").to_pylist()]
    return {
        s: table.filter(pa.array([n == s for n in names], pa.bool_()))
        for s in _split_order(split_of.values())
    }


def build_config(
    root: str | os.PathLike,
    name: str = DEFAULT_CONFIG,
    *,
    embed_audio: bool = False,
    votes_path: str | os.PathLike | None = None,
    prompt_modes: Sequence[str] | None = None,
    jobs: int | None = 1,
    cache: Path | None = None,
    rho: str = "votes",
    keep_unheard: bool = False,
) -> BuiltConfig:
    """Build config ``name`` of the DNIA root ``root`` as Arrow tables (no ``datasets`` cache).

    This is what :func:`load_dataset` caches and what ``dnia export`` writes.
    The label distributions come from ``votes_path`` (a votes CSV) if given,
    else from the root's own ``votes/``, by the rule ``rho`` (``"votes"`` or
    ``"dawid-skene"``: :mod:`dnia.annotate.evidence`); votes cast before the
    clip could have been heard are left out unless ``keep_unheard``
    (:func:`dnia.labels.tally_votes`), and what was left out is a message.

    Raises
    ------
    RootError, AnnotationError
        For a missing root or a broken annotation.
    StaleTableError
        When a derived table was computed from other audio than the root holds.
    DniaError
        When the config needs a derived table the root lacks.
    """
    if name not in CONFIGS:
        raise DniaError(f"unknown config {name!r}; the configs are {', '.join(CONFIGS)}")
    src = _Sources.read(open_root(root), jobs=jobs, cache=cache)
    messages: list[tuple[str, str]] = []
    if name in ("clips", "prompts"):
        labels = label_inputs(
            src.path, votes_path, rho, records=src.records, keep_unheard=keep_unheard
        )
        if labels[0] is not None:
            messages += [("DniaWarning", note) for note in labels[0].notes]
        table = _clips_based(src, name, embed_audio, labels, prompt_modes, messages)
    else:
        table = _derived_config(src, name, messages)
    return BuiltConfig(
        name=name,
        splits=_partition(table, src.split_of),
        messages=messages,
        audio_sha256=src.current,
    )


@dataclass
class _Sources:
    """What every config of a root is built from: its records, their audio facts, the splits.

    ``current`` is the sha256 of each clip's audio (None: absent), what the
    derived tables are checked fresh against.
    """

    root: Root
    path: Path
    records: list[Any]
    facts: Mapping[str, Any]
    current: dict[str, str | None]
    split_of: dict[str, str] | None

    @classmethod
    def read(cls, r: Root, *, jobs: int | None, cache: Path | None) -> _Sources:
        """Read the annotation of ``r``, measure (or recall) its audio, read its splits."""
        rootp = Path(r.path).resolve()
        records = r.records()
        facts = measure_cached(rootp, records, jobs=jobs, cache=cache)
        current = {
            rec.clip_id: (f.sha256 if f is not None else None) for rec, f in _pairs(records, facts)
        }
        split_of = _splits_of(rootp, [rec.clip_id for rec in records])
        return cls(r, rootp, records, facts, current, split_of)

    @property
    def ids(self) -> list[str]:
        """The clip ids, in annotation order."""
        return [rec.clip_id for rec in self.records]


def _clips_based(
    src: _Sources,
    name: str,
    embed_audio: bool,
    labels: tuple[Any, Mapping[str, tuple[list[float], str]] | None],
    prompt_modes: Sequence[str] | None,
    messages: list[tuple[str, str]],
) -> pa.Table:
    """The ``clips`` or ``prompts`` config: both start from the clips table and the cues.

    ``labels`` is what :func:`dnia.annotate.evidence.label_inputs` gives.
    """
    from dnia.clips_table import clips_table  # deferred: soundfile via dnia.audio.facts

    evidence, dists = labels
    base = clips_table(
        src.records,
        facts=src.facts,
        votes=evidence.counts() if evidence else None,
        splits=src.split_of,
        votes_file=evidence.origin if evidence else None,
        distributions=dists,
    )
    cues = _read_derived(src.path, "cues", src.current)
    if name == "prompts":
        return _prompts_table(src.path, src.records, base, cues, prompt_modes, messages)
    return _clips_config(src, base, cues, embed_audio, messages)


def _clips_config(
    src: _Sources,
    base: pa.Table,
    cues: pa.Table | None,
    embed_audio: bool,
    messages: list[tuple[str, str]],
) -> pa.Table:
    """The ``clips`` config: the clips table with class labels, the audio and ``cue_text``."""
    features = hf_features("clips", with_audio=True)
    columns: dict[str, Any] = {c: base.column(c) for c in base.column_names}
    columns["uncertainty"] = _uncertainty_index(base.column("uncertainty"))
    columns["audio"] = _audio_column(src.path, src.records, src.facts, embed_audio)
    if cues is not None:
        import datasets  # deferred: datasets

        by_clip = dict(zip(cues.column("clip_id").to_pylist(), cues.column("cue_text").to_pylist()))
        features["cue_text"] = datasets.Value("string")
        columns["cue_text"] = pa.array([by_clip.get(c) for c in src.ids], pa.string())
    else:
        messages.append(
            (
                "MissingDerivedWarning",
                f"{src.root.derived('cues')} not found: loading without the cue columns "
                f"(cue_text); compute them with 'dnia precompute-cues {src.path}'",
            )
        )
    messages += _audio_messages(src)
    return _with_features(columns, features, "clips")


def _audio_messages(src: _Sources) -> list[tuple[str, str]]:
    """Warnings about the clips whose audio cannot be decoded or is absent."""
    messages = []
    records, facts = src.records, src.facts
    broken = [
        rec.clip_id
        for rec in records
        if facts.get(rec.clip_id) is not None and not facts[rec.clip_id].readable
    ]
    if broken:
        messages.append(
            (
                "DniaWarning",
                f"{src.root.audio_dir}: the audio of {_few(broken)} cannot be decoded (its facts "
                f"are null and decoding it raises AudioError); 'dnia validate {src.path}' says why",
            )
        )
    missing = [rec.clip_id for rec in records if facts.get(rec.clip_id) is None]
    if missing:
        messages.append(
            (
                "MissingAudioWarning",
                f"{src.root.audio_dir}: no audio for {len(missing)} of {len(records)} clips "
                f"({_few(missing)}); their audio is None; get the audio with "
                "'dnia download' or copy the release's WAV files there",
            )
        )
    return messages


def _derived_config(src: _Sources, name: str, messages: list[tuple[str, str]]) -> pa.Table:
    """A config that is one derived table (``words``, ``segments``, ``frames``, ``cues``)."""
    derived = _read_derived(src.path, name, src.current)
    if derived is None:
        raise DniaError(
            f"{src.root.derived(name)} not found: the {name!r} config needs the derived tables; "
            f"compute them with 'dnia precompute-cues {src.path}'"
        )
    known = set(src.ids)
    cids = derived.column("clip_id").to_pylist()
    unknown = sorted({c for c in cids if c not in known})
    if unknown:
        messages.append(
            (
                "DniaWarning",
                f"{src.root.derived(name)}: rows of clips the annotation lacks left out "
                f"({_few(unknown)})",
            )
        )
        derived = derived.filter(pa.array([c in known for c in cids]))
    features = hf_features(name)
    return _with_features({c: derived.column(c) for c in derived.column_names}, features, name)


def _pairs(records: Sequence[Any], facts: Mapping[str, Any]) -> Iterable[tuple[Any, Any]]:
    for rec in records:
        yield rec, facts.get(rec.clip_id)


#: Columns of the ``prompts`` config, in order (the schema is :data:`dnia.schema.PROMPTS`).
PROMPT_COLUMNS: tuple[str, ...] = tuple(PROMPTS.names)


def prompts_available() -> bool:
    """True when the prompt builder (:mod:`dnia.prompting.prompts`) is installed."""
    try:
        return importlib.util.find_spec("dnia.prompting.prompts") is not None
    except (ImportError, ValueError):
        return False


def default_prompt_modes(has_cues: bool) -> list[str]:
    """The prompt modes that need no model output.

    ``transcript``, and with a cues table the paper's ablation row without
    reasoning: ``cues-noreason`` with every cue subset.
    """
    return [m.name for m in ablation_modes() if not m.reasoning and (has_cues or not m.has_cues)]


def prompt_features() -> Any:
    """The ``datasets.Features`` of the ``prompts`` config (``uncertainty``, ``label`` class labels)."""
    return hf_features("prompts")


def _prompts_table(
    root: Path,
    records: Sequence[Any],
    clips: pa.Table,
    cues: pa.Table | None,
    modes: Sequence[str] | None,
    messages: list[tuple[str, str]],
) -> pa.Table:
    """One row per clip and prompt mode, in the paper's prompt shapes (:mod:`dnia.prompting.prompts`)."""
    if not prompts_available():
        raise DependencyError(
            "the prompts config needs dnia.prompting.prompts, which this installation lacks; "
            "reinstall dnia"
        )
    cue_texts = (
        dict(zip(cues.column("clip_id").to_pylist(), cues.column("cue_text").to_pylist()))
        if cues is not None
        else {}
    )
    parsed = _checked_modes(root, cues, modes, messages)
    bare = [r.clip_id for r in records if not (r.transcription and r.choices)]
    if bare:
        messages.append(
            (
                "DniaWarning",
                f"{root / 'annotation.csv'}: {_few(bare)} have no transcription or no choices "
                "yet (new recordings: dnia transcribe --fill, dnia options): left out of the "
                "prompts config",
            )
        )
        records = [r for r in records if r.transcription and r.choices]
    with_cues = [r for r in records if cue_texts.get(r.clip_id) is not None]
    if cues is not None and len(with_cues) < len(records) and any(m.has_cues for m in parsed):
        lacking = [r.clip_id for r in records if cue_texts.get(r.clip_id) is None]
        messages.append(
            (
                "DniaWarning",
                f"{root / 'derived' / 'cues.parquet'} has no cue_text for {_few(lacking)}: "
                "those clips are left out of the cue prompt modes",
            )
        )
    label_columns = ("answer", "label", "label_distribution", "split")
    of_clip = {c: clips.column(c).to_pylist() for c in ("clip_id", *label_columns)}
    rows_of = {c: i for i, c in enumerate(of_clip["clip_id"])}
    columns: dict[str, list[Any]] = {name: [] for name in PROMPT_COLUMNS}
    head = SCORING_SYSTEM_PROMPT + JOIN
    for mode in parsed:
        chosen = with_cues if mode.has_cues else list(records)
        items = build_prompts(chosen, [mode], cue_texts=cue_texts)
        for rec, item in zip(chosen, items):
            i = rows_of[rec.clip_id]
            columns["clip_id"].append(rec.clip_id)
            columns["mode"].append(item.mode)
            columns["uncertainty"].append(
                None if rec.uncertainty is None else UNCERTAINTY_TYPES.index(rec.uncertainty)
            )
            columns["prompt"].append(item.prompt)
            columns["system"].append(SCORING_SYSTEM_PROMPT)
            columns["user"].append(item.prompt[len(head) :])
            columns["choices"].append(list(item.choices))
            for c in label_columns:
                columns[c].append(of_clip[c][i])
    features = prompt_features()
    arrays = {name: pa.array(values) for name, values in columns.items()}
    return _with_features(arrays, features, "prompts")


def _checked_modes(
    root: Path,
    cues: pa.Table | None,
    modes: Sequence[str] | None,
    messages: list[tuple[str, str]],
) -> list[Any]:
    """The prompt modes of the ``prompts`` config (default :func:`default_prompt_modes`).

    Raises
    ------
    DniaError
        When a mode needs the cue table and the root has none, or attaches
        the clip's audio (the prompts are text).
    """
    parsed = parse_modes(list(modes) if modes else default_prompt_modes(cues is not None))
    heard = [m.name for m in parsed if m.has_audio]
    if heard:
        raise DniaError(
            f"prompt mode(s) {', '.join(heard)} attach the clip's audio, and the prompts config "
            "(and the lm-eval tasks built from it) hold text only; the clips config has the "
            "audio, and 'dnia eval --model hf-audio:... --modes audio' scores audio modes"
        )
    if cues is None and any(m.has_cues for m in parsed):
        raise DniaError(
            f"{root / 'derived' / 'cues.parquet'} not found: the prompt mode(s) "
            f"{', '.join(m.name for m in parsed if m.has_cues)} need the cue table; compute it "
            f"with 'dnia precompute-cues {root}'"
        )
    if cues is None and not modes:
        messages.append(
            (
                "MissingDerivedWarning",
                f"{root / 'derived' / 'cues.parquet'} not found: the prompts config holds the "
                "transcript mode only (the cues-noreason modes need the cue table); compute it "
                f"with 'dnia precompute-cues {root}'",
            )
        )
    return parsed
