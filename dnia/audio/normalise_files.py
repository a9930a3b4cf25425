"""Normalise one clip on disk, crash-safely: ``--out`` copies and ``--in-place`` replacements.

Every write is atomic (:mod:`dnia.fsutil`: a temporary file in the same
folder, fsync, rename), so a kill leaves each file either as it was or
complete, and a re-run finishes the job with the same bytes as an
uninterrupted run:

* ``--out``: the result is always computed from ROOT's file, and the
  destination is rewritten only where it differs;
* ``--in-place``: the original is written to ``ROOT/.originals/audio/``
  before the file is replaced; where that backup exists the gain is computed
  from it, so an interrupted run cannot normalise twice.  A file that differs
  from its backup and from the backup's result is left alone (an error).

:func:`process_clip` is module level so :func:`dnia.parallel.map_ordered`
can run it in worker processes; tasks and results are plain picklable data.
"""

from __future__ import annotations

import errno
import os
import stat
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia.audio.facts import AudioFacts, measure_bytes
from dnia.audio.normalise_clip import (
    MISSING,
    SKIPPED,
    UNCHANGED,
    ClipOutcome,
    normalise_bytes,
    skipped_outcome,
)
from dnia.findings import ERROR, WARNING
from dnia.fsutil import atomic_write_bytes, read_regular

#: Where ``--in-place`` keeps the originals, relative to ROOT.
BACKUP_DIR = ".originals"


@dataclass(frozen=True)
class ClipTask:
    """One file to normalise (picklable, for worker processes).

    ``source`` is read; ``dest`` is written (``None`` in a dry run); in place
    ``dest == source`` and ``backup`` is where the original is kept (``None``
    without backups).
    """

    clip_id: str
    audio_name: str
    row: int
    rel: str
    source: str
    dest: str | None
    backup: str | None
    in_place: bool
    target_db: float
    true_peak: bool
    tolerance_db: float


@dataclass
class ClipResult:
    """What happened to one file: its audit row, its findings and the facts of the file now.

    Attributes
    ----------
    rel:
        The file as findings name it (``audio/LU_001.wav``).
    action:
        ``normalised``, ``unchanged``, ``skipped`` or ``missing``.
    peak_kind:
        ``sample`` or ``true`` (4x oversampled).
    peak_before_dbfs, gain_db, peak_after_dbfs:
        The file as ROOT holds it (in place: as found by this run), the gain
        this run applied (0.0 when none) and the file as written.
    clipped_samples_before:
        Clipped samples in the source the gain was computed from.
    sha256_before, sha256_after:
        Checksums of the same two files.
    facts_after:
        Facts of the file now in place (for the manifest); ``None`` when absent.
    written:
        Whether this run wrote the file.
    """

    clip_id: str
    audio_name: str
    row: int
    rel: str
    action: str
    peak_kind: str
    peak_before_dbfs: float | None = None
    gain_db: float = 0.0
    peak_after_dbfs: float | None = None
    clipped_samples_before: int | None = None
    sha256_before: str | None = None
    sha256_after: str | None = None
    note: str = ""
    findings: list[tuple[str, str, str]] = field(default_factory=list)
    facts_after: AudioFacts | None = None
    written: bool = False

    def audit_row(self) -> list[str]:
        def db(v: float | None) -> str:
            return "" if v is None else f"{v:.3f}"

        gain = 0.0 if self.gain_db == 0 else self.gain_db
        return [
            self.clip_id,
            self.audio_name,
            self.action,
            self.peak_kind,
            db(self.peak_before_dbfs),
            "" if self.action == MISSING else f"{gain:.3f}",
            db(self.peak_after_dbfs),
            "" if self.clipped_samples_before is None else str(self.clipped_samples_before),
            self.sha256_before or "",
            self.sha256_after or "",
            self.note,
        ]


def _result(task: ClipTask, outcome: ClipOutcome, **extra: Any) -> ClipResult:
    kind = "true" if task.true_peak else "sample"
    return ClipResult(
        clip_id=task.clip_id,
        audio_name=task.audio_name,
        row=task.row,
        rel=task.rel,
        action=outcome.action,
        peak_kind=kind,
        peak_before_dbfs=outcome.peak_before_dbfs,
        gain_db=outcome.gain_db,
        peak_after_dbfs=outcome.peak_after_dbfs,
        clipped_samples_before=outcome.clipped_samples,
        sha256_before=outcome.before.sha256 or None,
        sha256_after=outcome.after.sha256 or None,
        findings=list(outcome.findings),
        facts_after=outcome.after,
        **extra,
    )


def _read(path: Path) -> bytes | None:
    """The file's bytes, ``None`` when it does not exist (other OS errors propagate).

    Only a regular file is read: a FIFO, socket or device named like a clip
    raises :class:`~dnia.fsutil.NotARegularFile` at once instead of blocking.
    """
    try:
        return read_regular(path)
    except FileNotFoundError:
        return None


def default_mode() -> int:
    """Permission bits a new file gets under the current umask (0o666 minus the umask)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def _write(
    path: Path,
    data: bytes,
    like: os.stat_result,
    *,
    mode: int | None = None,
    keep_times: bool = False,
) -> None:
    """Replace ``path`` atomically with ``data``.

    Permissions are ``mode`` or those of ``like`` (the file replaced); with
    ``keep_times`` the access and modification times of ``like`` too.
    """
    atomic_write_bytes(path, data)
    os.chmod(path, stat.S_IMODE(like.st_mode) if mode is None else mode)
    if keep_times:
        os.utime(path, ns=(like.st_atime_ns, like.st_mtime_ns))


def _missing(task: ClipTask) -> ClipResult:
    return ClipResult(
        clip_id=task.clip_id,
        audio_name=task.audio_name,
        row=task.row,
        rel=task.rel,
        action=MISSING,
        peak_kind="true" if task.true_peak else "sample",
        note="no audio file",
        findings=[
            (
                WARNING,
                "audio.missing",
                f"{task.rel}: missing; nothing to normalise (annotation row {task.row} names it)",
            )
        ],
    )


def _unopenable(task: ClipTask, exc: OSError) -> ClipResult:
    result = _missing(task)
    result.action = SKIPPED
    result.note = "cannot open"
    result.findings = [
        (ERROR, "audio.unreadable", f"{task.rel}: cannot open ({exc.strerror or exc}); left as is")
    ]
    return result


def _write_failed(result: ClipResult, task: ClipTask, path: Path, exc: OSError) -> ClipResult:
    """A write that failed (other than a full disk, which stops the run) as an error finding."""
    if exc.errno == errno.ENOSPC:
        raise exc
    result.findings.append(
        (
            ERROR,
            "normalise.write",
            f"{task.rel}: cannot write {path} ({exc.strerror or exc}); the file there is as it was",
        )
    )
    result.action = SKIPPED
    result.written = False
    return result


def _normalise(task: ClipTask, data: bytes) -> ClipOutcome:
    return normalise_bytes(
        data,
        task.rel,
        target_db=task.target_db,
        true_peak=task.true_peak,
        tolerance_db=task.tolerance_db,
    )


def _run_out(task: ClipTask) -> ClipResult:
    """``--out``: compute from the source, write the destination where it differs."""
    src = Path(task.source)
    try:
        data = _read(src)
    except OSError as exc:
        return _unopenable(task, exc)
    if data is None:
        return _missing(task)
    outcome = _normalise(task, data)
    final = outcome.output if outcome.output is not None else data
    result = _result(task, outcome)
    if outcome.action == SKIPPED:
        result.note = "copied as is"
    if task.dest is not None:
        dest = Path(task.dest)
        try:
            existing = _read(dest)
        except OSError:
            existing = None
        if existing != final:
            copy = outcome.output is None
            try:
                _write(dest, final, src.stat(), mode=default_mode(), keep_times=copy)
            except OSError as exc:
                result.facts_after = None
                result.sha256_after = None
                result.peak_after_dbfs = None
                return _write_failed(result, task, dest, exc)
            result.written = True
    return result


def _run_in_place(task: ClipTask) -> ClipResult:
    """``--in-place``: compute from the backup original where one exists, replace atomically."""
    cur = Path(task.source)
    bak = Path(task.backup) if task.backup else None
    try:
        current = _read(cur)
        original = _read(bak) if bak is not None else None
    except OSError as exc:
        return _unopenable(task, exc)
    if current is None:
        return _missing(task)
    if original is None or original == current:
        # Nothing done to this file yet (or only its backup written): work from it.
        outcome = _normalise(task, current)
        result = _result(task, outcome)
        if outcome.output is not None and task.dest is not None:
            like = cur.stat()
            target = cur
            try:
                if bak is not None and original is None:
                    target = bak
                    _write(bak, current, like, keep_times=True)
                    original = current
                target = cur
                _write(cur, outcome.output, like)
            except OSError as exc:
                result.facts_after = outcome.before
                result.sha256_after = outcome.before.sha256
                result.peak_after_dbfs = outcome.peak_before_dbfs
                result.gain_db = 0.0
                return _write_failed(result, task, target, exc)
            result.written = True
        if original is not None:
            result.note = f"original kept in {BACKUP_DIR}/{task.rel}"
        return result
    # The file differs from its backup: done earlier from the backup, or changed since.
    outcome = _normalise(task, original)
    if outcome.output is not None and outcome.output == current:
        done = ClipOutcome(
            UNCHANGED,
            outcome.after,
            outcome.after,
            outcome.peak_after_dbfs,
            outcome.peak_after_dbfs,
            0.0,
            [f for f in outcome.findings if f[1] == "audio.clipping"],
            clipped_samples=outcome.clipped_samples,
        )
        result = _result(task, done)
        result.note = (
            f"normalised earlier from {BACKUP_DIR}/{task.rel} "
            f"(peak {outcome.peak_before_dbfs:.3f} dBFS, gain {outcome.gain_db:.3f} dB)"
        )
        return result
    facts = measure_bytes(current, task.rel)
    skipped = skipped_outcome(
        facts,
        "normalise.backup",
        f"{task.rel}: differs from its original {BACKUP_DIR}/{task.rel} and from what "
        "normalising that original gives (changed since, or another target); left as is. "
        f"Move {BACKUP_DIR}/{task.rel} away to normalise the file as it is now",
        facts.peak_dbfs,
    )
    return _result(task, skipped)


def process_clip(task: ClipTask) -> ClipResult:
    """Normalise one file as ``task`` says (module level: runs in worker processes)."""
    return _run_in_place(task) if task.in_place else _run_out(task)
