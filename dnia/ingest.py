"""Lay out a DNIA root from an archive or a folder, safely.

``ingest(SOURCE, ROOT)`` takes a zip, a tar (any compression :mod:`tarfile`
reads: gzip, bzip2, xz) or a folder, finds ``annotation.csv`` and the clips
wherever they lie in it (a top-level folder, ``DNIA/audio/``, audio beside
the CSV, clips split over several folders), and writes the root of DESIGN.md
section 3::

    ROOT/annotation.csv
    ROOT/audio/<clip>.wav

Every entry is checked before anything is written, and the whole source is
refused, naming the entry, for: an absolute path, a ``..`` component, a NUL
byte, a symbolic or hard link (archives), a device file, a FIFO or socket, an
encrypted zip entry, a name that appears twice, or differs from another only
in case (they would collide on macOS and Windows), or is both a file and a
folder.  Zip bombs are refused from the sizes the archive declares: more
than :data:`DEFAULT_MAX_ENTRIES` entries, more than ``max_bytes`` (default
:data:`DEFAULT_MAX_BYTES`) in all, or a compression ratio above
``max_ratio`` (default :data:`DEFAULT_MAX_RATIO`, for an entry or the whole
archive once it holds more than :data:`RATIO_FLOOR_BYTES`); bytes are also
counted while extracting, and an entry yielding more than it declared stops
the run.  In a folder, symbolic links to files and folders are followed
(their content is copied); special files are refused.

Only ``annotation.csv`` and audio files (``.wav .flac .ogg .aiff .aif``) are
laid out; other entries (a README, ``__MACOSX/``, hidden files) are checked
and left out.  Audio goes flat into ``audio/`` under its own name; two clips
of the same name in different folders are an error.  An archive without
``annotation.csv`` needs ``annotation=`` (the release's audio archive holds
only audio; ``dnia download`` fetches the annotation from GitHub).

Nothing is left half-written: the root is assembled in a temporary folder
(``.dnia-ingest-*``) beside a new ROOT, renamed onto it at the end; for an
existing ROOT (``force``) the temporary folder is inside it and
``annotation.csv`` then ``audio/`` are swapped in by renames, the old ones
removed after, together with a ``data_manifest.csv`` that described them.
"""

from __future__ import annotations

import contextlib
import errno
import os
import re
import shutil
import stat
import sys
import tarfile
import tempfile
import zipfile
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from dnia.errors import DniaError
from dnia.fsutil import fsync_dir
from dnia.root import ANNOTATION, AUDIO_DIR, AUDIO_EXTENSIONS, MANIFEST

#: Refuse an archive that declares more than this many bytes in all (8 GiB;
#: the release's 500 clips are about 1.2 GB).  ``--max-bytes`` overrides.
DEFAULT_MAX_BYTES = 8 * 1024**3
#: Refuse an entry, or the whole archive, that declares more than this many
#: bytes per compressed byte (WAV compresses about 1.1-2:1; zip bombs reach
#: 1000:1 and more).  ``--max-ratio`` overrides.
DEFAULT_MAX_RATIO = 100.0
#: Ratios are checked only for entries (and archives) larger than this:
#: a small file of zeros has a large ratio and is harmless.
RATIO_FLOOR_BYTES = 4 * 1024**2
#: Refuse archives with more entries than this (the release has about 500).
DEFAULT_MAX_ENTRIES = 100_000

TMP_PREFIX = ".dnia-ingest-"
_COPY_BLOCK = 1 << 20


class IngestError(DniaError):
    """A source cannot be laid out as a root: unsafe, ambiguous or unreadable (exit 2)."""


@dataclass(frozen=True)
class Entry:
    """One entry of a source.

    Attributes
    ----------
    name:
        The name as the source gives it (messages quote it).
    parts:
        The path, split and normalised (``./`` and empty parts dropped).
    is_dir:
        A folder entry (nothing to copy).
    size:
        Declared uncompressed size, bytes.
    compressed:
        Compressed size in bytes (zip entries), else ``None``.
    ref:
        What the source needs to open it (a ``ZipInfo``, a ``TarInfo``, a path).
    """

    name: str
    parts: tuple[str, ...]
    is_dir: bool
    size: int
    compressed: int | None
    ref: Any = field(compare=False, repr=False)

    @property
    def path(self) -> str:
        return "/".join(self.parts)

    @property
    def basename(self) -> str:
        return self.parts[-1]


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
    """

    root: Path
    kind: str
    annotation_from: str
    audio_files: int
    left_out: int
    replaced: bool
    notes: list[str] = field(default_factory=list)


# --- entry checks ----------------------------------------------------------------------------


def _split_name(source: Path, name: str) -> tuple[str, ...]:
    def refuse(why: str) -> IngestError:
        return IngestError(f"{source}: entry {name!r}: {why}; refused, nothing was written")

    if "\x00" in name:
        raise refuse("NUL byte in the name")
    norm = name.replace("\\", "/")
    if norm.startswith("/") or re.match(r"^[A-Za-z]:", norm):
        raise refuse("absolute path (would write outside the root)")
    parts = tuple(p for p in norm.split("/") if p not in ("", "."))
    if ".." in parts:
        raise refuse("'..' in the path (would write outside the root)")
    if not parts:
        raise refuse("empty name")
    return parts


_ZIP_MODE_KINDS = (
    (stat.S_ISLNK, "symbolic link"),
    (stat.S_ISCHR, "character device"),
    (stat.S_ISBLK, "block device"),
    (stat.S_ISFIFO, "FIFO (named pipe)"),
    (stat.S_ISSOCK, "socket"),
)


def _zip_entries(source: Path, zf: zipfile.ZipFile) -> list[Entry]:
    out = []
    for info in zf.infolist():
        parts = _split_name(source, info.filename)
        mode = info.external_attr >> 16
        for test, kind in _ZIP_MODE_KINDS:
            if mode and test(mode):
                raise IngestError(
                    f"{source}: entry {info.filename!r} is a {kind}; refused, nothing was written"
                )
        if info.flag_bits & 0x1:
            raise IngestError(
                f"{source}: entry {info.filename!r} is encrypted; refused, nothing was written"
            )
        out.append(
            Entry(info.filename, parts, info.is_dir(), info.file_size, info.compress_size, info)
        )
    return out


def _tar_kind(m: tarfile.TarInfo) -> str | None:
    if m.isreg() or m.isdir():
        return None
    if m.issym():
        return f"symbolic link (to {m.linkname!r})"
    if m.islnk():
        return f"hard link (to {m.linkname!r})"
    if m.ischr():
        return "character device"
    if m.isblk():
        return "block device"
    if m.isfifo():
        return "FIFO (named pipe)"
    return f"entry of unsupported type {m.type!r}"


def _tar_entries(source: Path, tf: tarfile.TarFile) -> list[Entry]:
    out = []
    for m in tf.getmembers():
        parts = _split_name(source, m.name)
        kind = _tar_kind(m)
        if kind:
            raise IngestError(
                f"{source}: entry {m.name!r} is a {kind}; refused, nothing was written"
            )
        out.append(Entry(m.name, parts, m.isdir(), m.size if m.isreg() else 0, None, m))
    return out


def _folder_entries(source: Path) -> list[Entry]:
    out = []
    seen_dirs: set[tuple[int, int]] = set()
    for dirpath, dirnames, filenames in os.walk(source, followlinks=True, onerror=None):
        here = Path(dirpath)
        try:
            st = here.stat()
        except OSError:
            continue
        if (st.st_dev, st.st_ino) in seen_dirs:
            dirnames[:] = []  # a symbolic link loop
            continue
        seen_dirs.add((st.st_dev, st.st_ino))
        # Hidden files and folders (.git, .DS_Store) are neither checked nor laid out.
        dirnames[:] = sorted(d for d in dirnames if not d.startswith("."))
        for fname in sorted(f for f in filenames if not f.startswith(".")):
            p = here / fname
            rel = p.relative_to(source).as_posix()
            try:
                st = p.stat()
            except OSError as exc:
                what = "broken symbolic link" if p.is_symlink() else f"unreadable ({exc.strerror})"
                raise IngestError(
                    f"{source}: {rel!r} is a {what}; refused, nothing was written"
                ) from None
            if not stat.S_ISREG(st.st_mode):
                kind = next((k for t, k in _ZIP_MODE_KINDS if t(st.st_mode)), "special file")
                raise IngestError(f"{source}: {rel!r} is a {kind}; refused, nothing was written")
            out.append(Entry(rel, tuple(rel.split("/")), False, st.st_size, None, p))
    return out


def _check_names(source: Path, entries: list[Entry]) -> None:
    files: dict[str, Entry] = {}
    dirs: dict[str, Entry] = {}
    for e in entries:
        key = e.path.casefold()
        if e.is_dir:
            if key in files:
                raise _collision(source, e, files[key], "is both a file and a folder")
            dirs.setdefault(key, e)
            continue
        if key in files:
            other = files[key]
            why = "appears twice" if other.path == e.path else "differs only in case from"
            raise _collision(source, e, other, why)
        if key in dirs:
            raise _collision(source, e, dirs[key], "is both a file and a folder")
        files[key] = e
    for e in files.values():
        for i in range(1, len(e.parts)):
            prefix = "/".join(e.parts[:i]).casefold()
            if prefix in files:
                raise _collision(source, files[prefix], e, "is both a file and a folder")


def _collision(source: Path, e: Entry, other: Entry, why: str) -> IngestError:
    if why == "appears twice":
        return IngestError(
            f"{source}: entry {e.name!r} appears twice; refused, nothing was written"
        )
    if why.endswith("from"):
        return IngestError(
            f"{source}: entry {e.name!r} {why} {other.name!r} (duplicate names); "
            "refused, nothing was written"
        )
    return IngestError(
        f"{source}: entry {e.name!r} {why} ({other.name!r}); refused, nothing was written"
    )


def _check_sizes(
    source: Path,
    kind: str,
    entries: list[Entry],
    archive_bytes: int,
    max_bytes: int,
    max_ratio: float,
    max_entries: int,
) -> None:
    if kind == "folder":
        return
    hint = "refused as a possible zip bomb, nothing was written"
    if len(entries) > max_entries:
        raise IngestError(
            f"{source}: {len(entries)} entries, more than the limit of {max_entries}; {hint}"
        )
    total = sum(e.size for e in entries)
    if total > max_bytes:
        raise IngestError(
            f"{source}: expands to {total} bytes, more than the limit of {max_bytes} bytes "
            f"(--max-bytes); {hint}"
        )
    for e in entries:
        if e.compressed is not None and e.size > RATIO_FLOOR_BYTES:
            ratio = e.size / max(1, e.compressed)
            if ratio > max_ratio:
                raise IngestError(
                    f"{source}: entry {e.name!r} expands {ratio:.0f}:1 ({e.compressed} to "
                    f"{e.size} bytes), more than the limit of {max_ratio:g}:1 (--max-ratio); {hint}"
                )
    if total > RATIO_FLOOR_BYTES:
        ratio = total / max(1, archive_bytes)
        if ratio > max_ratio:
            raise IngestError(
                f"{source}: expands {ratio:.0f}:1 ({archive_bytes} to {total} bytes), more than "
                f"the limit of {max_ratio:g}:1 (--max-ratio); {hint}"
            )


# --- sources ---------------------------------------------------------------------------------


class _Source:
    """An opened source: its checked entries and a way to read one."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._zip: zipfile.ZipFile | None = None
        self._tar: tarfile.TarFile | None = None
        if path.is_dir():
            self.kind = "folder"
            self.entries = _folder_entries(path)
            self.bytes = 0
            return
        try:
            with path.open("rb") as fh:
                magic = fh.read(4)
        except OSError as exc:
            raise IngestError(f"{path}: cannot read ({exc.strerror or exc})") from None
        self.bytes = path.stat().st_size
        try:
            if magic[:2] == b"PK":
                self.kind = "zip"
                self._zip = zipfile.ZipFile(path)
                self.entries = _zip_entries(path, self._zip)
            else:
                self.kind = "tar"
                # Open for the life of this object; close() closes it.
                self._tar = tarfile.open(path, "r:*")  # noqa: SIM115
                self.entries = _tar_entries(path, self._tar)
        except IngestError:
            self.close()
            raise
        except (zipfile.BadZipFile, tarfile.TarError, EOFError, OSError, zlib.error) as exc:
            self.close()
            raise IngestError(
                f"{path}: not a readable zip or tar archive ({exc}); expected a .zip, a .tar "
                "(.gz, .bz2, .xz) or a folder"
            ) from None
        except Exception as exc:  # lzma/bz2 raise their own errors on corrupt streams
            self.close()
            raise IngestError(f"{path}: corrupt archive ({type(exc).__name__}: {exc})") from None

    @contextlib.contextmanager
    def open(self, entry: Entry) -> Iterator[BinaryIO]:
        if self._zip is not None:
            with self._zip.open(entry.ref) as fh:
                yield fh
        elif self._tar is not None:
            fh = self._tar.extractfile(entry.ref)
            if fh is None:  # pragma: no cover - regular members always have a file
                raise IngestError(f"{self.path}: entry {entry.name!r} cannot be read")
            with fh:
                yield fh
        else:
            with Path(entry.ref).open("rb") as fh:
                yield fh

    def close(self) -> None:
        for f in (self._zip, self._tar):
            if f is not None:
                with contextlib.suppress(Exception):
                    f.close()


def _skipped(e: Entry) -> bool:
    return e.parts[0] == "__MACOSX" or any(p.startswith(".") for p in e.parts)


@dataclass
class _Plan:
    annotation: Entry | Path
    audio: list[Entry]
    left_out: int
    notes: list[str]


def _plan(src: _Source, annotation: Path | None) -> _Plan:
    files = [e for e in src.entries if not e.is_dir]
    usable = [e for e in files if not _skipped(e)]
    candidates = [e for e in usable if e.basename.casefold() == ANNOTATION]
    notes = []
    chosen: Entry | Path
    if annotation is not None:
        chosen = annotation
        if candidates:
            notes.append(f"used --annotation {annotation}; {candidates[0].name} was left out")
    elif len(candidates) == 1:
        chosen = candidates[0]
    elif not candidates:
        raise IngestError(
            f"{src.path}: no {ANNOTATION} inside; pass --annotation FILE (the release's audio "
            "archive holds only audio: 'dnia download' fetches the annotation from GitHub)"
        )
    else:
        names = ", ".join(e.name for e in candidates)
        raise IngestError(
            f"{src.path}: {len(candidates)} files named {ANNOTATION} ({names}); expected one: "
            "pass --annotation FILE, or ingest the folder that holds the one you want"
        )
    audio: list[Entry] = []
    by_name: dict[str, Entry] = {}
    for e in usable:
        if Path(e.basename).suffix.lower() not in AUDIO_EXTENSIONS:
            continue
        key = e.basename.casefold()
        if key in by_name:
            raise IngestError(
                f"{src.path}: two audio files named {e.basename}: {by_name[key].name} and "
                f"{e.name}; expected one per clip (ingest the folder that holds the clips you want)"
            )
        by_name[key] = e
        audio.append(e)
    if not audio:
        notes.append(f"no audio files ({' '.join(AUDIO_EXTENSIONS)}) in {src.path}")
    used = len(audio) + (1 if isinstance(chosen, Entry) else 0)
    return _Plan(chosen, audio, len(files) - used, notes)


# --- writing ---------------------------------------------------------------------------------


def _copy(fin: BinaryIO, dst: Path, declared: int, what: str) -> int:
    n = 0
    with dst.open("wb") as out:
        while block := fin.read(_COPY_BLOCK):
            n += len(block)
            if n > declared:
                raise IngestError(
                    f"{what}: yields more than the {declared} bytes it declares; refused "
                    "(corrupt or crafted archive), nothing was written"
                )
            out.write(block)
        out.flush()
        os.fsync(out.fileno())
    if n != declared:
        raise IngestError(
            f"{what}: {n} bytes where {declared} were declared (truncated or changed while "
            "reading); nothing was written"
        )
    return n


def _same_or_nested(a: Path, b: Path) -> bool:
    a, b = a.resolve(), b.resolve()
    return a == b or a in b.parents or b in a.parents


def _free_bytes(folder: Path) -> int | None:
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def _clean_leftovers(folder: Path, prefix: str) -> None:
    if folder.is_dir():
        for p in folder.glob(prefix + "*"):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)


def ingest(
    source: str | Path,
    to: str | Path,
    *,
    annotation: str | Path | None = None,
    force: bool = False,
    max_bytes: int = DEFAULT_MAX_BYTES,
    max_ratio: float = DEFAULT_MAX_RATIO,
    max_entries: int = DEFAULT_MAX_ENTRIES,
    show_progress: bool | None = None,
) -> IngestResult:
    """Lay out the root ``to`` from ``source`` (see the module docstring for every rule).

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
        Replace the ``annotation.csv`` and ``audio/`` of an existing root.
    max_bytes:
        The most bytes an archive may declare in all.
    max_ratio:
        The highest compression ratio accepted (uncompressed / compressed).
    max_entries:
        The most entries an archive may hold.
    show_progress:
        A tqdm bar on stderr; default only when stderr is a terminal.

    Raises
    ------
    IngestError
        One line naming the source and, where one is to blame, the entry;
        nothing has been written then.
    """
    from tqdm import tqdm

    source, to = Path(source), Path(to)
    if max_bytes <= 0:
        raise ValueError(f"max_bytes must be > 0, not {max_bytes}")
    if max_ratio < 1:
        raise ValueError(f"max_ratio must be >= 1, not {max_ratio}")
    if not source.exists():
        raise IngestError(f"{source}: no such file or folder; expected a zip, a tar or a folder")
    ann_path = Path(annotation) if annotation is not None else None
    if ann_path is not None and not ann_path.is_file():
        raise IngestError(f"{ann_path}: no such file; expected the annotation CSV (--annotation)")
    if source.is_dir() and _same_or_nested(source, to):
        raise IngestError(
            f"{source} and {to} are the same folder or one holds the other; choose a ROOT "
            "outside SOURCE (or, if SOURCE already is a root, point DNIA_DATA_DIR at it)"
        )
    if to.exists() and not to.is_dir():
        raise IngestError(f"{to}: exists and is not a folder; expected a folder for the root")
    existing = [n for n in (ANNOTATION, AUDIO_DIR) if (to / n).exists()]
    if existing and not force:
        raise IngestError(
            f"{to}: already holds {' and '.join(existing)}; pass --force to replace them, or "
            "choose another ROOT"
        )

    src = _Source(source)
    try:
        _check_names(source, src.entries)
        _check_sizes(source, src.kind, src.entries, src.bytes, max_bytes, max_ratio, max_entries)
        plan = _plan(src, ann_path)

        exists = to.is_dir()
        stage_parent = to if exists else to.parent
        prefix = TMP_PREFIX if exists else f"{TMP_PREFIX}{to.name}-"
        try:
            stage_parent.mkdir(parents=True, exist_ok=True)
            _clean_leftovers(stage_parent, prefix)
            stage = Path(tempfile.mkdtemp(prefix=prefix, dir=stage_parent))
        except OSError as exc:
            raise IngestError(
                f"{stage_parent}: not writable ({exc.strerror or exc}); choose another ROOT"
            ) from None
        try:
            needed = sum(e.size for e in plan.audio)
            needed += plan.annotation.size if isinstance(plan.annotation, Entry) else 0
            free = _free_bytes(stage)
            if free is not None and needed > free:
                raise IngestError(
                    f"not enough free space in {stage_parent}: {source} needs {needed} bytes, "
                    f"{free} free; nothing was written"
                )
            (stage / AUDIO_DIR).mkdir()
            if isinstance(plan.annotation, Entry):
                _extract(src, plan.annotation, stage / ANNOTATION)
                annotation_from = f"{source.name}:{plan.annotation.name}"
            else:
                with plan.annotation.open("rb") as fin:
                    _copy(fin, stage / ANNOTATION, plan.annotation.stat().st_size, str(ann_path))
                annotation_from = str(plan.annotation)
            if show_progress is None:
                show_progress = sys.stderr.isatty()
            bar = tqdm(
                plan.audio, desc="ingesting", unit="file", disable=not show_progress, leave=False
            )
            for e in bar:
                _extract(src, e, stage / AUDIO_DIR / e.basename)
            fsync_dir(stage / AUDIO_DIR)
            fsync_dir(stage)
            replaced = _commit(stage, to, exists)
        except BaseException:
            shutil.rmtree(stage, ignore_errors=True)
            raise
    finally:
        src.close()
    return IngestResult(
        root=to,
        kind=src.kind,
        annotation_from=annotation_from,
        audio_files=len(plan.audio),
        left_out=plan.left_out,
        replaced=replaced,
        notes=plan.notes,
    )


def _extract(src: _Source, e: Entry, dst: Path) -> None:
    what = f"{src.path}: entry {e.name!r}"
    try:
        with src.open(e) as fin:
            _copy(fin, dst, e.size, what)
    except IngestError:
        raise
    except OSError as exc:
        if exc.errno in (errno.ENOSPC, errno.EDQUOT):
            raise IngestError(
                f"no space left on the device writing {dst.parent}; nothing was written"
            ) from None
        if exc.filename == str(dst) or (exc.filename is None and exc.errno == errno.EROFS):
            raise IngestError(
                f"{dst.parent}: cannot write ({exc.strerror or exc}); nothing was written"
            ) from None
        raise IngestError(f"{what}: cannot be read ({exc})") from None
    except Exception as exc:  # BadZipFile (CRC), zlib/lzma/bz2 errors, EOFError
        raise IngestError(
            f"{what}: corrupt ({type(exc).__name__}: {exc}); nothing was written"
        ) from None


def _commit(stage: Path, to: Path, exists: bool) -> bool:
    """Move the staged root into place; True when existing pieces were replaced."""
    if not exists:
        os.rename(stage, to)
        fsync_dir(to.parent)
        return False
    old = stage / ".old"
    old.mkdir()
    moved: list[str] = []
    replaced = False
    try:
        for name in (ANNOTATION, AUDIO_DIR, MANIFEST):
            if (to / name).exists():
                os.replace(to / name, old / name)
                moved.append(name)
                replaced = True
            if (stage / name).exists():
                os.replace(stage / name, to / name)
    except OSError:
        # Put the old pieces back where they were.
        for name in moved:
            with contextlib.suppress(OSError):
                if (to / name).exists() and (to / name).is_dir():
                    shutil.rmtree(to / name)
                os.replace(old / name, to / name)
        raise
    fsync_dir(to)
    shutil.rmtree(stage, ignore_errors=True)
    return replaced


def finish_root(root: str | Path, *, jobs: int | None = None) -> tuple[Any, int | None]:
    """Write ``ROOT/data_manifest.csv`` and validate the root.

    The manifest is written only when the annotation parses without a
    problem (the validation report lists the problems otherwise).

    Returns
    -------
    (report, clips)
        The :class:`dnia.findings.Report` of :func:`dnia.validate.validate_root`
        and the number of manifest rows written (``None`` when none was).
    """
    from dnia import manifest
    from dnia.root import open_root
    from dnia.validate import validate_root

    r = open_root(root)
    parsed = r.parse()
    written = None
    if not parsed.problems:
        rows = manifest.build(r, parsed.records, jobs=jobs)
        manifest.write(r.manifest_path, rows)
        written = len(rows)
    report = validate_root(r.path, jobs=jobs)
    return report, written
