"""Lay out a DNIA root from an archive or a folder, safely.

``ingest(SOURCE, ROOT)`` takes a zip, a tar (any compression :mod:`tarfile`
reads: gzip, bzip2, xz) or a folder, finds ``annotation.csv`` and the clips
wherever they lie in it (a top-level folder, ``DNIA/audio/``, audio beside
the CSV, clips split over several folders), and writes a root
(docs/architecture.md)::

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
the run.

A folder is held to the same rules: a device file, FIFO or socket is refused,
and so is every symbolic link by default, naming the link.  With
``follow_links`` (``--follow-links``) a link whose target lies inside the
folder is followed: a file's bytes are copied (the root holds a regular file,
never a link), a folder is walked once (a link back to a folder already
walked, a loop, is not walked again).  A link whose target lies outside the
folder is always refused, naming the link and its target, and so is a broken
link or a loop of links.  Each file is opened without following a link and
must still be the file checked (device and inode), else the run stops.  (The
SOURCE argument itself, and ``annotation=``, may be links: the user named
them.)

Modes are never widened: a copied file gets ``0o666 & ~umask`` narrowed to
the mode of its source (the file in a folder, the link's target, the archive
itself for its entries, the ``annotation=`` file), so a 0600 source gives a
0600 (or narrower) copy.  The root folder and ``audio/`` get ``0o777 &
~umask``, as ``mkdir`` gives.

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
import dataclasses
import errno
import functools
import os
import re
import secrets
import shutil
import stat
import sys
import tarfile
import zipfile
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

from dnia.errors import DniaError
from dnia.fsutil import fsync_dir
from dnia.lock import root_lock
from dnia.outputs import MARKER, check_output, write_marker, written_by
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
#: Flags that make ``os.open`` refuse a symbolic link as the last component
#: (0 where the platform has none) and keep binary data as is on Windows.
_O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_O_BINARY = getattr(os, "O_BINARY", 0)
_O_NONBLOCK = getattr(os, "O_NONBLOCK", 0)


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
        What the source needs to open it (a ``ZipInfo``, a ``TarInfo``, a
        :class:`_FileRef`).
    mode:
        The widest permission bits its copy may have (``0o666`` narrowed to
        the source's mode); the umask narrows them further.
    ident:
        ``(st_dev, st_ino)`` of a folder's file (two names of one file, e.g. a
        link and its target, are one clip), else ``None``.
    """

    name: str
    parts: tuple[str, ...]
    is_dir: bool
    size: int
    compressed: int | None
    ref: Any = field(compare=False, repr=False)
    mode: int = 0o666
    ident: tuple[int, int] | None = None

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


@dataclass(frozen=True)
class _FileRef:
    """A folder's file as checked: its real path (links resolved) and identity."""

    path: Path
    dev: int
    ino: int


def _refuse_entry(source: Path, rel: str, why: str) -> IngestError:
    return IngestError(f"{source}: {rel!r} {why}; refused, nothing was written")


def _follow(
    source: Path, base: Path, rel: str, link: Path, follow_links: bool
) -> tuple[Path, os.stat_result]:
    """Where the link ``link`` (``rel`` in the source) leads, if it may be followed."""
    try:
        shown = os.readlink(link)
    except OSError:
        shown = "?"
    try:
        real = Path(os.path.realpath(link, strict=True))
        st = os.stat(real)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            why = f"is a symbolic link loop (to {shown!r})"
        elif exc.errno in (errno.ENOENT, errno.ENOTDIR):
            why = f"is a broken symbolic link (to {shown!r})"
        else:
            why = f"is a symbolic link (to {shown!r}) that cannot be followed ({exc.strerror})"
        raise _refuse_entry(source, rel, why) from None
    if real != base and base not in real.parents:
        raise _refuse_entry(
            source,
            rel,
            f"is a symbolic link to {str(real)!r}, outside {source} (a link out of SOURCE is "
            "never copied, even with --follow-links)",
        )
    if not follow_links:
        raise _refuse_entry(
            source,
            rel,
            f"is a symbolic link (to {shown!r}); pass --follow-links to copy links whose "
            "target lies inside SOURCE",
        )
    return real, st


def _folder_entries(source: Path, follow_links: bool = False) -> list[Entry]:
    """Every file of the folder ``source``, checked (see the module docstring)."""
    base = Path(os.path.realpath(source))
    out: list[Entry] = []
    walked: set[tuple[int, int]] = set()
    stack: list[tuple[str, Path]] = [("", base)]  # (name in the source, real folder)
    while stack:
        rel_dir, real_dir = stack.pop()
        try:
            st = os.stat(real_dir)
            if (st.st_dev, st.st_ino) in walked:
                continue  # reached again through a link (a loop, or a second name)
            walked.add((st.st_dev, st.st_ino))
            with os.scandir(real_dir) as it:
                items = sorted(it, key=lambda d: d.name)
        except OSError as exc:
            raise _refuse_entry(
                source, rel_dir or ".", f"cannot be listed ({exc.strerror or exc})"
            ) from None
        subdirs: list[tuple[str, Path]] = []
        for d in items:
            # Hidden files and folders (.git, .DS_Store) are neither checked nor laid out.
            if d.name.startswith("."):
                continue
            rel = f"{rel_dir}/{d.name}" if rel_dir else d.name
            path = Path(d.path)
            try:
                st = d.stat(follow_symlinks=False)
            except OSError as exc:
                raise _refuse_entry(source, rel, f"is unreadable ({exc.strerror})") from None
            if stat.S_ISLNK(st.st_mode):
                path, st = _follow(source, base, rel, path, follow_links)
            if stat.S_ISDIR(st.st_mode):
                subdirs.append((rel, path))
            elif stat.S_ISREG(st.st_mode):
                ref = _FileRef(path, st.st_dev, st.st_ino)
                out.append(
                    Entry(
                        rel,
                        tuple(rel.split("/")),
                        False,
                        st.st_size,
                        None,
                        ref,
                        mode=stat.S_IMODE(st.st_mode) & 0o666,
                        ident=(st.st_dev, st.st_ino),
                    )
                )
            else:
                kind = next((k for t, k in _ZIP_MODE_KINDS if t(st.st_mode)), "special file")
                raise _refuse_entry(source, rel, f"is a {kind}")
        stack.extend(reversed(subdirs))  # walked in name order, depth first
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

    def __init__(self, path: Path, *, follow_links: bool = False) -> None:
        self.path = path
        self._zip: zipfile.ZipFile | None = None
        self._tar: tarfile.TarFile | None = None
        if path.is_dir():
            self.kind = "folder"
            self.entries = _folder_entries(path, follow_links)
            self.bytes = 0
            return
        try:
            with path.open("rb") as fh:
                magic = fh.read(4)
        except OSError as exc:
            raise IngestError(f"{path}: cannot read ({exc.strerror or exc})") from None
        st = path.stat()
        self.bytes = st.st_size
        # An archive's entries are as private as the archive: never wider than its mode.
        mode = stat.S_IMODE(st.st_mode) & 0o666
        try:
            if magic[:2] == b"PK":
                self.kind = "zip"
                self._zip = zipfile.ZipFile(path)
                entries = _zip_entries(path, self._zip)
            else:
                self.kind = "tar"
                # Open for the life of this object; close() closes it.
                self._tar = tarfile.open(path, "r:*")  # noqa: SIM115
                entries = _tar_entries(path, self._tar)
            self.entries = [dataclasses.replace(e, mode=mode) for e in entries]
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
            ref: _FileRef = entry.ref
            changed = IngestError(
                f"{self.path}: {entry.name!r} changed since it was checked (it is no longer "
                "the file checked); refused, nothing was written"
            )
            try:
                fd = os.open(ref.path, os.O_RDONLY | _O_NOFOLLOW | _O_NONBLOCK | _O_BINARY)
            except OSError as exc:
                if exc.errno == errno.ELOOP:  # replaced by a link since it was checked
                    raise changed from None
                raise
            try:
                st = os.fstat(fd)
                if not stat.S_ISREG(st.st_mode) or (st.st_dev, st.st_ino) != (ref.dev, ref.ino):
                    raise changed
                fh = os.fdopen(fd, "rb")
            except BaseException:
                os.close(fd)
                raise
            with fh:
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


def _one_per_file(entries: Iterable[Entry]) -> list[Entry]:
    """``entries`` less those that name a file already named (a folder's link and its target)."""
    out: list[Entry] = []
    seen: set[tuple[int, int]] = set()
    for e in entries:
        if e.ident is not None:
            if e.ident in seen:
                continue
            seen.add(e.ident)
        out.append(e)
    return out


def _plan(src: _Source, annotation: Path | None) -> _Plan:
    files = [e for e in src.entries if not e.is_dir]
    usable = [e for e in files if not _skipped(e)]
    candidates = _one_per_file(e for e in usable if e.basename.casefold() == ANNOTATION)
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
        if key in by_name and e.ident is not None and e.ident == by_name[key].ident:
            continue  # one file under two names (a link and its target): one clip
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


def _copy(fin: BinaryIO, dst: Path, declared: int, what: str, mode: int = 0o666) -> int:
    """Copy ``declared`` bytes to a new file ``dst`` of mode ``mode & ~umask``."""
    n = 0
    fd = os.open(dst, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | _O_NOFOLLOW | _O_BINARY, mode)
    with os.fdopen(fd, "wb") as out:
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


def _make_stage(parent: Path, prefix: str) -> Path:
    """A new folder ``parent/prefix<random>`` of mode ``0o777 & ~umask``.

    (:func:`tempfile.mkdtemp` makes 0700, which the root would keep.)
    """
    for _ in range(100):
        path = parent / f"{prefix}{secrets.token_hex(4)}"
        try:
            os.mkdir(path, 0o777)
        except FileExistsError:
            continue
        return path
    raise FileExistsError(errno.EEXIST, "no unused temporary name", str(parent))


def _missing_parents(folder: Path) -> list[Path]:
    """``folder`` and its ancestors that do not exist yet, deepest first."""
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    return missing


def _clean_leftovers(folder: Path, prefix: str) -> None:
    if folder.is_dir():
        for p in folder.glob(prefix + "*"):
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)


#: The command name in the marker of a root ingest laid out.
MARKER_COMMAND = "ingest"


def laid_out_by_dnia(root: Path) -> bool:
    """Whether ``dnia ingest`` (its marker) or ``dnia download`` (its record) laid out ``root``."""
    from dnia.download.settings import RECORD_NAME  # cycle: dnia.download imports this module

    return written_by(root, MARKER_COMMAND) or (root / RECORD_NAME).is_file()


def _locking_existing_root(fn: Any) -> Any:
    """Hold the lock of ``to`` while ``fn`` writes into it, when it is an existing folder."""

    @functools.wraps(fn)
    def wrapper(source: str | os.PathLike, to: str | os.PathLike, *args: Any, **kwargs: Any):
        target = Path(to).expanduser()
        if not target.is_dir():
            return fn(source, to, *args, **kwargs)
        with root_lock(target, "ingest"):
            return fn(source, to, *args, **kwargs)

    return wrapper


@_locking_existing_root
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
    follow_links:
        In a folder, follow symbolic links whose target lies inside it (their
        bytes are copied).  Without it every link is refused; a link out of
        the folder, a broken link and a loop are refused always.  Archives
        refuse links whatever this says.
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
    check_output(to, option="--to", output_is_root=True)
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

    src = _Source(source, follow_links=follow_links)
    try:
        _check_names(source, src.entries)
        _check_sizes(source, src.kind, src.entries, src.bytes, max_bytes, max_ratio, max_entries)
        plan = _plan(src, ann_path)

        exists = to.is_dir()
        stage_parent = to if exists else to.parent
        prefix = TMP_PREFIX if exists else f"{TMP_PREFIX}{to.name}-"
        created = _missing_parents(stage_parent)
        try:
            stage_parent.mkdir(parents=True, exist_ok=True)
            _clean_leftovers(stage_parent, prefix)
            stage = _make_stage(stage_parent, prefix)
        except OSError as exc:
            _remove_empty(created)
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
                    st = os.fstat(fin.fileno())
                    _copy(
                        fin,
                        stage / ANNOTATION,
                        st.st_size,
                        str(ann_path),
                        stat.S_IMODE(st.st_mode) & 0o666,
                    )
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
            if not exists:
                write_marker(stage, MARKER_COMMAND)
            replaced = _commit(stage, to, exists)
            if exists and not written_by(to, MARKER_COMMAND):
                write_marker(to, MARKER_COMMAND)
        except BaseException:
            shutil.rmtree(stage, ignore_errors=True)
            _remove_empty(created)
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


def _remove_empty(folders: list[Path]) -> None:
    """Remove the folders this run created (deepest first) where they are still empty."""
    for p in folders:
        with contextlib.suppress(OSError):
            p.rmdir()


def _extract(src: _Source, e: Entry, dst: Path) -> None:
    what = f"{src.path}: entry {e.name!r}"
    try:
        with src.open(e) as fin:
            _copy(fin, dst, e.size, what, e.mode)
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
