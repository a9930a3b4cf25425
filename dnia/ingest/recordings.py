"""New recordings: a root from a folder of audio, and the annotation dnia owns and fills.

``dnia ingest RECORDINGS --recordings --to ROOT`` lays out a DNIA root from a
folder (or archive) of audio files with no annotation: every clip's id is its
file name without the extension, and :func:`recordings_annotation` writes an
annotation with the release's columns and every other field empty.  The
root's marker (``.dnia-output.json``, command ``ingest``, ``annotation:
recordings``) says dnia wrote that annotation, so :attr:`Root.owns_annotation
<dnia.root.Root.owns_annotation>` is true and the reader accepts its empty
fields as "not there yet".

Then the commands fill it in place, through :func:`fill_annotation` only:
``dnia transcribe --fill`` the transcriptions, ``dnia options`` the choices.
The type (LU/VU) is the study organiser's to fill by hand in the ``type``
column; labels come from listeners' votes (``dnia annotate``).  A release's
annotation is never written: :func:`fill_annotation` refuses any root dnia
does not own.
"""

from __future__ import annotations

import csv
import functools
import io
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import Any

from dnia.audio.clip_file import DEFAULT_MAX_DURATION_S
from dnia.errors import DniaError, few
from dnia.fsutil import atomic_write_text
from dnia.history import HISTORY_DIR
from dnia.ingest.durations import check_durations
from dnia.ingest.entry import DEFAULT_MAX_BYTES, DEFAULT_MAX_RATIO, IngestError
from dnia.ingest.lay_out import IngestResult, ingest
from dnia.ingest.merge import Merge, merge_stage, read_old, staged_shas
from dnia.ingest.plan import plan_layout
from dnia.ingest.source import Source
from dnia.root import (
    ANNOTATION,
    AUDIO_DIR,
    AUDIO_EXTENSIONS,
    RECORDINGS_MARKER,
    REVIEW_COLUMN,
    Root,
)
from dnia.sources import FALLBACK_OPTION, REQUIRED_COLUMNS, parse_choices
from dnia.vocabulary import LETTERS
from dnia.voted_clips import SetAside, check_voted_clips

#: The fields :func:`fill_annotation` writes, and the annotation column each goes to.
FILLABLE: dict[str, str] = {"transcription": "transcription", "choices": "choices"}


class NotOwnedError(DniaError):
    """A command asked to write an annotation dnia did not create (exit 2)."""


def owns_annotation(root: str | os.PathLike) -> bool:
    """Whether ``dnia ingest --recordings`` created the annotation of ``root``."""
    return Root(Path(root)).owns_annotation


def recordings_annotation(audio_names: Sequence[str]) -> str:
    """The annotation CSV of new recordings: one row per file, all but ``audio_name`` empty.

    Rows are sorted by file name; line ends are ``\\r\\n`` as the csv module writes.
    """
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(REQUIRED_COLUMNS)
    for name in sorted(audio_names):
        w.writerow([name, "", "", "", ""])
    return buf.getvalue()


def _audio_names(source: Path, follow_links: bool) -> list[str]:
    """The audio file names of ``source``, checked to give one clip id each."""
    src = Source(source, follow_links=follow_links)
    try:
        # plan_layout wants an annotation; the recordings have none, so name a stand-in.
        plan = plan_layout(src, Path(os.devnull))
    finally:
        src.close()
    names = [e.basename for e in plan.audio]
    if not names:
        raise IngestError(
            f"{source}: no audio files ({' '.join(AUDIO_EXTENSIONS)}); expected a folder or "
            "archive of recordings"
        )
    stems: dict[str, str] = {}
    for name in sorted(names):
        stem = Path(name).stem
        if stem.casefold() in stems:
            raise IngestError(
                f"{source}: {stems[stem.casefold()]} and {name} would both be clip {stem}; "
                "expected one audio file per clip id (rename one)"
            )
        if "," in stem or stem != stem.strip() or not stem:
            raise IngestError(
                f"{source}: {name!r} does not make a clip id (no commas, no spaces at its ends); "
                "rename it"
            )
        stems[stem.casefold()] = name
    return names


def ingest_recordings(
    source: str | Path,
    to: str | Path,
    *,
    force: bool = False,
    max_bytes: int = DEFAULT_MAX_BYTES,
    max_ratio: float = DEFAULT_MAX_RATIO,
    follow_links: bool = False,
    show_progress: bool | None = None,
    after: Callable[[Path], Any] | None = None,
    max_duration_s: float | None = DEFAULT_MAX_DURATION_S,
) -> IngestResult:
    """Lay out the root ``to`` from a folder or archive of recordings, with an annotation dnia owns.

    Every rule of :func:`dnia.ingest.ingest` holds (entries checked before
    anything is written, the root assembled aside and renamed in).  An
    ``annotation.csv`` inside ``source`` is left out: use plain ``dnia ingest``
    for a release.  ``after`` is as for :func:`dnia.ingest.ingest`.

    Run again on a root of recordings (with or without ``force``), it merges
    (:mod:`dnia.ingest.merge`): every field of the clips still there is kept,
    new recordings are added, clips whose recordings are gone keep their rows
    and are reported in the result's notes, and a changed recording (refused
    without ``force``) keeps its clip's fields, flagged for review.  The
    annotation as it was is kept in ``ROOT/.annotation-history/``.  Over a
    release's root (``force`` needed) the annotation is replaced, its copy kept
    there too.

    Raises
    ------
    IngestError
        ``source`` holds no audio, or two files would give one clip id, or a
        changed recording without ``force``, or any refusal of
        :func:`dnia.ingest.ingest`.
    ClipRefused
        A recording lasts longer than ``max_duration_s`` seconds (from its
        header; None: no limit); nothing was written.
    """
    source, to = Path(source), Path(to)
    if not source.exists():
        raise IngestError(f"{source}: no such file or folder; expected a folder of recordings")
    names = _audio_names(source, follow_links)
    if max_duration_s is not None:
        check_durations(source, follow_links, max_duration_s)
    fields = {k: v for k, v in RECORDINGS_MARKER.items() if k != "command"}
    merges: list[Merge] = []
    with tempfile.TemporaryDirectory(prefix="dnia-recordings-") as tmp:
        ann = Path(tmp) / ANNOTATION
        ann.write_text(recordings_annotation(names), encoding="utf-8", newline="")
        ann.chmod(0o666)
        result = ingest(
            source,
            to,
            annotation=ann,
            force=force,
            max_bytes=max_bytes,
            max_ratio=max_ratio,
            follow_links=follow_links,
            show_progress=show_progress,
            marker_fields=fields,
            prepare=functools.partial(_prepare, to=to, force=force, merges=merges),
            merge_into=True,
            after=after,
        )
    notes = [n for n in result.notes if not n.startswith("used --annotation")]
    if merges:
        m = merges[0]
        result.annotation_from = (
            f"{to / ANNOTATION} merged: {len(m.kept) + len(m.changed)} clips kept with every "
            f"field, {len(m.added)} added, {len(m.gone)} gone from SOURCE"
        )
        notes = merge_notes(m) + notes
        result.replaced = False  # merged, not replaced: the annotation line says how
    else:
        result.annotation_from = f"written by dnia ({len(names)} clips, to be filled)"
    result.notes = notes
    return result


def _prepare(stage: Path, *, to: Path, force: bool, merges: list[Merge]) -> dict[str, Any]:
    """Merge the staged recordings with ``to``'s annotation (run under ``to``'s lock).

    A first ingest (no root yet) only records the recordings' sha256s; a root
    of recordings is merged into; anything else there needs ``force`` and is
    replaced.
    """
    exists = to.is_dir() and stage.parent.resolve() == to.resolve()
    old = read_old(to) if exists and owns_annotation(to) else None
    if old is not None:
        fields, merge = merge_stage(stage, to, old, force=force)
        merges.append(merge)
        return fields
    held = [n for n in (ANNOTATION, AUDIO_DIR) if (to / n).exists()] if exists else []
    if held and not force:
        raise IngestError(
            f"{to}: already holds {' and '.join(held)} that 'dnia ingest --recordings' did not "
            "write (a release's); pass --force to replace them (the annotation is kept in "
            f"{HISTORY_DIR}/ first), or choose another ROOT; nothing was written"
        )
    return staged_shas(stage)


def merge_notes(m: Merge) -> list[str]:
    """The result's notes on a merge: clips gone, recordings changed, files left out."""
    notes = []
    if m.added:
        notes.append(f"{len(m.added)} new clips added, their fields empty: {few(m.added)}")
    if m.gone:
        notes.append(
            f"{len(m.gone)} clips whose recordings are not in SOURCE any more keep their rows "
            f"and audio: {few(m.gone)}; delete those rows and audio/ files by hand if they "
            "are to go"
        )
    if m.changed:
        flagged = f"; {len(m.flagged)} flagged in the '{REVIEW_COLUMN}' column" if m.flagged else ""
        notes.append(
            f"{len(m.changed)} recordings changed, their audio replaced and their fields kept: "
            f"{few(list(m.changed))}{flagged} (dnia validate lists them until you clear it)"
        )
    return notes + m.notes


def format_choices(choices: Sequence[str]) -> str:
    """Five options as the annotation's ``choices`` field: ``A: ...`` to ``E: ...``, one per line.

    Raises
    ------
    ValueError
        Not five non-empty options, or one spanning lines.
    """
    if len(choices) != len(LETTERS):
        raise ValueError(f"expected {len(LETTERS)} choices, got {len(choices)}")
    text = "\n".join(f"{x}: {' '.join(str(c).split())}" for x, c in zip(LETTERS, choices))
    if parse_choices(text) != tuple(" ".join(str(c).split()) for c in choices):
        raise ValueError("a choice would not read back as written (it holds an 'X:' marker)")
    return text


def _check_values(clip_id: str, values: Mapping[str, Any]) -> dict[str, str]:
    out = {}
    for key, value in values.items():
        if key not in FILLABLE:
            raise ValueError(
                f"{clip_id}: cannot fill {key!r}; expected one of {', '.join(FILLABLE)}"
            )
        if key == "choices":
            out[FILLABLE[key]] = format_choices(value)
        else:
            out[FILLABLE[key]] = " ".join(str(value).split())
    return out


def fill_annotation(
    root: str | os.PathLike,
    values: Mapping[str, Mapping[str, Any]],
    *,
    discard_votes: SetAside | None = None,
) -> int:
    """Write transcriptions and choices into the annotation dnia owns, atomically.

    Parameters
    ----------
    root:
        A root ``dnia ingest --recordings`` created.  The caller holds its
        lock (:func:`dnia.lock.root_lock`).
    values:
        Per clip id, ``transcription`` (text) and/or ``choices`` (five texts,
        A..E; E should be :data:`~dnia.sources.FALLBACK_OPTION`).  Other
        columns (the organiser's ``type``, labels, extra columns) are kept as
        they are.
    discard_votes:
        Where listeners voted on a clip whose choices (or the transcription
        they were shown) would change: what sets those votes aside before the
        write (:data:`dnia.voted_clips.SetAside`, the store's is
        :func:`dnia.annotate.set_aside.set_aside_votes`); None refuses the
        fill (:mod:`dnia.voted_clips`).

    Returns
    -------
    int
        The number of clips whose row changed.

    Raises
    ------
    NotOwnedError
        The root's annotation is a release's (or anyone's but dnia's).
    VotesWouldChange
        Voted clips would change, without ``discard_votes`` (nothing written).
    DniaError
        A clip id the annotation does not have, or an unreadable annotation.
    """
    r = Root(Path(root))
    path = r.annotation_path
    if not r.owns_annotation:
        raise NotOwnedError(
            f"{path}: read only (not created by 'dnia ingest --recordings'); a release's "
            "annotation is never written: the result stays in ROOT/derived/"
        )
    text = path.read_text(encoding="utf-8-sig")
    rows = list(csv.reader(io.StringIO(text, newline="")))
    header = [h.strip().lower() for h in rows[0]]
    col = {name: header.index(name) for name in ("audio_name", *FILLABLE.values())}
    by_id = {Path(row[col["audio_name"]].strip()).stem: row for row in rows[1:] if row}
    for clip_id in values:
        if clip_id not in by_id:
            raise DniaError(f"{path}: no clip {clip_id}; expected one of its rows")
    check_voted_clips(r.path, r.records(), values, discard_votes=discard_votes)
    changed = 0
    for clip_id, vals in values.items():
        if clip_id not in by_id:
            raise DniaError(f"{path}: no clip {clip_id}; expected one of its rows")
        row = by_id[clip_id]
        new = _check_values(clip_id, vals)
        if any(row[col[k]] != v for k, v in new.items()):
            changed += 1
            for k, v in new.items():
                row[col[k]] = v
    if changed:
        buf = io.StringIO()
        csv.writer(buf).writerows(rows)
        atomic_write_text(path, buf.getvalue())
        refresh_manifest(r, set(values))
    return changed


def refresh_manifest(root: Root, clip_ids: set[str]) -> int:
    """Give the manifest rows of ``clip_ids`` their annotation row's checksum and type anew.

    The manifest (``ROOT/data_manifest.csv``) records each annotation row's
    checksum, so a row :func:`fill_annotation` rewrote would otherwise fail
    validate's ``manifest.annotation`` check.  Audio columns are kept; a root
    without a manifest is left without one.

    Returns
    -------
    int
        The number of manifest rows rewritten.
    """
    from dnia import manifest  # deferred: soundfile and numpy, through dnia.audio

    if not root.manifest_path.is_file():
        return 0
    rows = manifest.read(root.manifest_path)
    records = {rec.clip_id: rec for rec in root.records() if rec.clip_id in clip_ids}
    n = 0
    for cid, rec in records.items():
        row = rows.get(cid)
        if row is None:
            continue
        new = replace(
            row, annotation_sha256=rec.content_sha256(), uncertainty=rec.uncertainty or ""
        )
        if new != row:
            rows[cid] = new
            n += 1
    if n:
        manifest.write(root.manifest_path, rows.values())
    return n


__all__ = [
    "FALLBACK_OPTION",
    "NotOwnedError",
    "fill_annotation",
    "format_choices",
    "ingest_recordings",
    "owns_annotation",
    "recordings_annotation",
    "refresh_manifest",
]
