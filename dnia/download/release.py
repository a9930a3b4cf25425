"""``dnia download``: the annotation and the audio archive fetched, verified, laid out and validated."""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from dnia import __version__
from dnia.download.errors import ChecksumError, DownloadError
from dnia.download.settings import (
    ANNOTATION_COMMIT,
    ANNOTATION_PATH,
    ANNOTATION_REPO,
    ANNOTATION_SHA256,
    ARCHIVE_NAME,
    AUDIO_ARCHIVE_SHA256,
    AUDIO_DRIVE_ID,
    DEFAULT_BACKOFF_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT,
    PARTIAL_SUFFIX,
    RECORD_NAME,
    STAGING_DIR,
    annotation_url,
    audio_url,
    default_target,
)
from dnia.download.transfer import ensure_writable, fetch, make_session
from dnia.fsutil import atomic_write_text, fsync_dir, sha256_file
from dnia.ingest import ingest, laid_out_by_dnia
from dnia.root import ANNOTATION, Root

# --- the release -----------------------------------------------------------------------------


def read_record(root: Path) -> dict[str, Any]:
    """``ROOT/download.json`` as a dict (empty where absent).

    Raises
    ------
    DownloadError
        When the file exists but is not a JSON object.
    """
    path = root / RECORD_NAME
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DownloadError(
            f"{path}: unreadable ({exc}); expected the JSON record of an earlier 'dnia download' "
            "(delete it to start afresh)"
        ) from None
    if not isinstance(data, dict):
        raise DownloadError(f"{path}: expected a JSON object")
    return data


def write_record(root: Path, record: dict[str, Any]) -> None:
    """Write ``ROOT/download.json`` atomically."""
    record = {"format": 1, "toolkit_version": __version__, **record}
    atomic_write_text(root / RECORD_NAME, json.dumps(record, indent=2, sort_keys=True) + "\n")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


@dataclass
class DownloadResult:
    """What :func:`download_release` did.

    Attributes
    ----------
    root:
        The root laid out (``annotation.csv``, ``audio/``, ``download.json``).
    annotation:
        ``"downloaded"`` or ``"kept"`` (already present with the pinned sha256).
    archive:
        ``"downloaded"``, ``"reused"`` (a complete verified archive was there),
        ``"skipped"`` (``annotation_only``) or ``"present"`` (already ingested).
    archive_sha256:
        The archive's sha256 (``None`` where no archive was handled).
    recorded:
        True when this run recorded the archive's sha256 for the first time.
    clips:
        Audio files laid out in ``audio/`` by this run.
    """

    root: Path
    annotation: str = "kept"
    archive: str = "skipped"
    archive_sha256: str | None = None
    recorded: bool = False
    clips: int = 0
    notes: list[str] = field(default_factory=list)


def download_release(
    target: str | Path | None = None,
    *,
    annotation_only: bool = False,
    force: bool = False,
    keep_archive: bool = False,
    github_base: str | None = None,
    drive_base: str | None = None,
    timeout: float | tuple[float, float] = DEFAULT_TIMEOUT,
    retries: int = DEFAULT_RETRIES,
    backoff: float = DEFAULT_BACKOFF_S,
    show_progress: bool | None = None,
    log: Callable[[str], None] | None = None,
) -> DownloadResult:
    """Download the release into the root ``target`` and lay it out (docs/architecture.md).

    Steps: the pinned annotation (verified against :data:`ANNOTATION_SHA256`),
    then the audio archive from Google Drive (verified against
    :data:`AUDIO_ARCHIVE_SHA256` or the sha256 recorded in ``download.json``
    by the first download, which this run records if there is none), then
    :func:`dnia.ingest.ingest` of the archive with that annotation.  The
    archive is removed after a successful ingest unless ``keep_archive``.
    Partial files wait in ``target/.partial/`` and the next run resumes them.

    Parameters
    ----------
    target:
        The root; default :func:`default_target` (``DNIA_DATA_DIR`` or the
        per-user data folder).
    annotation_only:
        Fetch and install ``annotation.csv`` only.
    force:
        Download again even what is present and verified (a partial is
        discarded); the recorded archive sha256 is still checked.
    keep_archive:
        Keep the verified archive in ``target/.partial/``.
    github_base, drive_base:
        Base URLs instead of the real hosts (or :data:`ENV_GITHUB_BASE`, :data:`ENV_DRIVE_BASE`).
    timeout, retries, backoff, show_progress:
        As :func:`fetch`.
    log:
        Called with one line per step (default: nothing).
    """
    say = log or (lambda _line: None)
    root = Path(target) if target is not None else default_target()
    created = not root.exists()
    ensure_writable(root)
    staging = root / STAGING_DIR
    job = _Job(root, staging, read_record(root), DownloadResult(root=root), say, force)
    # Refused before anything is made in the root, not even the staging folder.
    _refuse_what_is_theirs(job, annotation_only)
    ensure_writable(staging)
    session = make_session()
    opts = dict(
        session=session,
        timeout=timeout,
        retries=retries,
        backoff=backoff,
        show_progress=show_progress,
    )
    try:
        _get_annotation(job, annotation_url(github_base), opts)
        if annotation_only:
            return job.result
        arec = dict(job.record.get("audio_archive", {}))
        known = AUDIO_ARCHIVE_SHA256 or arec.get("sha256")
        if not force and _laid_out_already(job, arec, known):
            return job.result
        archive = staging / ARCHIVE_NAME
        job.result.archive_sha256 = _get_archive(job, archive, audio_url(drive_base), known, opts)
        _lay_out(job, archive, show_progress)
        if not keep_archive:
            archive.unlink(missing_ok=True)
        return job.result
    finally:
        session.close()
        _tidy(staging)
        if created:
            _tidy(root)  # a root this run created and left empty (it failed) goes too


@dataclass
class _Job:
    """One :func:`download_release`: the root, its record and what the steps did so far."""

    root: Path
    staging: Path
    #: ``download.json`` as read, updated by each step (and written after it).
    record: dict[str, Any]
    result: DownloadResult
    say: Callable[[str], None]
    force: bool
    #: ``ROOT/annotation.csv`` and ``ROOT/audio``.
    installed: Path = field(init=False)
    audio_dir: Path = field(init=False)
    #: Whether ``ROOT/annotation.csv`` is there with the pinned sha256 as the run begins.
    have_release_annotation: bool = field(init=False)

    def __post_init__(self) -> None:
        paths = Root(self.root)
        self.installed = paths.annotation_path
        self.audio_dir = paths.audio_dir
        self.have_release_annotation = (
            self.installed.is_file() and sha256_file(self.installed) == ANNOTATION_SHA256
        )


def _refuse_what_is_theirs(job: _Job, annotation_only: bool) -> None:
    """Raise :class:`DownloadError` where the root holds a copy the user put there."""
    installed, audio_dir, root = job.installed, job.audio_dir, job.root
    if job.force:
        # --force replaces only what dnia laid out: never a copy of the user's own.
        theirs = [p for p in (installed, audio_dir) if p.exists()]
        if theirs and not laid_out_by_dnia(root):
            raise DownloadError(
                f"{root}: holds {' and '.join(p.name for p in theirs)} that neither 'dnia "
                "download' nor 'dnia ingest' laid out; --force replaces only what dnia laid "
                "out, so nothing was written; move them away or choose another folder with --to"
            )
        return
    # Never replace what the user put there without being asked.
    how = (
        "pass --force to replace it, or choose another folder with --to"
        if laid_out_by_dnia(root)
        else "move it away or choose another folder with --to"
    )
    if installed.is_file() and not job.have_release_annotation:
        raise DownloadError(
            f"{installed}: not the release's annotation (its sha256 differs from the pinned "
            f"one); {how}"
        )
    laid_out = job.record.get("audio_archive", {}).get("ingested_at")
    if not annotation_only and not laid_out and audio_dir.is_dir() and any(audio_dir.iterdir()):
        raise DownloadError(f"{audio_dir}: holds audio that 'dnia download' did not lay out; {how}")


def _get_annotation(job: _Job, a_url: str, opts: dict[str, Any]) -> None:
    """Fetch and install ``annotation.csv`` (or keep the verified one) and record it."""
    installed, result = job.installed, job.result
    if not job.force and job.have_release_annotation:
        job.say(f"annotation  {installed} already present, sha256 verified")
    else:
        staged = job.staging / ANNOTATION
        if job.force:
            staged.with_name(staged.name + PARTIAL_SUFFIX).unlink(missing_ok=True)
        job.say(f"annotation  {a_url}")
        got = fetch(a_url, staged, sha256=ANNOTATION_SHA256, what="annotation.csv", **opts)
        # Verified: install it now (an atomic rename: the staging folder is inside the
        # root), so a failure later leaves a root with the release's annotation.
        os.replace(staged, installed)
        fsync_dir(job.root)
        result.annotation = "downloaded"
        job.say(f"            {got.bytes} bytes, sha256 {got.sha256} (pinned) OK")
    previous = job.record.get("annotation", {})
    job.record["annotation"] = {
        "url": a_url,
        "repository": ANNOTATION_REPO,
        "commit": ANNOTATION_COMMIT,
        "path": ANNOTATION_PATH,
        "sha256": ANNOTATION_SHA256,
        "bytes": installed.stat().st_size,
        "downloaded_at": _now()
        if result.annotation == "downloaded"
        else previous.get("downloaded_at"),
    }
    write_record(job.root, job.record)


def _laid_out_already(job: _Job, arec: dict[str, Any], known: str | None) -> bool:
    """True (the result says ``"present"``) when ``audio/`` was laid out from the known archive."""
    audio_dir = job.audio_dir
    if not (
        arec.get("ingested_at")
        and known
        and arec.get("sha256") == known
        and audio_dir.is_dir()
        and any(audio_dir.iterdir())
    ):
        return False
    job.result.archive = "present"
    job.result.archive_sha256 = known
    job.say(f"audio       {audio_dir} already laid out from archive sha256 {known}")
    write_record(job.root, job.record)
    return True


def _get_archive(
    job: _Job, archive: Path, v_url: str, known: str | None, opts: dict[str, Any]
) -> str:
    """Reuse the verified archive in the staging folder or fetch it; its sha256."""
    if job.force:
        archive.unlink(missing_ok=True)
        archive.with_name(archive.name + PARTIAL_SUFFIX).unlink(missing_ok=True)
    if archive.is_file() and known and sha256_file(archive) == known:
        job.result.archive = "reused"
        job.say(f"audio       {archive} already downloaded, sha256 verified")
        return known
    archive.unlink(missing_ok=True)
    job.say(f"audio       {v_url}")
    record_path = job.root / RECORD_NAME
    try:
        got = fetch(v_url, archive, sha256=known, what="the audio archive", drive=True, **opts)
    except ChecksumError as exc:
        if AUDIO_ARCHIVE_SHA256 is None and known:
            raise ChecksumError(
                f"{exc}; {known} was recorded in {record_path} by the first "
                "download: either this transfer is corrupt (run again) or the archive "
                f"on Google Drive changed (delete {record_path} to accept it)"
            ) from None
        raise
    job.result.archive = "downloaded"
    where = "pinned" if AUDIO_ARCHIVE_SHA256 else ("recorded" if known else "new")
    resumed = f", resumed at byte {', '.join(map(str, got.resumed_from))}"
    job.say(
        f"            {got.bytes} bytes, sha256 {got.sha256} ({where})"
        + (resumed if got.resumed_from else "")
    )
    arec = dict(job.record.get("audio_archive", {}))
    arec.update(
        url=v_url,
        drive_file_id=AUDIO_DRIVE_ID,
        filename=got.filename,
        bytes=got.bytes,
        downloaded_at=_now(),
    )
    if not known:
        arec.update(sha256=got.sha256, first_downloaded_at=arec["downloaded_at"])
        job.result.recorded = True
        job.say(
            f"            sha256 recorded in {record_path} (it is not published; "
            "later downloads must match it)"
        )
    arec.pop("ingested_at", None)
    job.record["audio_archive"] = arec
    write_record(job.root, job.record)
    return got.sha256


def _lay_out(job: _Job, archive: Path, show_progress: bool | None) -> None:
    """:func:`dnia.ingest.ingest` the verified archive into the root and record when."""
    job.say(f"ingest      {archive} -> {job.root}")
    laid = ingest(
        archive, job.root, annotation=job.installed, force=True, show_progress=show_progress
    )
    job.result.clips = laid.audio_files
    job.result.notes.extend(laid.notes)
    job.say(f"            {laid.audio_files} audio files in {job.audio_dir}")
    arec = dict(job.record.get("audio_archive", {}))
    arec["ingested_at"] = _now()
    job.record["audio_archive"] = arec
    write_record(job.root, job.record)


def _tidy(folder: Path) -> None:
    """Remove ``folder`` if it is empty (the staging folder once nothing waits in it)."""
    with contextlib.suppress(OSError):
        folder.rmdir()
