"""Re-running ``dnia ingest --recordings`` on a root of recordings: a merge, never a wipe.

The annotation of a root of recordings holds work: the type an organiser
typed, transcriptions ``dnia transcribe --fill`` wrote and someone corrected,
choices from ``dnia options``, any column of one's own.  A re-run over such a
root (:attr:`dnia.root.Root.owns_annotation`), with or without ``--force``,
merges what the source holds now into it, in the staging folder, before
anything in the root changes (:func:`merge_stage`):

* a clip still in the source keeps its row, every field as it is;
* a recording the root does not have becomes a new clip, its fields empty,
  its row added after the others;
* a clip whose recording is not in the source any more keeps its row and its
  audio, and is reported (:attr:`Merge.gone`);
* a clip whose recording changed (its sha256 differs from the recording
  ingested before, as the root's marker records it, and from the clip's audio
  in the root, its manifest row and its ``.originals/`` copy) is refused
  without ``--force``; with ``--force`` the new audio replaces the old one and
  the row keeps its fields, flagged in the :data:`~dnia.root.REVIEW_COLUMN`
  column (added where the annotation has none) when it has any to review:
  ``dnia validate`` warns about each flagged clip until the cell is cleared.

The clip id is the file name without its extension, compared without case.
Unchanged clips keep the audio the root has (``normalise --in-place`` may
have changed it since), and any other file of ``audio/`` is kept as well.
The marker records every clip's recording sha256 (``audio_sha256``) for the
next re-run.  The annotation as it was is kept as a dated copy in
``ROOT/.annotation-history/`` when the merge changes it (:mod:`dnia.history`).
"""

from __future__ import annotations

import codecs
import contextlib
import csv
import io
import os
import shutil
import stat
import time
from dataclasses import dataclass, field
from pathlib import Path

from dnia.errors import DniaError, few
from dnia.fsutil import sha256_file
from dnia.ingest.entry import IngestError
from dnia.outputs import read_marker
from dnia.root import ANNOTATION, AUDIO_DIR, MANIFEST, REVIEW_COLUMN

#: The marker field recording each clip's recording sha256, by ``audio_name``.
SHA_FIELD = "audio_sha256"
#: Where ``normalise --in-place`` keeps the originals of the audio, relative to the root.
ORIGINALS = Path(".originals") / AUDIO_DIR


def clip_key(audio_name: str) -> str:
    """The clip id of a file name (its stem) as the merge compares it: without case."""
    return Path(audio_name.strip()).stem.casefold()


@dataclass
class OldAnnotation:
    """The root's annotation as read for a merge: raw cells, every column kept."""

    path: Path
    data: bytes
    header: list[str]
    rows: list[list[str]]
    newline: str
    bom: bool
    audio_col: int
    #: Row index by :func:`clip_key`.
    by_key: dict[str, int]

    def column(self, name: str) -> int | None:
        names = [h.strip().lower() for h in self.header]
        return names.index(name) if name in names else None


@dataclass
class Merge:
    """What :func:`merge_stage` did, clip ids by what happened to them."""

    kept: list[str] = field(default_factory=list)
    added: list[str] = field(default_factory=list)
    gone: list[str] = field(default_factory=list)
    #: Clip id -> (old sha256, new sha256) of each recording replaced (``--force``).
    changed: dict[str, tuple[str, str]] = field(default_factory=dict)
    flagged: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)


def read_old(root: Path) -> OldAnnotation | None:
    """The annotation of ``root`` as raw CSV cells (``None`` when it has none).

    Raises
    ------
    IngestError
        Not UTF-8, no ``audio_name`` column, or two rows of one clip id.
    """
    path = root / ANNOTATION
    if not path.is_file():
        return None
    data = path.read_bytes()
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise IngestError(
            f"{path}: not UTF-8 (byte {exc.start}); save it as UTF-8 (CSV UTF-8), then run "
            "again; nothing was written"
        ) from None
    try:
        rows = [r for r in csv.reader(io.StringIO(text, newline="")) if r]
    except csv.Error as exc:
        raise IngestError(f"{path}: not a readable CSV ({exc}); nothing was written") from None
    header = rows[0] if rows else []
    names = [h.strip().lower() for h in header]
    if "audio_name" not in names:
        raise IngestError(
            f"{path} row 1: no audio_name column; expected the annotation's header; nothing "
            "was written"
        )
    col = names.index("audio_name")
    by_key: dict[str, int] = {}
    for i, row in enumerate(rows[1:]):
        name = row[col] if col < len(row) else ""
        if not name.strip():
            continue
        key = clip_key(name)
        if key in by_key:
            raise IngestError(
                f"{path} rows {by_key[key] + 2} and {i + 2}: both are clip {Path(name).stem}; "
                "expected one row per clip (fix the annotation, then run again); nothing was "
                "written"
            )
        by_key[key] = i
    return OldAnnotation(
        path=path,
        data=data,
        header=header,
        rows=rows[1:],
        newline="\r\n" if "\r\n" in text else "\n",
        bom=data.startswith(codecs.BOM_UTF8),
        audio_col=col,
        by_key=by_key,
    )


def _regular(path: Path) -> bool:
    try:
        return stat.S_ISREG(os.lstat(path).st_mode)
    except OSError:
        return False


def _manifest_shas(root: Path) -> dict[str, str]:
    """The audio sha256 of each clip in the root's manifest, by :func:`clip_key`."""
    from dnia import manifest  # deferred: soundfile and numpy, through dnia.audio

    if not (root / MANIFEST).is_file():
        return {}
    try:
        rows = manifest.read(root / MANIFEST)
    except DniaError:
        return {}
    return {clip_key(r.audio_name): r.sha256 for r in rows.values() if r.sha256}


def _set(row: list[str], i: int, value: str) -> None:
    row.extend([""] * (i + 1 - len(row)))
    row[i] = value


class _Merger:
    """One merge of a staged source into the annotation and audio of a root."""

    def __init__(self, stage: Path, root: Path, old: OldAnnotation, force: bool) -> None:
        self.stage, self.root, self.old, self.force = stage, root, old, force
        self.audio = stage / AUDIO_DIR
        self.recorded: dict[str, str] = dict((read_marker(root) or {}).get(SHA_FIELD) or {})
        self.manifest = _manifest_shas(root)
        self.rows = [list(r) for r in old.rows]
        self.header = list(old.header)
        self.result = Merge()
        self.shas: dict[str, str] = {}  # the marker's new record, by audio_name
        self.rewritten = False
        self.refused: list[str] = []

    def known(self, name: str) -> tuple[set[str], str | None]:
        """The sha256s that count as a clip's recording as before, and its audio's now."""
        current = self.root / AUDIO_DIR / name
        now = sha256_file(current) if _regular(current) else None
        original = self.root / ORIGINALS / name
        shas = {
            self.recorded.get(name),
            self.manifest.get(clip_key(name)),
            sha256_file(original) if _regular(original) else None,
            now,
        }
        return {s for s in shas if s}, now or self.recorded.get(name)

    def filled(self, row: list[str]) -> bool:
        review = self.old.column(REVIEW_COLUMN)
        return any(c.strip() for i, c in enumerate(row) if i not in (self.old.audio_col, review))

    def carry(self, name: str) -> None:
        """Keep the root's ``audio/<name>`` (a hard link into the stage, else a copy)."""
        src, dst = self.root / AUDIO_DIR / name, self.audio / name
        with contextlib.suppress(FileNotFoundError):
            dst.unlink()
        try:
            os.link(src, dst)
        except OSError:
            shutil.copy2(src, dst)

    def flag(self, row: list[str], cid: str, old_sha: str | None, new_sha: str, stamp: str) -> None:
        col = self.old.column(REVIEW_COLUMN)
        if col is None:
            self.header.append(REVIEW_COLUMN)
            col = len(self.header) - 1
            self.old.header = self.header  # so column() finds it from now on
        text = (
            f"audio changed {stamp} (sha256 {(old_sha or '?')[:12]} -> {new_sha[:12]}): check "
            "the type, transcription, choices and any votes against the new recording, then "
            "clear this cell"
        )
        before = self.rows_cell(row, col)
        _set(row, col, f"{before}; {text}" if before.strip() else text)
        self.result.flagged.append(cid)

    @staticmethod
    def rows_cell(row: list[str], col: int) -> str:
        return row[col] if col < len(row) else ""

    def one(self, name: str, stamp: str) -> set[str]:
        """Merge the staged recording ``name``; the audio names of the root it accounts for."""
        cid, key = Path(name).stem, clip_key(name)
        new_sha = sha256_file(self.audio / name)
        i = self.old.by_key.get(key)
        if i is None:
            self.result.added.append(cid)
            row = [""] * len(self.header)
            row[self.old.audio_col] = name
            self.rows.append(row)
            self.rewritten = True
            self.shas[name] = new_sha
            return set()
        row = self.rows[i]
        old_name = row[self.old.audio_col].strip()
        known, now = self.known(old_name)
        self.shas[old_name if new_sha in known else name] = new_sha
        if new_sha in known and _regular(self.root / AUDIO_DIR / old_name):
            (self.audio / name).unlink()
            self.carry(old_name)  # the root's audio (perhaps normalised since) stays
            self.result.kept.append(cid)
            return {old_name}
        if known and new_sha not in known:
            if not self.force:
                self.refused.append(cid)
                return {old_name}
            self.result.changed[cid] = (now or "?", new_sha)
            if self.filled(row):
                self.flag(row, cid, now, new_sha, stamp)
                self.rewritten = True
        else:
            self.result.kept.append(cid)  # its audio was missing from the root: back now
        if old_name != name:
            _set(row, self.old.audio_col, name)
            self.rewritten = True
        return {old_name}

    def run(self, stamp: str) -> None:
        staged = sorted(p.name for p in self.audio.iterdir())
        accounted: set[str] = set()
        for name in staged:
            accounted |= self.one(name, stamp)
        if self.refused:
            raise IngestError(
                f"{self.root}: {len(self.refused)} recordings differ from the audio of the "
                f"clip of the same id in the root ({few(self.refused)}); pass --force to "
                "replace that audio (each clip keeps its fields, flagged for review in the "
                f"'{REVIEW_COLUMN}' column), or give the new recordings new names; nothing "
                "was written"
            )
        staged_keys = {clip_key(n) for n in staged}
        for key, i in self.old.by_key.items():
            if key in staged_keys:
                continue
            name = self.rows[i][self.old.audio_col].strip()
            self.result.gone.append(Path(name).stem)
            accounted.add(name)
            if name in self.recorded:
                self.shas[name] = self.recorded[name]
            if _regular(self.root / AUDIO_DIR / name):
                self.carry(name)
        self.carry_others(accounted, staged_keys)

    def carry_others(self, accounted: set[str], staged_keys: set[str]) -> None:
        """Keep the other files of the root's ``audio/`` that no row names."""
        folder = self.root / AUDIO_DIR
        named = {r[self.old.audio_col].strip() for r in self.rows if len(r) > self.old.audio_col}
        for p in sorted(folder.iterdir()) if folder.is_dir() else []:
            if p.name.startswith(".") or p.name in accounted or p.name in named:
                continue
            if not _regular(p):
                self.result.notes.append(f"audio/{p.name} left out: not a regular file")
            elif clip_key(p.name) in staged_keys:
                self.result.notes.append(
                    f"audio/{p.name} (no row named it) replaced by the recording of clip "
                    f"{p.stem} from SOURCE"
                )
            else:
                self.carry(p.name)

    def annotation_bytes(self) -> bytes:
        """The merged annotation: the old bytes when nothing changed, else written anew."""
        if not self.rewritten:
            return self.old.data
        buf = io.StringIO()
        w = csv.writer(buf, lineterminator=self.old.newline)
        w.writerow(self.header)
        width = len(self.header)  # a column added (review): every row gets its field
        w.writerows(r + [""] * (width - len(r)) for r in self.rows)
        return (codecs.BOM_UTF8 if self.old.bom else b"") + buf.getvalue().encode("utf-8")


def merge_stage(
    stage: Path, root: Path, old: OldAnnotation, *, force: bool, now: float | None = None
) -> tuple[dict[str, dict[str, str]], Merge]:
    """Merge the recordings staged in ``stage`` with the annotation and audio of ``root``.

    Parameters
    ----------
    stage:
        The staging folder: ``audio/`` holds the source's recordings; its
        ``annotation.csv`` is replaced by the merged one.
    root:
        The root of recordings (its lock held by the caller).
    old:
        Its annotation, from :func:`read_old`.
    force:
        Replace the audio of a clip whose recording changed (else refuse).
    now:
        The time a review flag names (seconds since the epoch; default now).

    Returns
    -------
    (fields, merge)
        The marker's fields (:data:`SHA_FIELD`) and what happened to each clip.

    Raises
    ------
    IngestError
        A recording changed and not ``force``; nothing in ``root`` has changed.
    """
    stamp = time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime(time.time() if now is None else now))
    m = _Merger(stage, root, old, force)
    m.run(stamp)
    target = stage / ANNOTATION
    target.write_bytes(m.annotation_bytes())
    os.chmod(target, stat.S_IMODE(old.path.stat().st_mode))
    return {SHA_FIELD: dict(sorted(m.shas.items()))}, m.result


def staged_shas(stage: Path) -> dict[str, dict[str, str]]:
    """The marker's :data:`SHA_FIELD` of a first ingest: each staged recording's sha256."""
    audio = stage / AUDIO_DIR
    return {SHA_FIELD: {p.name: sha256_file(p) for p in sorted(audio.iterdir())}}
