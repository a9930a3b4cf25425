"""``ingest(SOURCE, ROOT)``: check every entry, plan the layout, assemble it aside, rename it in."""

from __future__ import annotations

import os
import shutil
import stat
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia.fsutil import fsync_dir
from dnia.history import keep_history
from dnia.ingest.archives import check_sizes
from dnia.ingest.entry import (
    DEFAULT_MAX_BYTES,
    DEFAULT_MAX_ENTRIES,
    DEFAULT_MAX_RATIO,
    TMP_PREFIX,
    Entry,
    IngestError,
)
from dnia.ingest.marker import MARKER_COMMAND, laid_out_by_dnia
from dnia.ingest.plan import Plan, plan_layout
from dnia.ingest.source import Source, check_names
from dnia.ingest.stage import (
    clean_leftovers,
    commit_stage,
    copy_exact,
    extract,
    free_bytes,
    make_stage,
    missing_parents,
    remove_empty,
    same_or_nested,
)
from dnia.lock import lock_new_root, writing_root
from dnia.outputs import MARKER, check_output, write_marker
from dnia.progress import progress_bar
from dnia.root import ANNOTATION, AUDIO_DIR


@dataclass
class IngestResult:
    """What :func:`ingest` laid out.

    Attributes
    ----------
    root:
        The root written.
    kind:
        ``"zip"``, ``"tar"`` or ``"folder"``.
    annotation_from:
        Where ``annotation.csv`` came from (an entry of the source or a path).
    audio_files:
        Audio files written to ``audio/``.
    left_out:
        Entries of the source checked but not laid out (folders excluded).
    replaced:
        True when an existing ``annotation.csv``/``audio/`` was replaced.
    notes:
        Lines worth telling the user.
    history:
        The dated copy of the annotation this run replaced
        (``ROOT/.annotation-history/...``), ``None`` when none was.
    after:
        What the ``after`` callable of :func:`ingest` returned.
    """

    root: Path
    kind: str
    annotation_from: str
    audio_files: int
    left_out: int
    replaced: bool
    notes: list[str] = field(default_factory=list)
    history: Path | None = None
    after: Any = None


#: What :func:`ingest` calls with the staging folder once the source is in it, before
#: anything in ROOT changes: it may rewrite the stage's ``annotation.csv`` and ``audio/``
#: and returns further fields for the root's marker.
Prepare = Callable[[Path], dict[str, Any]]


def ingest(
    source: str | Path,
    to: str | Path,
    *,
    annotation: str | Path | None = None,
    force: bool = False,
    max_bytes: int = DEFAULT_MAX_BYTES,
    max_ratio: float = DEFAULT_MAX_RATIO,
    max_entries: int = DEFAULT_MAX_ENTRIES,
    follow_links: bool = False,
    show_progress: bool | None = None,
    marker_fields: dict[str, Any] | None = None,
    prepare: Prepare | None = None,
    merge_into: bool = False,
    after: Callable[[Path], Any] | None = None,
) -> IngestResult:
    """Lay out the root ``to`` from ``source`` (see :mod:`dnia.ingest` for every rule).

    Parameters
    ----------
    source:
        A zip, a tar (gzip, bzip2, xz or none) or a folder.
    to:
        The root to write.  A new folder is created; an existing one that
        already holds ``annotation.csv`` or ``audio/`` needs ``force``.
    annotation:
        An annotation CSV to use instead of (or in the absence of) one in ``source``.
    force:
        Replace the ``annotation.csv`` and ``audio/`` of an existing root.  An
        annotation replaced by different bytes is kept first as a dated copy
        in ``ROOT/.annotation-history/`` (:mod:`dnia.history`).
    max_bytes:
        The most bytes an archive may declare in all.
    max_ratio:
        The highest compression ratio accepted (uncompressed / compressed).
    max_entries:
        The most entries an archive may hold.
    follow_links:
        In a folder, follow symbolic links whose target lies inside it (their
        bytes are copied).  Without it every link is refused; a link out of
        the folder, a broken link and a loop are refused always.  Archives
        refuse links whatever this says.
    show_progress:
        A tqdm bar on stderr; default only when stderr is a terminal.
    marker_fields:
        Fields the root's ``.dnia-output.json`` marker records beside the
        command (``ingest --recordings``: ``annotation="recordings"``, by which
        :attr:`dnia.root.Root.owns_annotation` knows the annotation is dnia's).
        The marker is written anew on every ingest, so ingesting a release
        over such a root with ``force`` makes its annotation read only again.
    prepare:
        Called with the staging folder once the annotation and the audio are
        in it and before ROOT changes (``ingest --recordings`` merges the
        root's annotation there); its fields go into the marker too.  An
        :class:`IngestError` it raises leaves ROOT as it was.
    merge_into:
        ``prepare`` merges into an existing root dnia laid out, so such a root
        needs no ``force`` (``prepare`` refuses what it cannot merge).
    after:
        Called with ``to`` once it is in place, still under its lock (the CLI
        writes the manifest and validates there); its value is
        :attr:`IngestResult.after`.

    Raises
    ------
    IngestError
        One line naming the source and, where one is to blame, the entry;
        nothing has been written then.
    RootLocked
        Another command writes into ``to`` or lays it out: the root is locked
        (a new one beside it) for the run, :func:`dnia.lock.writing_root`.
    """
    source, to = Path(source), Path(to)
    ann_path = _check_request(source, to, annotation, max_bytes, max_ratio)  # before a lock
    with writing_root(to, MARKER_COMMAND):
        _check_replace(to, force or merge_into)  # under the lock: another run may just have ended
        src = Source(source, follow_links=follow_links)
        try:
            check_names(source, src.entries)
            check_sizes(source, src.kind, src.entries, src.bytes, max_bytes, max_ratio, max_entries)
            plan = plan_layout(src, ann_path)
            fields = dict(marker_fields or {})
            annotation_from, replaced, kept = _lay_out(
                src, plan, to, ann_path, show_progress, fields, prepare
            )
        finally:
            src.close()
        result = IngestResult(
            root=to,
            kind=src.kind,
            annotation_from=annotation_from,
            audio_files=len(plan.audio),
            left_out=plan.left_out,
            replaced=replaced,
            notes=plan.notes + [f"the annotation as it was is kept in {kept}"] * bool(kept),
            history=kept,
        )
        if after is not None:
            result.after = after(to)
    return result


def _lay_out(
    src: Source,
    plan: Plan,
    to: Path,
    ann_path: Path | None,
    show_progress: bool | None,
    fields: dict[str, Any],
    prepare: Prepare | None,
) -> tuple[str, bool, Path | None]:
    """Stage the planned root, let ``prepare`` see it, and commit it (lock held).

    Returns where the annotation came from, whether existing pieces were
    replaced, and the dated copy of the annotation replaced (or ``None``).
    On any failure the stage (and the folders made for it) is removed.
    """
    exists = to.is_dir()
    stage, created = _open_stage(to, exists)
    try:
        annotation_from = _fill_stage(src, plan, stage, ann_path, show_progress)
        if prepare is not None:
            fields.update(prepare(stage))
        replaced, kept = _commit(stage, to, exists, fields)
    except BaseException:
        shutil.rmtree(stage, ignore_errors=True)
        remove_empty(created)
        raise
    return annotation_from, replaced, kept


def _commit(
    stage: Path, to: Path, exists: bool, fields: dict[str, Any]
) -> tuple[bool, Path | None]:
    """Rename the stage into place (keeping a replaced annotation's copy first); the marker.

    Returns whether existing pieces were replaced, and the dated copy of the
    annotation replaced (``None`` when its bytes stay the same).
    """
    if not exists:
        write_marker(stage, MARKER_COMMAND, **fields)
        lock_new_root(stage, to, MARKER_COMMAND)  # the root appears locked
        return commit_stage(stage, to, exists), None
    old, new = to / ANNOTATION, stage / ANNOTATION
    kept = None
    if old.is_file() and new.is_file() and old.read_bytes() != new.read_bytes():
        kept = keep_history(to)
    replaced = commit_stage(stage, to, exists)
    write_marker(to, MARKER_COMMAND, **fields)
    return replaced, kept


def _check_request(
    source: Path,
    to: Path,
    annotation: str | Path | None,
    max_bytes: int,
    max_ratio: float,
) -> Path | None:
    """Refuse what :func:`ingest` is asked before a source is opened or a lock made.

    Returns the ``annotation`` path.

    Raises
    ------
    ValueError
        For a limit out of range.
    IngestError
        For a missing source or annotation, a ROOT inside SOURCE (or the other
        way round), a ROOT that is a file, or one the output rule refuses.
    """
    if max_bytes <= 0:
        raise ValueError(f"max_bytes must be > 0, not {max_bytes}")
    if max_ratio < 1:
        raise ValueError(f"max_ratio must be >= 1, not {max_ratio}")
    if not source.exists():
        raise IngestError(f"{source}: no such file or folder; expected a zip, a tar or a folder")
    ann_path = Path(annotation) if annotation is not None else None
    if ann_path is not None and not ann_path.is_file():
        raise IngestError(f"{ann_path}: no such file; expected the annotation CSV (--annotation)")
    if source.is_dir() and same_or_nested(source, to):
        raise IngestError(
            f"{source} and {to} are the same folder or one holds the other; choose a ROOT "
            "outside SOURCE (or, if SOURCE already is a root, point DNIA_DATA_DIR at it)"
        )
    if to.exists() and not to.is_dir():
        raise IngestError(f"{to}: exists and is not a folder; expected a folder for the root")
    check_output(to, option="--to", output_is_root=True)
    return ann_path


def _check_replace(to: Path, force: bool) -> None:
    """Refuse an existing root without ``force``, or one dnia did not lay out (lock held).

    Raises
    ------
    IngestError
        Nothing has been written then.
    """
    existing = [n for n in (ANNOTATION, AUDIO_DIR) if (to / n).exists()]
    if existing and not force:
        raise IngestError(
            f"{to}: already holds {' and '.join(existing)}; pass --force to replace them, or "
            "choose another ROOT"
        )
    if existing and not laid_out_by_dnia(to):
        raise IngestError(
            f"{to}: holds {' and '.join(existing)} that neither 'dnia ingest' nor 'dnia download' "
            f"laid out (no {MARKER}); --force replaces only a root dnia laid out, so nothing "
            "was written; move them away or choose another ROOT"
        )


def _open_stage(to: Path, exists: bool) -> tuple[Path, list[Path]]:
    """The new temporary folder the root is assembled in, and the folders made for it.

    It lies inside ROOT when ROOT exists, else beside it (ROOT's missing
    parents are made, and listed deepest first for :func:`remove_empty`).
    """
    stage_parent = to if exists else to.parent
    prefix = TMP_PREFIX if exists else f"{TMP_PREFIX}{to.name}-"
    created = missing_parents(stage_parent)
    try:
        stage_parent.mkdir(parents=True, exist_ok=True)
        clean_leftovers(stage_parent, prefix)
        stage = make_stage(stage_parent, prefix)
    except OSError as exc:
        remove_empty(created)
        raise IngestError(
            f"{stage_parent}: not writable ({exc.strerror or exc}); choose another ROOT"
        ) from None
    return stage, created


def _fill_stage(
    src: Source, plan: Plan, stage: Path, ann_path: Path | None, show_progress: bool | None
) -> str:
    """Copy the planned annotation and audio into ``stage``; where the annotation came from."""

    needed = sum(e.size for e in plan.audio)
    needed += plan.annotation.size if isinstance(plan.annotation, Entry) else 0
    free = free_bytes(stage)
    if free is not None and needed > free:
        raise IngestError(
            f"not enough free space in {stage.parent}: {src.path} needs {needed} bytes, "
            f"{free} free; nothing was written"
        )
    (stage / AUDIO_DIR).mkdir()
    annotation_from = _stage_annotation(src, plan, stage, ann_path)
    bar = progress_bar(
        plan.audio, total=len(plan.audio), desc="ingesting", unit="file", enabled=show_progress
    )
    for e in bar:
        extract(src, e, stage / AUDIO_DIR / e.basename)
    fsync_dir(stage / AUDIO_DIR)
    fsync_dir(stage)
    return annotation_from


def _stage_annotation(src: Source, plan: Plan, stage: Path, ann_path: Path | None) -> str:
    """Copy the planned annotation to ``stage/annotation.csv``; where it came from."""
    if isinstance(plan.annotation, Entry):
        extract(src, plan.annotation, stage / ANNOTATION)
        return f"{src.path.name}:{plan.annotation.name}"
    with plan.annotation.open("rb") as fin:
        st = os.fstat(fin.fileno())
        copy_exact(
            fin,
            stage / ANNOTATION,
            st.st_size,
            str(ann_path),
            stat.S_IMODE(st.st_mode) & 0o666,
        )
    return str(plan.annotation)
