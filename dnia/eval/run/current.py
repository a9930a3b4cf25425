"""Which results of an output folder are current: the run record ``DIR/results/current.json``.

A results file keeps every row ever appended (it is also the cache), so it
may hold rows scored against another label, rho*, prompt, or for clips the
annotation no longer has.  The run record says which rows the report uses.
After each mode of a run, :func:`record_mode` writes (atomically, under the
lock ``current.json.lock``):

* the run's clips with a fingerprint of each (:func:`clip_fingerprint`: the
  annotation row's content and rho*), and this run becomes the folder's
  latest run;
* for the scorer and mode, the item of each clip (its
  :func:`dnia.eval.results.item_sha256`), replacing what an earlier run of
  the same scorer and mode recorded; a run with ``--permute`` also records
  its name (``permute``) and, per rotation of the options other than the
  paper's order, the item of each clip (``rotations``: rotation -> clip ->
  item hash).

**Current** (:func:`current_rows`) means: the clips of the folder's latest
run, as that run read them.  A result is current when it is the item the
latest run of its scorer and mode recorded for one of those clips, and that
run saw the clip with the same fingerprint.  So a re-run on a cut
annotation, with changed labels or another votes CSV makes the results of
removed or changed clips (of every model and mode of the folder) not
current; results of other models and modes on unchanged clips stay, so a
folder can compare several models run one after the other.  The cue tables
are not in the fingerprint: a cue mode's results stay current until that
mode is run again (when a changed cue block changes its prompts).

A job of ``dnia eval --shard I/N`` keeps its own record,
``current.shard-I-of-N.json``, which also names its shard and the whole
selection; :mod:`dnia.eval.run.record_merge` reads the shards' records with
this one as one record, which :func:`current_rows` uses.

Folders written before the record existed have none; the report then says
to re-run (which scores nothing already in the results and writes it).
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import time
from collections.abc import Iterable, Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.eval.append_log import canonical_json
from dnia.eval.results import RESULTS_DIR, row_key
from dnia.eval.shards import Shard, with_shard
from dnia.fsutil import atomic_write_text
from dnia.lock import flocked

RECORD_NAME = "current.json"
#: The record's format number (a record of another number is refused, naming it).
RECORD_FORMAT = 1


def record_path(out_dir: str | Path, shard: Shard | None = None) -> Path:
    """Where the run record of ``out_dir`` is (a shard's: ``current.shard-I-of-N.json``)."""
    return with_shard(Path(out_dir) / RESULTS_DIR / RECORD_NAME, shard)


def clip_fingerprint(record: Any, label_row: Mapping[str, Any]) -> str:
    """What identifies a clip as a run read it: its annotation row and its rho*.

    Parameters
    ----------
    record:
        A :class:`dnia.sources.ClipRecord` (its ``content_sha256`` covers the
        audio name, type, transcription, options and answer).
    label_row:
        Its row of :func:`dnia.clips_table.clip_rows` (``label_distribution`` and
        ``label_source``).
    """
    text = canonical_json(
        {
            "content": record.content_sha256(),
            "label_distribution": [float(x) for x in label_row["label_distribution"]],
            "label_source": label_row["label_source"],
        }
    )
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class RunInfo:
    """One run, as the record keeps it.

    Attributes
    ----------
    run_id:
        A unique name of the run.
    clips:
        The run's clips (annotation order) and their :func:`clip_fingerprint`.
    root:
        The DNIA root it read, absolute (records of older versions may hold it as given).
    started:
        When it started (UTC, ISO 8601).
    shard:
        The shard of ``--shard I/N`` it scored (``None``: every clip); its
        ``clips`` are then the shard's.
    selection:
        For a shard: every clip id ``--limit`` kept before sharding, in
        annotation order (the report merges the shards in this order).
    """

    run_id: str
    clips: dict[str, str]
    root: str = ""
    started: str = field(default_factory=lambda: time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()))
    shard: Shard | None = None
    selection: tuple[str, ...] = ()

    @classmethod
    def new(
        cls,
        clips: Mapping[str, str],
        root: str | Path = "",
        shard: Shard | None = None,
        selection: Iterable[str] = (),
    ) -> RunInfo:
        """A run with a fresh id (``root`` recorded absolute, so the report finds it from anywhere)."""
        where = str(Path(root).resolve()) if str(root) else ""
        run_id = f"{time.time_ns():x}-{os.getpid()}"
        return cls(run_id, dict(clips), where, shard=shard, selection=tuple(selection))

    def entry(self) -> dict[str, Any]:
        """The run as the record keeps it under ``runs``."""
        out: dict[str, Any] = {"clips": self.clips, "root": self.root, "started": self.started}
        if self.shard is not None:
            out["shard"] = [self.shard.index, self.shard.count]
            out["selection"] = list(self.selection)
        return out


@contextlib.contextmanager
def _locked(path: Path) -> Iterator[None]:
    """Hold ``path.lock`` (waiting for it) while the record ``path`` is rewritten."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with flocked(path.with_name(path.name + ".lock")):  # short: held only to rewrite the record
        yield


def _check_shape(data: Mapping[str, Any]) -> None:
    """Raise ValueError where the record is not what :func:`record_mode` writes."""

    def mapping(value: Any, what: str) -> Mapping[str, Any]:
        if not isinstance(value, dict):
            raise ValueError(f"{what} is not an object")
        return value

    for name in ("latest", "runs", "scorers"):
        if name not in data:
            raise ValueError(f"missing {name}")
    for run_id, run in mapping(data["runs"], "runs").items():
        mapping(mapping(run, f"run {run_id}").get("clips"), f"the clips of run {run_id}")
    for key, scorer in mapping(data["scorers"], "scorers").items():
        modes = mapping(mapping(scorer, f"scorer {key[:10]}").get("modes"), f"scorer {key[:10]}")
        for mode, entry in modes.items():
            entry = mapping(entry, f"mode {mode}")
            mapping(entry.get("items"), f"the items of mode {mode}")
            for rotation, items in mapping(
                entry.get("rotations", {}), f"the rotations of mode {mode}"
            ).items():
                mapping(items, f"the items of rotation {rotation} of mode {mode}")
            if not isinstance(entry.get("run"), str):
                raise ValueError(f"mode {mode} names no run")


def read_record(out_dir: str | Path, shard: Shard | None = None) -> dict[str, Any] | None:
    """The run record of ``out_dir`` (of its ``shard``), or ``None`` when it has none.

    Raises
    ------
    DniaError
        When the record is unreadable, damaged or of another format.
    """
    path = record_path(out_dir, shard)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError) as exc:
        raise DniaError(f"{path}: cannot read the run record ({exc})") from None
    try:
        data = json.loads(text)
        if not isinstance(data, dict):
            raise ValueError("not an object")
        if data.get("format") != RECORD_FORMAT:
            raise ValueError(f"format {data.get('format')!r}, expected {RECORD_FORMAT}")
        _check_shape(data)
    except ValueError as exc:
        raise DniaError(
            f"{path}: not a valid run record ({exc}); move it away and re-run "
            "'dnia eval' into this folder to write it again (nothing already scored is scored again)"
        ) from None
    return data


def record_mode(
    out_dir: str | Path,
    run: RunInfo,
    *,
    scorer_key: str,
    spec: str,
    mode: str,
    items: Mapping[str, str],
    permute: str = "none",
    rotations: Mapping[str, Mapping[str, str]] | None = None,
) -> None:
    """Record that ``run`` finished ``mode`` with scorer ``scorer_key``: ``items`` (clip -> item sha).

    ``permute`` and ``rotations`` (rotation -> clip -> item sha, the paper's
    order left out) are recorded where ``permute`` is not ``"none"``.
    ``run`` becomes the folder's latest run; runs no longer referenced are dropped.  A
    shard's run (``run.shard``) is recorded in the shard's own record
    (:func:`record_path`), so the N jobs of an array never rewrite one file.
    """
    path = record_path(out_dir, run.shard)
    with _locked(path):
        data = read_record(out_dir, run.shard) or {
            "format": RECORD_FORMAT,
            "latest": None,
            "runs": {},
            "scorers": {},
        }
        data["runs"][run.run_id] = run.entry()
        data["latest"] = run.run_id
        scorer = data["scorers"].setdefault(scorer_key, {"spec": spec, "modes": {}})
        scorer["spec"] = spec
        entry: dict[str, Any] = {"run": run.run_id, "items": dict(items)}
        if permute != "none":
            entry["permute"] = permute
            entry["rotations"] = {r: dict(m) for r, m in (rotations or {}).items()}
        scorer["modes"][mode] = entry
        used = {m["run"] for s in data["scorers"].values() for m in s["modes"].values()}
        data["runs"] = {k: v for k, v in data["runs"].items() if k in used}
        text = json.dumps(data, ensure_ascii=False, separators=(",", ":"))
        atomic_write_text(path, text + "\n")


@dataclass(frozen=True)
class CurrentRows:
    """The current rows of a folder (see the module docstring) and what was left out.

    Attributes
    ----------
    rows:
        One row per scorer, mode and clip: scorers and modes in the order
        they were first recorded, clips in the latest run's order.
    ignored:
        Rows of the results files that are not current (other clips, other
        inputs, older items).
    clips:
        The latest run's clips.
    rotated:
        Where a mode's latest run had ``--permute``: its current rows of the
        rotations other than the paper's order (the paper's order is in
        ``rows``), each with ``permute`` set to the run's permute name.
    """

    rows: list[dict]
    ignored: int
    clips: list[str]
    rotated: list[dict] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def current_rows(
    out_dir: str | Path,
    rows: Iterable[Mapping[str, Any]],
    *,
    partial: bool = False,
    record: Mapping[str, Any] | None = None,
) -> CurrentRows:
    """The rows of ``rows`` (read from ``out_dir``'s results) that are current.

    The record is the folder's, its shards' records merged
    (:func:`dnia.eval.run.record_merge.folder_record`; ``partial``: a missing
    shard is a note in ``notes``, not an error), or ``record`` where given
    (one shard's, for its own summary).

    Raises
    ------
    DniaError
        When ``out_dir`` has results but no run record (an older folder, or
        no run finished a mode): the message says to re-run; when a shard of
        the latest sharded run is missing and not ``partial``.
    """
    from dnia.eval.run.record_merge import folder_record  # deferred: it reads this module

    index: dict[tuple[str, str, str, str], dict] = {}
    for r in rows:
        index[row_key(r)] = dict(r)
    notes: list[str] = []
    if record is None:
        data, notes = folder_record(out_dir, partial=partial)
    else:
        data = dict(record)
    if data is None:
        raise DniaError(
            f"{record_path(out_dir)}: no run record, so which results are current is unknown "
            "(a folder of an older dnia, or a run that finished no mode); re-run 'dnia eval "
            f"ROOT --model SPEC --out {out_dir}' for each model: results already there are "
            "not scored again"
        )
    latest = data["runs"].get(data["latest"], {}).get("clips", {})
    chosen: list[dict] = []
    rotated: list[dict] = []
    for key, scorer in data["scorers"].items():
        for mode, entry in scorer["modes"].items():
            seen = data["runs"].get(entry["run"], {}).get("clips", {})
            fresh = [c for c, f in latest.items() if seen.get(c) == f]
            chosen += _recorded(index, (key, mode), entry["items"], fresh)
            for items in entry.get("rotations", {}).values():
                found = _recorded(index, (key, mode), items, fresh)
                rotated += [{**r, "permute": entry.get("permute")} for r in found]
    left = len(index) - len(chosen) - len(rotated)
    return CurrentRows(chosen, left, list(latest), rotated, notes)


def _recorded(
    index: Mapping[tuple[str, str, str, str], dict],
    scorer_mode: tuple[str, str],
    items: Mapping[str, str],
    clips: Iterable[str],
) -> list[dict]:
    """The rows of ``index`` that ``items`` (clip -> item sha) names for ``clips``, in their order."""
    key, mode = scorer_mode
    rows = (index.get((key, mode, c, items[c])) for c in clips if c in items)
    return [r for r in rows if r is not None]
