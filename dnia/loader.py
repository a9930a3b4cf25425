"""``load_dataset("dnia")``: DNIA as Arrow-backed ``datasets`` tables.

The call shape is the ``datasets`` library's::

    from dnia import load_dataset
    ds = load_dataset("dnia")                     # DatasetDict, config "clips"
    words = load_dataset("dnia", "words", split="train")
    sample = load_dataset("dnia-sample")          # the sample inside the package

Configs (:func:`list_configs`): ``clips`` (the default: one row per clip),
``words``, ``segments``, ``frames``, ``cues`` (the derived tables of
DESIGN.md section 4) and ``prompts`` (one row per clip and prompt mode).

Where the data comes from: ``path`` when it is a folder, else ``data_dir``,
else the environment variable ``DNIA_DATA_DIR``, else the folder
``dnia download`` fills (:func:`dnia.paths.download_dir`); ``"dnia-sample"``
is the embedded sample.

Splits: one ``datasets`` split per split name of ``ROOT/derived/splits.parquet``
(``dnia split``); without a splits table every row is in the single split
``"train"``, the name ``datasets`` gives a data set that declares no splits
(it holds all clips; it says nothing about what they may be used for).

Audio: the ``clips`` config has an ``audio`` column of ``datasets.Audio(decode=False)``:
``{"bytes": None, "path": "/abs/ROOT/audio/LU_001.wav"}`` (``embed_audio=True``
stores the file's bytes instead, with ``path`` the file name).  Decode a row
with :func:`dnia.audio.decode` (soundfile, float32, never downmixed), or pass
``decode_audio=True`` to use ``datasets``' own decoding, which needs
torchcodec and FFmpeg's libraries.  A clip whose file is absent has audio
``None`` (with a :class:`MissingAudioWarning`).

Cache: each config is built once into Arrow files under
``dnia.paths.cache_dir() / "datasets"`` and memory-mapped afterwards.  The
cache key covers everything a table is built from (the annotation's bytes,
the size, modification and change times and inode of every audio file, the
derived tables', the votes file's bytes, the toolkit's code), so a changed
file is rebuilt, never served stale.  Audio is measured (sha256, duration,
level) once per file and remembered by the same file facts.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import sys
import tempfile
import warnings
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia import __version__
from dnia.errors import DependencyError, DniaError, RootError, StaleTableError
from dnia.paths import ENV_DATA_DIR, cache_dir, data_dir_candidates, download_dir, sample_root
from dnia.schema import PROMPTS, hf_features

#: Every config, in the order :func:`list_configs` gives them; the first is the default.
CONFIGS: tuple[str, ...] = ("clips", "words", "segments", "frames", "cues", "prompts")
DEFAULT_CONFIG = "clips"
#: The name of the embedded sample.
SAMPLE_NAME = "dnia-sample"
#: Names that mean "the DNIA release, wherever it is on this machine".
DATASET_NAMES: tuple[str, ...] = ("dnia", "DNIA", "beyond-text/DNIA-dataset")
#: The split every row is in when the root has no splits table.
LONE_SPLIT = "train"
#: Order splits are listed in (others follow, sorted).
SPLIT_ORDER: tuple[str, ...] = ("train", "validation", "test")
#: Prompt modes of the ``prompts`` config that need no model output.
TEXT_ONLY_MODES: tuple[str, ...] = ("transcript",)

#: Bumped when the layout of the cache changes.
_CACHE_FORMAT = 1

HOMEPAGE = "https://github.com/beyond-text/DNIA-dataset"
LICENSE = "apache-2.0"
DESCRIPTION = (
    "DNIA (Disfluent Navigational Instruction Audio): 500 spoken navigation instructions, "
    "each tagged LU (language uncertainty) or VU (vocal-tone uncertainty), with five "
    "next-step options A-E and a human-chosen label ('Beyond Text', TMLR 2024)."
)
CITATION = """@article{sun2024beyondtext,
  title   = {Beyond Text: Utilizing Vocal Cues to Improve Decision Making in {LLMs} for Robot Navigation Tasks},
  author  = {Sun, Xingpeng and Meng, Haoming and Chakraborty, Souradip and Bedi, Amrit Singh and Bera, Aniket},
  journal = {Transactions on Machine Learning Research},
  issn    = {2835-8856},
  year    = {2024},
  url     = {https://openreview.net/forum?id=ojWtq4n7Ag}
}"""

#: Keyword arguments :func:`load_dataset` accepts besides its named parameters.
KWARGS: dict[str, str] = {
    "cache_dir": "folder for the Arrow cache (default: dnia.paths.cache_dir() / 'datasets')",
    "keep_in_memory": "read the tables into memory instead of memory-mapping them",
    "download_mode": "'force_redownload' rebuilds the cache; 'reuse_dataset_if_exists' (default)",
    "num_proc": "processes that measure the audio when the cache is built (default 1)",
    "streaming": "return an IterableDataset(Dict) over the same tables",
    "embed_audio": "store each clip's audio bytes in the table instead of its path",
    "votes_path": "a votes CSV (clip_id,annotator,choice) for the label distributions",
    "prompt_modes": "the prompt modes of the prompts config (default: those that need no model)",
}


class DniaWarning(UserWarning):
    """Base class of the warnings :func:`load_dataset` gives."""


class MissingAudioWarning(DniaWarning):
    """Some clips have no audio file; their ``audio`` and audio facts are null."""


class MissingDerivedWarning(DniaWarning):
    """A derived table is absent, so its columns are left out."""


def list_configs(path: str = "dnia") -> list[str]:
    """The configs of DNIA, default first (like ``datasets.get_dataset_config_names``).

    Every config is listed whatever a root holds; loading ``words``,
    ``segments``, ``frames`` or ``cues`` needs ``dnia precompute-cues`` first.
    """
    return list(CONFIGS)


# --------------------------------------------------------------------------- where


def find_root(path: str | os.PathLike = "dnia", data_dir: str | os.PathLike | None = None) -> Path:
    """The root folder ``load_dataset(path, data_dir=...)`` reads.

    Raises
    ------
    RootError
        When no DNIA copy is found; the message says where it looked and how
        to get one.
    """

    spec = os.fspath(path)
    if spec == SAMPLE_NAME:
        if data_dir is not None:
            raise DniaError(
                f"load_dataset({SAMPLE_NAME!r}) reads the embedded sample; drop data_dir"
            )
        return _checked(sample_root(), "the embedded sample")
    if spec in DATASET_NAMES:
        candidates = data_dir_candidates(data_dir)
        for how, where in candidates:
            if how == "dnia download" and not (where / "annotation.csv").is_file():
                continue
            return _checked(where, how)
        raise RootError(
            "DNIA not found: no data_dir given, "
            f"{ENV_DATA_DIR} is not set and {download_dir()} holds no annotation.csv; "
            "run 'dnia download' to fetch the release, or point data_dir= (or "
            f"{ENV_DATA_DIR}) at a copy you have (a folder with annotation.csv and audio/); "
            f"load_dataset({SAMPLE_NAME!r}) loads the sample that ships with dnia"
        )
    p = Path(spec)
    if data_dir is not None:
        raise DniaError(
            f"load_dataset({spec!r}, data_dir=...): give the DNIA root either as path or as "
            "data_dir, not both"
        )
    if not p.exists() and not spec.startswith((".", "/", "~")) and os.sep not in spec:
        raise DniaError(
            f"load_dataset({spec!r}): not a DNIA name ('dnia', {SAMPLE_NAME!r}) and no such "
            "folder; pass 'dnia' with data_dir=, or the path of a DNIA root"
        )
    return _checked(p, "path")


def _checked(where: Path, how: str) -> Path:
    from dnia.root import open_root

    where = where.expanduser()
    if (
        not (where / "annotation.csv").is_file()
        and (where / "README.md").is_file()
        and (where / "data").is_dir()
    ):
        raise RootError(
            f"{where} ({how}): not a DNIA root but looks like a 'dnia export --format hf' "
            f"folder; load it with datasets.load_dataset({str(where)!r})"
        )
    try:
        return Path(open_root(where).path)
    except RootError as exc:
        if how == "path":
            raise
        raise RootError(f"{exc} (found through {how})") from None


# --------------------------------------------------------------------------- cache keys


def _stat_key(path: Path) -> list[int] | None:
    """What changes when a file changes: size, mtime, ctime (ns) and inode; None if absent."""
    try:
        st = path.stat()
    except OSError:
        return None
    return [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]


def _audio_stats(audio_dir: Path) -> dict[str, list[int]]:
    """Stat keys of every file in ``audio_dir`` by name (empty when it is absent)."""
    out: dict[str, list[int]] = {}
    try:
        entries = list(os.scandir(audio_dir))
    except OSError:
        return out
    for e in entries:
        try:
            if not e.is_file():
                continue
            st = e.stat()
        except OSError:
            continue
        out[e.name] = [st.st_size, st.st_mtime_ns, st.st_ctime_ns, st.st_ino]
    return out


def _file_sha256(path: Path) -> str:
    from dnia.fsutil import sha256_file

    try:
        return sha256_file(path)
    except OSError as exc:
        raise DniaError(f"{path}: cannot read ({exc.strerror or exc})") from None


def _code_stamp(modules: Iterable[str]) -> list[Any]:
    """Stat keys of the source files of ``modules``, so a code change invalidates the cache."""
    stamp: list[Any] = [__version__, _CACHE_FORMAT]
    for name in modules:
        mod = sys.modules.get(name)
        if mod is None:
            import importlib

            try:
                mod = importlib.import_module(name)
            except ImportError:
                stamp.append([name, None])
                continue
        f = getattr(mod, "__file__", None)
        stamp.append([name, _stat_key(Path(f)) if f else None])
    return stamp


#: Derived tables each config reads (besides the annotation and the audio).
_DERIVED_OF: dict[str, tuple[str, ...]] = {
    "clips": ("cues", "splits"),
    "words": ("words", "splits"),
    "segments": ("segments", "splits"),
    "frames": ("frames", "splits"),
    "cues": ("cues", "splits"),
    "prompts": ("cues", "splits"),
}

_CODE_OF: dict[str, tuple[str, ...]] = {
    "clips": (
        "dnia.loader",
        "dnia.tables",
        "dnia.labels",
        "dnia.sources",
        "dnia.schema",
        "dnia.audio.facts",
    ),
}


@dataclass(frozen=True)
class _Request:
    root: Path
    name: str
    embed_audio: bool = False
    votes_path: Path | None = None
    prompt_modes: tuple[str, ...] | None = None

    def fingerprint(self) -> str:
        from dnia.root import Root

        r = Root(self.root)
        code = list(_CODE_OF["clips"])
        if self.name == "prompts":
            code.append("dnia.eval.prompts")
        key = {
            "code": _code_stamp(code),
            "config": self.name,
            "embed_audio": self.embed_audio,
            "prompt_modes": list(self.prompt_modes) if self.prompt_modes else None,
            "root": str(self.root),
            "annotation": _file_sha256(r.annotation_path),
            "audio": sorted(_audio_stats(r.audio_dir).items()),
            "votes": _file_sha256(self.votes_path) if self.votes_path else None,
            "derived": {d: _stat_key(r.derived(d)) for d in _DERIVED_OF[self.name]},
        }
        blob = json.dumps(key, sort_keys=True, default=str).encode()
        return hashlib.sha256(blob).hexdigest()


def _root_cache(base: Path, root: Path) -> Path:
    tag = hashlib.sha256(str(root).encode()).hexdigest()[:16]
    safe = "".join(c if c.isalnum() or c in "-_" else "_" for c in root.name)[:40] or "root"
    return base / f"{safe}-{tag}"


# --------------------------------------------------------------------------- audio facts


def _facts_to_json(f: Any) -> dict[str, Any]:
    d = f.to_dict()
    d["problems"] = [list(p) for p in d.get("problems") or []]
    return d


def _facts_from_json(d: Mapping[str, Any]) -> Any:
    from dnia.audio.facts import AudioFacts

    d = dict(d)
    d["problems"] = [tuple(p) for p in d.get("problems") or []]
    return AudioFacts(**d)


def measure_cached(
    root: Path, records: Sequence[Any], *, jobs: int | None = 1, cache: Path | None = None
) -> dict[str, Any]:
    """Audio facts of every record (``None`` where absent), measuring only new or changed files.

    Facts are remembered in ``cache/audio_facts.json`` keyed by the file's
    size, modification and change times and inode.
    """
    from dnia.parallel import map_ordered
    from dnia.root import Root

    r = Root(root)
    stats = _audio_stats(r.audio_dir)
    memo: dict[str, Any] = {}
    memo_path = cache / "audio_facts.json" if cache else None
    if memo_path and memo_path.is_file():
        with contextlib.suppress(OSError, ValueError):
            memo = json.loads(memo_path.read_text(encoding="utf-8"))
    out: dict[str, Any] = {}
    todo = []
    for rec in records:
        st = stats.get(rec.audio_name)
        path = r.audio_path(rec)
        if st is None or not path.is_file():
            out[rec.clip_id] = None
            continue
        hit = memo.get(rec.audio_name)
        if hit and hit.get("stat") == st:
            try:
                out[rec.clip_id] = _facts_from_json(hit["facts"])
                continue
            except (TypeError, KeyError):
                pass
        todo.append((rec, path, st))
    if todo:
        from dnia.audio.facts import measure

        measured = map_ordered(measure, [p for _, p, _ in todo], jobs=jobs, desc="measuring")
        for (rec, _, st), facts in zip(todo, measured):
            out[rec.clip_id] = facts
            facts.path = str(r.audio_path(rec))
            memo[rec.audio_name] = {"stat": st, "facts": _facts_to_json(facts)}
        if memo_path:
            from dnia.fsutil import atomic_write_text

            keep = {k: v for k, v in memo.items() if k in stats}
            with contextlib.suppress(OSError):
                atomic_write_text(memo_path, json.dumps(keep, sort_keys=True))
    return out


# --------------------------------------------------------------------------- building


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
        import datasets

        first = next(iter(self.splits.values()))
        return datasets.Features.from_arrow_schema(first.schema)


def _split_order(names: Iterable[str]) -> list[str]:
    names = set(names)
    head = [s for s in SPLIT_ORDER if s in names]
    return head + sorted(names - set(head))


def _read_derived(root: Path, name: str, current: Mapping[str, str | None]) -> pa.Table | None:
    """Derived table ``name`` checked fresh against ``current`` audio sha256, or None if absent."""
    from dnia.root import Root
    from dnia.store import check_fresh, read_table

    path = Root(root).derived(name)
    if not path.is_file():
        return None
    check_fresh(path, current)
    table, _ = read_table(path, name)
    return table


def _splits_of(root: Path, clip_ids: Sequence[str]) -> dict[str, str] | None:
    """Split by clip id from ``derived/splits.parquet``, checked to cover the annotation."""
    from dnia.root import Root
    from dnia.tables import read_splits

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
    from dnia.root import Root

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
    from dnia.schema import UNCERTAINTY_NAMES

    return pa.array([UNCERTAINTY_NAMES.index(v) for v in column.to_pylist()], pa.int64())


def _with_features(columns: Mapping[str, Any], features: Any) -> pa.Table:
    """A table of ``columns`` with exactly the arrow schema (and metadata) of ``features``."""
    schema = features.arrow_schema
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
) -> BuiltConfig:
    """Build config ``name`` of the DNIA root ``root`` as Arrow tables (no ``datasets`` cache).

    This is what :func:`load_dataset` caches and what ``dnia export`` writes.

    Raises
    ------
    RootError, AnnotationError
        For a missing root or a broken annotation.
    StaleTableError
        When a derived table was computed from other audio than the root holds.
    DniaError
        When the config needs a derived table the root lacks.
    """
    from dnia.root import open_root
    from dnia.schema import hf_features
    from dnia.tables import clips_table

    if name not in CONFIGS:
        raise DniaError(f"unknown config {name!r}; the configs are {', '.join(CONFIGS)}")
    r = open_root(root)
    rootp = Path(r.path).resolve()
    records = r.records()
    facts = measure_cached(rootp, records, jobs=jobs, cache=cache)
    current = {
        rec.clip_id: (f.sha256 if f is not None else None) for rec, f in _pairs(records, facts)
    }
    ids = [rec.clip_id for rec in records]
    split_of = _splits_of(rootp, ids)
    messages: list[tuple[str, str]] = []

    votes = None
    if votes_path is not None and name in ("clips", "prompts"):
        from dnia.labels import read_votes

        votes = read_votes(votes_path)
    if name == "clips":
        base = clips_table(
            records, facts=facts, votes=votes, splits=split_of, votes_file=votes_path
        )
        cues = _read_derived(rootp, "cues", current)
        features = hf_features("clips", with_audio=True)
        columns: dict[str, Any] = {c: base.column(c) for c in base.column_names}
        columns["uncertainty"] = _uncertainty_index(base.column("uncertainty"))
        columns["audio"] = _audio_column(rootp, records, facts, embed_audio)
        if cues is not None:
            import datasets

            by_clip = dict(
                zip(cues.column("clip_id").to_pylist(), cues.column("cue_text").to_pylist())
            )
            features["cue_text"] = datasets.Value("string")
            columns["cue_text"] = pa.array([by_clip.get(c) for c in ids], pa.string())
        else:
            messages.append(
                (
                    "MissingDerivedWarning",
                    f"{r.derived('cues')} not found: loading without the cue columns "
                    f"(cue_text); compute them with 'dnia precompute-cues {rootp}'",
                )
            )
        broken = [
            rec.clip_id
            for rec in records
            if facts.get(rec.clip_id) is not None and not facts[rec.clip_id].readable
        ]
        if broken:
            messages.append(
                (
                    "DniaWarning",
                    f"{r.audio_dir}: the audio of {_few(broken)} cannot be decoded (its facts are "
                    f"null and decoding it raises AudioError); 'dnia validate {rootp}' says why",
                )
            )
        missing = [rec.clip_id for rec in records if facts.get(rec.clip_id) is None]
        if missing:
            messages.append(
                (
                    "MissingAudioWarning",
                    f"{r.audio_dir}: no audio for {len(missing)} of {len(records)} clips "
                    f"({_few(missing)}); their audio is None; get the audio with "
                    "'dnia download' or copy the release's WAV files there",
                )
            )
        table = _with_features(columns, features)
    elif name == "prompts":
        base = clips_table(
            records, facts=facts, votes=votes, splits=split_of, votes_file=votes_path
        )
        cues = _read_derived(rootp, "cues", current)
        table = _prompts_table(rootp, records, base, cues, prompt_modes, messages)
    else:
        derived = _read_derived(rootp, name, current)
        if derived is None:
            raise DniaError(
                f"{r.derived(name)} not found: the {name!r} config needs the derived tables; "
                f"compute them with 'dnia precompute-cues {rootp}'"
            )
        known = set(ids)
        cids = derived.column("clip_id").to_pylist()
        unknown = sorted({c for c in cids if c not in known})
        if unknown:
            messages.append(
                (
                    "DniaWarning",
                    f"{r.derived(name)}: rows of clips the annotation lacks left out "
                    f"({_few(unknown)})",
                )
            )
            derived = derived.filter(pa.array([c in known for c in cids]))
        features = hf_features(name)
        table = _with_features({c: derived.column(c) for c in derived.column_names}, features)
    return BuiltConfig(
        name=name, splits=_partition(table, split_of), messages=messages, audio_sha256=current
    )


def _pairs(records: Sequence[Any], facts: Mapping[str, Any]) -> Iterable[tuple[Any, Any]]:
    for rec in records:
        yield rec, facts.get(rec.clip_id)


#: Columns of the ``prompts`` config, in order (the schema is :data:`dnia.schema.PROMPTS`).
PROMPT_COLUMNS: tuple[str, ...] = tuple(PROMPTS.names)


def prompts_available() -> bool:
    """True when the prompt builder (:mod:`dnia.eval.prompts`) is installed."""
    import importlib.util

    try:
        return importlib.util.find_spec("dnia.eval.prompts") is not None
    except (ImportError, ValueError):
        return False


def default_prompt_modes(has_cues: bool) -> list[str]:
    """The prompt modes that need no model output.

    ``transcript``, and with a cues table the paper's ablation row without
    reasoning: ``cues-noreason`` with every cue subset.
    """
    from dnia.eval.modes import ablation_modes

    return [m.name for m in ablation_modes() if not m.reasoning and (has_cues or not m.has_cues)]


def prompt_features() -> Any:
    """The ``datasets.Features`` of the ``prompts`` config (``uncertainty`` a class label)."""
    return hf_features("prompts")


def _prompts_table(
    root: Path,
    records: Sequence[Any],
    clips: pa.Table,
    cues: pa.Table | None,
    modes: Sequence[str] | None,
    messages: list[tuple[str, str]],
) -> pa.Table:
    """One row per clip and prompt mode, in the paper's prompt shapes (:mod:`dnia.eval.prompts`)."""
    if not prompts_available():
        raise DependencyError(
            "the prompts config needs dnia.eval.prompts, which this installation lacks; "
            "reinstall dnia"
        )
    from dnia.eval.modes import parse_modes
    from dnia.eval.prompts import JOIN, SYSTEM_PROMPT, build_prompts
    from dnia.schema import UNCERTAINTY_NAMES

    cue_texts = (
        dict(zip(cues.column("clip_id").to_pylist(), cues.column("cue_text").to_pylist()))
        if cues is not None
        else {}
    )
    parsed = parse_modes(list(modes) if modes else default_prompt_modes(cues is not None))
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
    rows_of = {c: i for i, c in enumerate(clips.column("clip_id").to_pylist())}
    dist = clips.column("label_distribution").to_pylist()
    split = clips.column("split").to_pylist()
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
    columns: dict[str, list[Any]] = {name: [] for name in PROMPT_COLUMNS}
    head = SYSTEM_PROMPT + JOIN
    for mode in parsed:
        chosen = with_cues if mode.has_cues else list(records)
        items = build_prompts(chosen, [mode], cue_texts=cue_texts)
        for rec, item in zip(chosen, items):
            i = rows_of[rec.clip_id]
            columns["clip_id"].append(rec.clip_id)
            columns["mode"].append(item.mode)
            columns["uncertainty"].append(UNCERTAINTY_NAMES.index(rec.uncertainty))
            columns["prompt"].append(item.prompt)
            columns["system"].append(SYSTEM_PROMPT)
            columns["user"].append(item.prompt[len(head) :])
            columns["choices"].append(list(item.choices))
            columns["answer"].append(rec.answer)
            columns["label"].append(rec.label)
            columns["label_distribution"].append(dist[i])
            columns["split"].append(split[i])
    features = prompt_features()
    arrays = {name: pa.array(values) for name, values in columns.items()}
    return _with_features(arrays, features)


# --------------------------------------------------------------------------- cache entries


def _write_entry(base: Path, fingerprint: str, built: BuiltConfig) -> Path:
    """Write ``built`` into the cache atomically (a temporary folder renamed into place)."""
    entry = base / f"{built.name}-{fingerprint[:24]}"
    if (entry / "dataset.json").is_file():
        return entry
    base.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".tmp-{built.name}-", dir=base))
    try:
        files = []
        for i, (split, table) in enumerate(built.splits.items()):
            fname = f"{i:02d}-{_safe(split)}.arrow"
            with (
                pa.OSFile(str(tmp / fname), "wb") as sink,
                pa.ipc.new_stream(sink, table.schema) as writer,
            ):
                writer.write_table(table, max_chunksize=1000)
            files.append([split, fname])
        meta = {
            "config": built.name,
            "fingerprint": fingerprint,
            "splits": files,  # a list: the order of the splits is kept
            "messages": built.messages,
            "audio_sha256": built.audio_sha256,
        }
        (tmp / "dataset.json").write_text(json.dumps(meta, sort_keys=True), encoding="utf-8")
        try:
            os.rename(tmp, entry)
        except OSError:
            if not (entry / "dataset.json").is_file():
                raise
            shutil.rmtree(tmp, ignore_errors=True)  # another process built it first
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    for old in base.glob(f"{built.name}-*"):
        if old != entry and old.is_dir():
            shutil.rmtree(old, ignore_errors=True)
    return entry


def _safe(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_" else "_" for c in name)


def _info(name: str, features: Any, root: Path) -> Any:
    import datasets

    return datasets.DatasetInfo(
        description=f"{DESCRIPTION} Read from {root}.",
        citation=CITATION,
        homepage=HOMEPAGE,
        license=LICENSE,
        features=features,
        dataset_name="dnia",
        config_name=name,
    )


def _emit(messages: Iterable[Sequence[str]]) -> None:
    classes = {
        "MissingAudioWarning": MissingAudioWarning,
        "MissingDerivedWarning": MissingDerivedWarning,
    }
    for kind, text in messages:
        warnings.warn(text, classes.get(kind, DniaWarning), stacklevel=3)


def _check_kwargs(kwargs: Mapping[str, Any]) -> None:
    unknown = sorted(set(kwargs) - set(KWARGS))
    if unknown:
        raise DniaError(
            f"load_dataset() got unexpected keyword argument(s) {', '.join(unknown)}; "
            f"it accepts {', '.join(KWARGS)}"
        )


def _require_torchcodec() -> None:
    """Raise :class:`DependencyError` unless ``datasets`` can decode audio (torchcodec + FFmpeg)."""
    try:
        from torchcodec.decoders import AudioDecoder  # noqa: F401
    except Exception as exc:  # ImportError, or RuntimeError/OSError when FFmpeg is absent
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise DependencyError(
            "decode_audio=True uses datasets' Audio decoding, which needs torchcodec and "
            f"FFmpeg's shared libraries (versions 4-7), and here it cannot load ({reason}); "
            "install FFmpeg and torchcodec, or keep decode_audio=False and decode with "
            "dnia.audio.decode(example) (soundfile, no FFmpeg needed)"
        ) from None


def load_dataset(
    path: str | os.PathLike = "dnia",
    name: str | None = None,
    *,
    data_dir: str | os.PathLike | None = None,
    split: str | None = None,
    decode_audio: bool = False,
    **kwargs: Any,
) -> Any:
    """Load DNIA as ``datasets`` tables backed by memory-mapped Arrow files.

    Parameters
    ----------
    path:
        ``"dnia"`` (the release: ``data_dir``, else ``$DNIA_DATA_DIR``, else
        the folder ``dnia download`` fills), ``"dnia-sample"`` (the sample in
        the package) or the path of a DNIA root.
    name:
        The config (see :func:`list_configs`); default ``"clips"``.
    data_dir:
        The DNIA root to read (with ``path="dnia"``).
    split:
        Return this split's ``Dataset`` instead of the ``DatasetDict``.
    decode_audio:
        Decode the ``audio`` column with ``datasets`` (needs torchcodec and
        FFmpeg).  Default ``False``: ``{"bytes", "path"}`` structs; decode
        with :func:`dnia.audio.decode`.
    **kwargs:
        See :data:`KWARGS`: ``cache_dir``, ``keep_in_memory``,
        ``download_mode``, ``num_proc``, ``streaming``, ``embed_audio``,
        ``votes_path``, ``prompt_modes``.

    Returns
    -------
    datasets.DatasetDict or datasets.Dataset
        (``IterableDatasetDict`` / ``IterableDataset`` with ``streaming=True``.)

    Raises
    ------
    DniaError
        One-line messages: unknown config or split, DNIA not found, a broken
        annotation (:class:`~dnia.errors.AnnotationError`), stale derived
        tables (:class:`~dnia.errors.StaleTableError`), ``decode_audio=True``
        without a working torchcodec (:class:`~dnia.errors.DependencyError`).

    Warns
    -----
    MissingAudioWarning
        Clips without an audio file (their ``audio`` is ``None``).
    MissingDerivedWarning
        No cues table: the ``clips`` config has no ``cue_text``.
    """
    _check_kwargs(kwargs)
    name = DEFAULT_CONFIG if name is None else name
    if name not in CONFIGS:
        raise DniaError(f"unknown config {name!r}; the configs are {', '.join(list_configs())}")
    if not isinstance(decode_audio, bool):
        raise DniaError(f"decode_audio must be True or False, not {decode_audio!r}")
    mode = str(getattr(kwargs.get("download_mode"), "value", kwargs.get("download_mode")) or "")
    if mode not in ("", "reuse_dataset_if_exists", "reuse_cache_if_exists", "force_redownload"):
        raise DniaError(
            f"download_mode {mode!r}: expected 'reuse_dataset_if_exists' or 'force_redownload'"
        )
    modes = kwargs.get("prompt_modes")
    if isinstance(modes, str):
        modes = (modes,)
    root = find_root(path, data_dir)
    votes = kwargs.get("votes_path")
    request = _Request(
        root=root.resolve(),
        name=name,
        embed_audio=bool(kwargs.get("embed_audio", False)),
        votes_path=Path(votes).resolve() if votes else None,
        prompt_modes=tuple(modes) if modes else None,
    )
    base = Path(kwargs.get("cache_dir") or (cache_dir() / "datasets"))
    rcache = _root_cache(base, request.root)
    fingerprint = request.fingerprint()
    entry = rcache / f"{name}-{fingerprint[:24]}"
    meta = None
    if mode != "force_redownload" and (entry / "dataset.json").is_file():
        with contextlib.suppress(OSError, ValueError):
            meta = json.loads((entry / "dataset.json").read_text(encoding="utf-8"))
    if meta is None:
        if mode == "force_redownload" and entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)
        built = build_config(
            request.root,
            name,
            embed_audio=request.embed_audio,
            votes_path=request.votes_path,
            prompt_modes=request.prompt_modes,
            jobs=kwargs.get("num_proc") or 1,
            cache=rcache,
        )
        try:
            entry = _write_entry(rcache, fingerprint, built)
            meta = json.loads((entry / "dataset.json").read_text(encoding="utf-8"))
        except OSError as exc:
            built.messages.append(
                (
                    "DniaWarning",
                    f"cannot write the dnia cache in {rcache} ({exc.strerror or exc}): the "
                    "tables are held in memory; set DNIA_CACHE_DIR or cache_dir= to a "
                    "writable folder",
                )
            )
            _emit(built.messages)
            return _open_tables(built, request, split, decode_audio, kwargs)
    _emit(meta.get("messages") or [])
    return _open_entry(entry, meta, request, split, decode_audio, kwargs)


def _open_entry(
    entry: Path,
    meta: Mapping[str, Any],
    request: _Request,
    split: str | None,
    decode_audio: bool,
    kwargs: Mapping[str, Any],
) -> Any:
    """Open a cache entry's memory-mapped Arrow files as ``datasets`` objects."""
    import datasets

    files: dict[str, str] = dict(meta["splits"])
    in_memory = bool(kwargs.get("keep_in_memory", False))

    def opener(s: str) -> Any:
        return datasets.Dataset.from_file(
            str(entry / files[s]), split=datasets.NamedSplit(s), in_memory=in_memory
        )

    return _finish(list(files), opener, request, split, decode_audio, kwargs)


def _open_tables(
    built: BuiltConfig,
    request: _Request,
    split: str | None,
    decode_audio: bool,
    kwargs: Mapping[str, Any],
) -> Any:
    """``datasets`` objects over in-memory tables (when the cache cannot be written)."""
    import datasets

    def opener(s: str) -> Any:
        return datasets.Dataset(built.splits[s], split=datasets.NamedSplit(s))

    return _finish(list(built.splits), opener, request, split, decode_audio, kwargs)


def _finish(
    names: list[str],
    opener: Any,
    request: _Request,
    split: str | None,
    decode_audio: bool,
    kwargs: Mapping[str, Any],
) -> Any:
    import datasets

    if decode_audio and request.name == "clips":
        _require_torchcodec()

    def prepare(ds: Any) -> Any:
        ds.info.update(_info(request.name, ds.features, request.root), ignore_none=True)
        if decode_audio and "audio" in ds.column_names:
            ds = ds.cast_column("audio", datasets.Audio(decode=True))
        if kwargs.get("streaming"):
            ds = ds.to_iterable_dataset()
        return ds

    if split is not None:
        return prepare(_select_split(names, opener, request, str(split)))
    out = {s: prepare(opener(s)) for s in names}
    if kwargs.get("streaming"):
        return datasets.IterableDatasetDict(out)
    return datasets.DatasetDict(out)


def _select_split(names: list[str], opener: Any, request: _Request, spec: str) -> Any:
    """One split, or a ``datasets`` split spec (``"train[:10]"``, ``"train+test"``, ``"test[50%:]"``)."""
    import datasets

    def unknown() -> DniaError:
        return DniaError(
            f"split {spec!r} not in DNIA config {request.name!r} of {request.root}; its splits "
            f"are {', '.join(names)} (slices such as 'train[:10]' or 'train+test' work too)"
        )

    if spec in names:
        return opener(spec)
    try:
        instruction = datasets.ReadInstruction.from_spec(spec)
    except (ValueError, AssertionError):
        raise unknown() from None
    wanted = {i.splitname for i in instruction._relative_instructions}
    if not wanted <= set(names):
        raise unknown()
    opened = {s: opener(s) for s in names if s in wanted}
    try:
        absolute = instruction.to_absolute({s: d.num_rows for s, d in opened.items()})
    except (ValueError, AssertionError) as exc:
        raise DniaError(f"split {spec!r}: {exc}") from None
    parts = []
    for a in absolute:
        n = opened[a.splitname].num_rows
        lo, hi = min(a.from_, n), min(max(a.to, a.from_), n)
        parts.append(opened[a.splitname].select(range(lo, hi) if hi > lo else []))
    ds = parts[0] if len(parts) == 1 else datasets.concatenate_datasets(parts)
    ds._split = datasets.NamedSplit(spec)
    return ds
