"""Peak normalisation of a DNIA root (``dnia normalise``): one constant gain per clip.

The release claims every clip is "normalized with a headroom of -2dB"; the
real clips are not.  :func:`normalise_root` moves each clip's sample peak
(or its 4x oversampled true peak) to the target within
:data:`TOLERANCE_DB` and changes nothing else: not the sample rate, the
channels, the length or the sample format.  What happens to each clip is
decided by :func:`dnia.audio.normalise_clip.normalise_bytes`; how it is
written, crash-safely, by :mod:`dnia.audio.normalise_files`.

``out=DIR``
    a complete new root: ``audio/``, ``annotation.csv`` (the same bytes),
    a fresh ``data_manifest.csv`` and ``normalise_audit.csv`` (one row per
    file: peak before, gain, peak after, clipped samples, action).  ROOT is
    only read.  A folder that is not empty must be an earlier (perhaps
    interrupted) ``--out`` run from this same ROOT, recognised by the marker
    ``.dnia-output.json`` that run left in it, never by its contents; a
    re-run rewrites only what differs.  The output may not be, hold or lie
    inside anything ROOT holds.
``in_place=True``
    each clip in ``ROOT/audio`` is replaced atomically; the original is kept
    first in ``ROOT/.originals/audio/`` (and a ``data_manifest.csv`` ROOT
    had, in ``ROOT/.originals/``) unless ``backup=False``.  The fresh
    manifest and the audit are written to ROOT.

Re-running after a kill finishes the job and gives the same audio bytes as
an uninterrupted run.  The root written (ROOT in place, OUT otherwise) is
locked for the run (:mod:`dnia.lock`): a second run on it stops at once.

The module is over 500 lines because it holds the whole run over a root (the
checks of ``--out`` and ``--in-place``, the lock, the audit and the files it
writes); the work on one clip is in :mod:`dnia.audio.normalise_clip` and the
file swaps in :mod:`dnia.audio.normalise_files`.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import io
import math
import os
import stat
from collections import Counter
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia import manifest as manifest_mod
from dnia.audio.normalise_clip import (
    ACTIONS,
    MISSING,
    NORMALISED,
    SKIPPED,
    TARGET_PEAK_DBFS,
    TOLERANCE_DB,
    UNCHANGED,
    ClipOutcome,
    normalise_bytes,
)
from dnia.audio.normalise_files import (
    BACKUP_DIR,
    ClipResult,
    ClipTask,
    default_mode,
    process_clip,
)
from dnia.errors import DniaError, RootError
from dnia.findings import Report
from dnia.fsutil import TMP_PREFIX, atomic_copy, atomic_write_text, clean_temporaries
from dnia.lock import LOCK_NAME, root_lock
from dnia.outputs import MARKER, OutputRefused, check_output, read_marker, write_marker
from dnia.parallel import map_ordered
from dnia.root import Root, open_root
from dnia.sources import ClipRecord

__all__ = [
    "ACTIONS",
    "AUDIT_COLUMNS",
    "AUDIT_NAME",
    "BACKUP_DIR",
    "MISSING",
    "NORMALISED",
    "SKIPPED",
    "TARGET_PEAK_DBFS",
    "TARGET_RANGE_DB",
    "TOLERANCE_DB",
    "UNCHANGED",
    "ClipOutcome",
    "ClipResult",
    "NormaliseRun",
    "normalise_bytes",
    "normalise_root",
    "render_audit",
    "render_plan",
]

#: Targets accepted, dBFS (exclusive at 0: a 0 dBFS target clips integer PCM).
TARGET_RANGE_DB = (-30.0, 0.0)

AUDIT_NAME = "normalise_audit.csv"
#: Columns of ``normalise_audit.csv``, one row per audio file of the annotation.
AUDIT_COLUMNS: tuple[str, ...] = (
    "clip_id",
    "audio_name",
    "action",
    "peak",
    "peak_before_dbfs",
    "gain_db",
    "peak_after_dbfs",
    "clipped_samples_before",
    "sha256_before",
    "sha256_after",
    "note",
)


@dataclass
class NormaliseRun:
    """The outcome of :func:`normalise_root`."""

    report: Report
    results: list[ClipResult]
    mode: str  # "out" | "in-place" | "plan"
    root: Path
    out_root: Path | None
    dry_run: bool
    target_db: float
    true_peak: bool
    written: list[Path] = field(default_factory=list)

    @property
    def counts(self) -> dict[str, int]:
        c = Counter(r.action for r in self.results)
        return {a: c.get(a, 0) for a in ACTIONS}


def render_audit(
    results: Sequence[ClipResult], earlier: Mapping[str, list[str]] | None = None
) -> str:
    """The audit CSV (LF line ends, :data:`AUDIT_COLUMNS`).

    ``earlier`` maps ``audio_name`` to the row an earlier run wrote.  A file
    this run left alone (not written, ``unchanged``) that is still the file
    the earlier row describes (same ``sha256_after`` and peak kind) keeps
    that row: the audit says how each file came to be, so a second run over
    its own output changes no byte of it.
    """
    earlier = earlier or {}
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(AUDIT_COLUMNS)
    i_sha, i_kind = AUDIT_COLUMNS.index("sha256_after"), AUDIT_COLUMNS.index("peak")
    for r in results:
        row = r.audit_row()
        prior = earlier.get(r.audio_name)
        if (
            prior is not None
            and not r.written
            and r.action == UNCHANGED
            and r.sha256_after
            and prior[i_sha] == r.sha256_after
            and prior[i_kind] == row[i_kind]
        ):
            row = prior
        w.writerow(row)
    return buf.getvalue()


def _read_audit(path: Path) -> dict[str, list[str]]:
    """The rows of an earlier audit by ``audio_name`` (empty when absent or of another layout)."""
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError):
        return {}
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != AUDIT_COLUMNS:
        return {}
    i_name = AUDIT_COLUMNS.index("audio_name")
    return {r[i_name]: r for r in rows[1:] if len(r) == len(AUDIT_COLUMNS)}


def render_plan(results: Sequence[ClipResult]) -> str:
    """A table of clips: action, peak before, gain, peak after, note."""
    lines = [
        f"{'clip':<12} {'action':<11} {'peak dBFS':>9} {'gain dB':>8} {'after dBFS':>10}  note"
    ]

    def db(v: float | None) -> str:
        return "-" if v is None else f"{v:.2f}"

    for r in results:
        gain = "-" if r.action == MISSING else f"{r.gain_db:+.2f}"
        note = r.note or "; ".join(f[1] for f in r.findings)
        lines.append(
            f"{r.clip_id:<12} {r.action:<11} {db(r.peak_before_dbfs):>9} {gain:>8} "
            f"{db(r.peak_after_dbfs):>10}  {note}".rstrip()
        )
    return "\n".join(lines)


def _check_target(target_db: float) -> None:
    lo, hi = TARGET_RANGE_DB
    if not (math.isfinite(target_db) and lo <= target_db < hi):
        raise DniaError(
            f"target {target_db} dBFS: expected a peak level from {lo:g} up to (not including) "
            f"{hi:g} dBFS"
        )


#: The command name in the marker of a ``--out`` folder.
MARKER_COMMAND = "normalise"


def _check_out(root: Root, out: Path) -> Path:
    """Refuse an output folder that is, holds or overlaps anything ROOT holds."""
    if out.exists() and not out.is_dir():
        raise OutputRefused(f"--out {out}: exists and is not a folder")
    try:
        return check_output(out, option="--out", roots=[root.path], output_is_root=True)
    except OutputRefused as exc:
        if out.resolve() == root.path.resolve():
            raise OutputRefused(f"{exc}; use --in-place to replace ROOT's audio") from None
        raise


def _prepare_out(root: Root, out: Path) -> None:
    """Create OUT (or accept an earlier run's OUT for this ROOT) and copy the annotation.

    A folder that is not empty is accepted only when it holds the marker an
    earlier ``dnia normalise --out`` of this same ROOT left in it: a folder
    holding the same ``annotation.csv`` is not enough (it may be another
    copy of the release, with other recordings).
    """
    source = str(root.path.resolve())
    ignored = (TMP_PREFIX, LOCK_NAME)
    others = [p for p in out.iterdir() if not p.name.startswith(ignored)] if out.is_dir() else []
    if others:
        marker = read_marker(out)
        if marker is None or marker.get("command") != MARKER_COMMAND:
            raise OutputRefused(
                f"--out {out}: the folder is not empty and is no output of 'dnia normalise' "
                f"(it holds no {MARKER}); it may be a root of its own, so nothing in it is "
                "replaced; choose a new or empty folder"
            )
        if marker.get("source") != source:
            raise OutputRefused(
                f"--out {out}: written by 'dnia normalise' from another root "
                f"({marker.get('source')}), not from {source}; choose a new or empty folder"
            )
    out.mkdir(parents=True, exist_ok=True)
    if not others:
        write_marker(out, MARKER_COMMAND, source=source)
    clean_temporaries(out)
    clean_temporaries(out / "audio")
    (out / "audio").mkdir(parents=True, exist_ok=True)
    out_ann = out / root.annotation_path.name
    if not (out_ann.is_file() and out_ann.read_bytes() == root.annotation_path.read_bytes()):
        atomic_copy(root.annotation_path, out_ann)
        os.chmod(out_ann, default_mode())


def _tasks(
    root: Root,
    records: Sequence[ClipRecord],
    *,
    mode: str,
    dry_run: bool,
    out: Path | None,
    backup: bool,
    target_db: float,
    true_peak: bool,
    tolerance_db: float,
) -> list[ClipTask]:
    tasks = []
    seen: set[str] = set()
    for r in records:
        if r.audio_name in seen:
            continue
        seen.add(r.audio_name)
        rel = f"{root.audio_dir.name}/{r.audio_name}"
        source = root.audio_path(r)
        if mode == "in-place":
            dest: Path | None = source
        elif out is not None:
            dest = out / "audio" / r.audio_name
        else:
            dest = None
        tasks.append(
            ClipTask(
                clip_id=r.clip_id,
                audio_name=r.audio_name,
                row=r.row,
                rel=rel,
                source=str(source),
                dest=None if dry_run or dest is None else str(dest),
                backup=str(root.path / BACKUP_DIR / rel) if mode == "in-place" and backup else None,
                in_place=mode == "in-place",
                target_db=target_db,
                true_peak=true_peak,
                tolerance_db=tolerance_db,
            )
        )
    return tasks


def normalise_root(
    path: str | Path,
    *,
    out: str | Path | None = None,
    in_place: bool = False,
    target_db: float = TARGET_PEAK_DBFS,
    true_peak: bool = False,
    backup: bool = True,
    dry_run: bool = False,
    jobs: int | None = 1,
    strict: bool = False,
    tolerance_db: float = TOLERANCE_DB,
    show_progress: bool | None = None,
) -> NormaliseRun:
    """Peak-normalise every clip of a DNIA root; see the module docstring.

    Parameters
    ----------
    path:
        The root (``annotation.csv`` and ``audio/``).
    out:
        Write a complete new root here (ROOT is only read).
    in_place:
        Replace ROOT's audio instead (exactly one of ``out`` and
        ``in_place``, unless ``dry_run``).
    target_db:
        Target peak, dBFS, in :data:`TARGET_RANGE_DB`.
    true_peak:
        Measure the 4x oversampled true peak instead of the sample peak.
    backup:
        In place: keep each original in ``ROOT/.originals/audio/`` first.
    dry_run:
        Measure and plan, write nothing.
    jobs:
        Worker processes (``None`` or 0: one per core).
    strict:
        Warnings (clipped sources, missing audio) fail the report too.
    tolerance_db:
        How close to the target counts as done, dB.

    Returns
    -------
    NormaliseRun
        The findings (``report.exit_code`` is 0 or 1) and one result per file.

    Raises
    ------
    DniaError
        For a usage error (both or neither of ``out`` and ``in_place``, a bad
        target, an output folder that would overwrite ROOT) or a root that
        cannot be read (exit code 2).
    """
    _check_arguments(target_db, tolerance_db, out=out, in_place=in_place, dry_run=dry_run)
    root = open_root(path)
    records = root.records()
    if not root.audio_dir.is_dir():
        raise RootError(f"{root.path}: no {root.audio_dir.name}/ folder; nothing to normalise")
    mode = "in-place" if in_place else ("out" if out is not None else "plan")
    out_root = _check_out(root, Path(out)) if out is not None else None
    with contextlib.ExitStack() as stack:
        if not dry_run:
            _lock_written_root(stack, root, out_root, mode)
        return _normalise_locked(
            root,
            records,
            mode=mode,
            out_root=out_root,
            target_db=target_db,
            true_peak=true_peak,
            backup=backup,
            dry_run=dry_run,
            jobs=jobs,
            strict=strict,
            tolerance_db=tolerance_db,
            show_progress=show_progress,
        )
    raise AssertionError("unreachable")  # pragma: no cover - the with block returns


def _check_arguments(
    target_db: float,
    tolerance_db: float,
    *,
    out: str | Path | None,
    in_place: bool,
    dry_run: bool,
) -> None:
    """Raise :class:`DniaError` for a bad target or tolerance, or not one of --out / --in-place."""
    _check_target(target_db)
    if not (math.isfinite(tolerance_db) and 0 < tolerance_db <= 0.1):
        raise DniaError(f"tolerance {tolerance_db} dB: expected a value in (0, 0.1]")
    if out is not None and in_place:
        raise DniaError("give either --out DIR or --in-place, not both")
    if out is None and not in_place and not dry_run:
        raise DniaError("give --out DIR (write a normalised copy) or --in-place")


def _lock_written_root(
    stack: contextlib.ExitStack, root: Root, out_root: Path | None, mode: str
) -> None:
    """Hold the lock of the root the run writes (ROOT in place, else OUT, made first)."""
    if mode == "in-place":
        stack.enter_context(root_lock(root.path, "normalise --in-place"))
    elif out_root is not None:
        try:
            out_root.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            _raise_write_error(exc)
        stack.enter_context(root_lock(out_root, "normalise --out"))


def _normalise_locked(
    root: Root,
    records: Sequence[ClipRecord],
    *,
    mode: str,
    out_root: Path | None,
    target_db: float,
    true_peak: bool,
    backup: bool,
    dry_run: bool,
    jobs: int | None,
    strict: bool,
    tolerance_db: float,
    show_progress: bool | None,
) -> NormaliseRun:
    """:func:`normalise_root` once the output is checked and (unless a dry run) locked."""
    try:
        if out_root is not None and not dry_run:
            _prepare_out(root, out_root)
        if mode == "in-place" and not dry_run:
            clean_temporaries(root.audio_dir)
            clean_temporaries(root.path / BACKUP_DIR / root.audio_dir.name)
    except OSError as exc:
        _raise_write_error(exc)

    tasks = _tasks(
        root,
        records,
        mode=mode,
        dry_run=dry_run,
        out=out_root,
        backup=backup,
        target_db=target_db,
        true_peak=true_peak,
        tolerance_db=tolerance_db,
    )
    results = list(
        map_ordered(
            process_clip,
            tasks,
            jobs=jobs,
            desc="normalising",
            show_progress=show_progress,
            label=lambda t: f"{t.clip_id} ({t.rel})",
        )
    )

    report = _findings(results, root, records, mode=mode, strict=strict)
    run = NormaliseRun(
        report=report,
        results=results,
        mode=mode,
        root=root.path,
        out_root=out_root,
        dry_run=dry_run,
        target_db=target_db,
        true_peak=true_peak,
    )
    if not dry_run:
        try:
            _write_root_files(run, root, records, backup=backup)
        except OSError as exc:
            _raise_write_error(exc)
    report.summary = _summary(run, tolerance_db)
    return run


def _summary(run: NormaliseRun, tolerance_db: float) -> dict[str, Any]:
    """The report's summary: what was asked, and the clips per action."""
    return {
        "root": str(run.root),
        "mode": run.mode,
        "out": str(run.out_root) if run.out_root else None,
        "dry_run": run.dry_run,
        "target_dbfs": run.target_db,
        "peak": "true" if run.true_peak else "sample",
        "tolerance_db": tolerance_db,
        "clips": len(run.results),
        **run.counts,
        "files_written": sum(1 for r in run.results if r.written),
    }


def _findings(
    results: Sequence[ClipResult],
    root: Root,
    records: Sequence[ClipRecord],
    *,
    mode: str,
    strict: bool,
) -> Report:
    """The report of a run: every clip's findings, then the audio files no row names."""
    report = Report(strict=strict)
    for res in results:
        for severity, check, message in res.findings:
            report.add(severity, check, message, clip_id=res.clip_id, file=res.rel, row=res.row)
    named = {r.audio_name for r in records}
    for p in root.audio_files():
        if p.name not in named:
            report.warning(
                "audio.extra",
                f"{root.audio_dir.name}/{p.name}: no annotation row names this file; "
                "not normalised" + ("" if mode == "in-place" else " and not copied"),
                file=f"{root.audio_dir.name}/{p.name}",
            )
    return report


def _raise_write_error(exc: OSError) -> None:
    """An OS error while writing as a one-line :class:`DniaError` (a full disk is left as it is)."""
    if exc.errno == errno.ENOSPC:
        raise exc
    raise DniaError(f"cannot write {exc.filename or 'the output'}: {exc.strerror or exc}") from None


def _write_text_if_changed(path: Path, text: str) -> bool:
    """Write ``text`` atomically unless ``path`` already holds exactly it.

    A replaced file keeps its permissions; a new one gets the umask's.
    """
    try:
        if path.read_bytes() == text.encode("utf-8"):
            return False
        mode = stat.S_IMODE(path.stat().st_mode)
    except FileNotFoundError:
        mode = default_mode()
    atomic_write_text(path, text)
    os.chmod(path, mode)
    return True


def _write_root_files(
    run: NormaliseRun, root: Root, records: Sequence[ClipRecord], *, backup: bool
) -> None:
    """The fresh manifest and the audit, in OUT or (in place) in ROOT.

    In place with backups, a manifest ROOT already had is kept first in
    ``ROOT/.originals/`` (once: a later run does not overwrite that copy).
    """
    target = run.out_root if run.out_root is not None else root.path
    facts = {r.audio_name: r.facts_after for r in run.results}
    rows = [manifest_mod.row_for(rec, facts.get(rec.audio_name)) for rec in records]
    manifest_path = target / root.manifest_path.name
    text = manifest_mod.render(rows)
    if run.mode == "in-place" and backup and manifest_path.is_file():
        kept = root.path / BACKUP_DIR / root.manifest_path.name
        if not kept.exists() and manifest_path.read_bytes() != text.encode("utf-8"):
            atomic_copy(manifest_path, kept)
            os.chmod(kept, stat.S_IMODE(manifest_path.stat().st_mode))
    audit_path = target / AUDIT_NAME
    audit = render_audit(run.results, earlier=_read_audit(audit_path))
    for p, t in ((manifest_path, text), (audit_path, audit)):
        if _write_text_if_changed(p, t):
            run.written.append(p)
