"""``load_dataset("dnia")``: DNIA as Arrow-backed ``datasets`` tables.

The call shape is the ``datasets`` library's::

    from dnia import load_dataset
    ds = load_dataset("dnia")                     # DatasetDict, config "clips"
    words = load_dataset("dnia", "words", split="train")
    sample = load_dataset("dnia-sample")          # the sample inside the package

Configs (:func:`list_configs`): ``clips`` (the default: one row per clip),
``words``, ``segments``, ``frames``, ``cues`` (the derived tables of
docs/tables.md) and ``prompts`` (one row per clip and prompt mode).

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

Labels: ``label_distribution`` (rho*) comes from votes wherever a clip has
some: a votes CSV given as ``votes_path``, else the root's own ``votes/``
(``votes/votes.sqlite``, the database ``dnia annotate`` fills, or
``votes/votes.csv``), as normalised counts or, with ``rho="dawid-skene"``,
as the Dawid-Skene posterior (:mod:`dnia.annotate.evidence`).  Other clips
keep the smoothed one-hot of their majority label; ``label_source`` says
which rule made each row.

Cache: each config is built once into Arrow files under
``dnia.paths.cache_dir() / "datasets"`` and memory-mapped afterwards.  The
cache key covers everything a table is built from (the annotation's bytes,
the size, modification and change times and inode of every audio file, the
derived tables', the votes and the rho rule, the toolkit's code), so a changed
file is rebuilt, never served stale.  Audio is measured (sha256, duration,
level) once per file and remembered by the same file facts.
"""

from __future__ import annotations

import contextlib
import json
import os
import shutil
import warnings
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal, overload

from dnia.annotate.evidence import check_rho
from dnia.errors import DependencyError, DniaError
from dnia.loader.build import (
    PROMPT_COLUMNS,
    BuiltConfig,
    build_config,
    default_prompt_modes,
    prompt_features,
    prompts_available,
)
from dnia.loader.cache import _Request, _root_cache, _write_entry, measure_cached
from dnia.loader.configs import (
    CITATION,
    CONFIGS,
    DATASET_NAMES,
    DEFAULT_CONFIG,
    DESCRIPTION,
    HOMEPAGE,
    KWARGS,
    LICENSE,
    LONE_SPLIT,
    SAMPLE_NAME,
    SPLIT_ORDER,
    TEXT_ONLY_MODES,
    DniaWarning,
    MissingAudioWarning,
    MissingDerivedWarning,
    list_configs,
)
from dnia.loader.where import find_root
from dnia.paths import cache_dir
from dnia.tables import columns_text, with_descriptions

if TYPE_CHECKING:  # datasets is imported only when a table is loaded
    from datasets import Dataset, DatasetDict, IterableDataset, IterableDatasetDict

__all__ = [
    "CITATION",
    "CONFIGS",
    "DATASET_NAMES",
    "DEFAULT_CONFIG",
    "DESCRIPTION",
    "HOMEPAGE",
    "KWARGS",
    "LICENSE",
    "LONE_SPLIT",
    "PROMPT_COLUMNS",
    "SAMPLE_NAME",
    "SPLIT_ORDER",
    "TEXT_ONLY_MODES",
    "BuiltConfig",
    "DniaWarning",
    "MissingAudioWarning",
    "MissingDerivedWarning",
    "build_config",
    "default_prompt_modes",
    "find_root",
    "list_configs",
    "load_dataset",
    "measure_cached",
    "prompt_features",
    "prompts_available",
]


def _info(name: str, features: Any, root: Path) -> Any:
    """The ``DatasetInfo``: the card facts and, per column, its unit and description."""
    import datasets  # deferred: datasets

    columns = columns_text(with_descriptions(features.arrow_schema, name))
    return datasets.DatasetInfo(
        description=(
            f"{DESCRIPTION} Read from {root}.\n\nColumns of the {name!r} config "
            f"(docs/tables.md):\n{columns}"
        ),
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
        from torchcodec.decoders import AudioDecoder  # deferred: torchcodec, a probe  # noqa: F401
    except Exception as exc:  # ImportError, or RuntimeError/OSError when FFmpeg is absent
        reason = (str(exc).strip().splitlines() or [type(exc).__name__])[0]
        raise DependencyError(
            "decode_audio=True uses datasets' Audio decoding, which needs torchcodec and "
            f"FFmpeg's shared libraries (versions 4-7), and here it cannot load ({reason}); "
            "install FFmpeg and torchcodec, or keep decode_audio=False and decode with "
            "dnia.audio.decode(example) (soundfile, no FFmpeg needed)"
        ) from None


@overload
def load_dataset(
    path: str | os.PathLike[str] = ...,
    name: str | None = ...,
    *,
    data_dir: str | os.PathLike[str] | None = ...,
    split: None = ...,
    decode_audio: bool = ...,
    streaming: Literal[False] = ...,
    **kwargs: Any,
) -> DatasetDict: ...


@overload
def load_dataset(
    path: str | os.PathLike[str] = ...,
    name: str | None = ...,
    *,
    data_dir: str | os.PathLike[str] | None = ...,
    split: str,
    decode_audio: bool = ...,
    streaming: Literal[False] = ...,
    **kwargs: Any,
) -> Dataset: ...


@overload
def load_dataset(
    path: str | os.PathLike[str] = ...,
    name: str | None = ...,
    *,
    data_dir: str | os.PathLike[str] | None = ...,
    split: None = ...,
    decode_audio: bool = ...,
    streaming: Literal[True],
    **kwargs: Any,
) -> IterableDatasetDict: ...


@overload
def load_dataset(
    path: str | os.PathLike[str] = ...,
    name: str | None = ...,
    *,
    data_dir: str | os.PathLike[str] | None = ...,
    split: str,
    decode_audio: bool = ...,
    streaming: Literal[True],
    **kwargs: Any,
) -> IterableDataset: ...


def load_dataset(
    path: str | os.PathLike[str] = "dnia",
    name: str | None = None,
    *,
    data_dir: str | os.PathLike[str] | None = None,
    split: str | None = None,
    decode_audio: bool = False,
    streaming: bool = False,
    **kwargs: Any,
) -> DatasetDict | Dataset | IterableDatasetDict | IterableDataset:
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
    streaming:
        Return an ``IterableDataset(Dict)`` over the same tables.
    **kwargs:
        See :data:`KWARGS`: ``cache_dir``, ``keep_in_memory``,
        ``download_mode``, ``num_proc``, ``embed_audio``, ``votes_path``,
        ``rho``, ``prompt_modes``.

    Returns
    -------
    datasets.DatasetDict or datasets.Dataset
        A ``DatasetDict`` without ``split``, that split's ``Dataset`` with it
        (``IterableDatasetDict`` / ``IterableDataset`` with ``streaming=True``);
        the overloads say so to a type checker.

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
    kwargs = {**kwargs, "streaming": streaming}
    name = DEFAULT_CONFIG if name is None else name
    mode = _check_arguments(name, decode_audio, kwargs)
    request = _request(find_root(path, data_dir), name, kwargs)
    base = Path(kwargs.get("cache_dir") or (cache_dir() / "datasets"))
    rcache = _root_cache(base, request.root)
    fingerprint = request.fingerprint()
    entry = rcache / f"{name}-{fingerprint[:24]}"
    meta = None if mode == "force_redownload" else _read_meta(entry)
    if meta is None:
        if mode == "force_redownload" and entry.is_dir():
            shutil.rmtree(entry, ignore_errors=True)
        built = build_config(
            request.root,
            name,
            embed_audio=request.embed_audio,
            votes_path=request.votes_path,
            prompt_modes=request.prompt_modes,
            rho=request.rho,
            keep_unheard=request.keep_unheard,
            jobs=kwargs.get("num_proc") or 1,
            cache=rcache,
        )
        try:
            entry = _write_entry(rcache, fingerprint, built)
            meta = json.loads((entry / "dataset.json").read_text(encoding="utf-8"))
        except OSError as exc:
            built.messages.append(("DniaWarning", _uncached_message(rcache, exc)))
            _emit(built.messages)
            return _open_tables(built, request, split, decode_audio, kwargs)
    _emit(meta.get("messages") or [])
    return _open_entry(entry, meta, request, split, decode_audio, kwargs)


def _check_arguments(name: str, decode_audio: Any, kwargs: Mapping[str, Any]) -> str:
    """Check the config name, ``decode_audio`` and ``download_mode``; return the mode (or "")."""
    if name not in CONFIGS:
        raise DniaError(f"unknown config {name!r}; the configs are {', '.join(list_configs())}")
    if not isinstance(decode_audio, bool):
        raise DniaError(f"decode_audio must be True or False, not {decode_audio!r}")
    mode = str(getattr(kwargs.get("download_mode"), "value", kwargs.get("download_mode")) or "")
    if mode not in ("", "reuse_dataset_if_exists", "reuse_cache_if_exists", "force_redownload"):
        raise DniaError(
            f"download_mode {mode!r}: expected 'reuse_dataset_if_exists' or 'force_redownload'"
        )
    return mode


def _request(root: Path, name: str, kwargs: Mapping[str, Any]) -> _Request:
    """What the table is built from (the cache key's inputs), paths resolved."""
    modes = kwargs.get("prompt_modes")
    if isinstance(modes, str):
        modes = (modes,)
    votes = kwargs.get("votes_path")
    return _Request(
        root=root.resolve(),
        name=name,
        embed_audio=bool(kwargs.get("embed_audio", False)),
        votes_path=Path(votes).resolve() if votes else None,
        prompt_modes=tuple(modes) if modes else None,
        rho=check_rho(str(kwargs.get("rho") or "votes")),
        keep_unheard=_flag(kwargs.get("keep_unheard", False), "keep_unheard"),
    )


def _flag(value: Any, name: str) -> bool:
    if not isinstance(value, bool):
        raise DniaError(f"{name} must be True or False, not {value!r}")
    return value


def _read_meta(entry: Path) -> dict[str, Any] | None:
    """A cache entry's ``dataset.json``, or None where it is absent or unreadable."""
    if (entry / "dataset.json").is_file():
        with contextlib.suppress(OSError, ValueError):
            return json.loads((entry / "dataset.json").read_text(encoding="utf-8"))
    return None


def _uncached_message(rcache: Path, exc: OSError) -> str:
    return (
        f"cannot write the dnia cache in {rcache} ({exc.strerror or exc}): the "
        "tables are held in memory; set DNIA_CACHE_DIR or cache_dir= to a "
        "writable folder"
    )


def _open_entry(
    entry: Path,
    meta: Mapping[str, Any],
    request: _Request,
    split: str | None,
    decode_audio: bool,
    kwargs: Mapping[str, Any],
) -> Any:
    """Open a cache entry's memory-mapped Arrow files as ``datasets`` objects."""
    import datasets  # deferred: datasets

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
    import datasets  # deferred: datasets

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
    import datasets  # deferred: datasets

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
    import datasets  # deferred: datasets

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
