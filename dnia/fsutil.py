"""Crash-safe file writing (a temporary file in the same folder, fsync, rename), regular reads.

An interrupted run leaves every file either as it was or complete
(docs/architecture.md).  The temporary file lives beside the target so the final
``os.replace`` is an atomic rename on the same file system; the folder is
fsynced afterwards so the rename itself survives a power cut.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import os
import stat
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import IO

#: Prefix of every temporary file this module creates; ``clean_temporaries``
#: removes leftovers of a killed run that carry it.
TMP_PREFIX = ".dnia-tmp-"


def _read_umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


#: The process umask, read once at import (os.umask can only be read by setting it).
_UMASK = _read_umask()

#: Errors of writing that a user fixes (space, quota, permissions, a read-only mount).
WRITE_ERRNOS = frozenset(
    {errno.ENOSPC, errno.EDQUOT, errno.EROFS, errno.EACCES, errno.EPERM, errno.EFBIG, errno.EIO}
)


def name_write_error(exc: OSError, path: str | os.PathLike) -> OSError:
    """``exc`` with ``filename`` set to ``path`` where the OS gave none (``write()`` gives none)."""
    if exc.filename is None and exc.errno in WRITE_ERRNOS:
        named = OSError(exc.errno, exc.strerror, str(path))
        named.__cause__ = exc
        return named
    return exc


def fsync_dir(path: str | Path) -> None:
    """fsync a folder so a rename inside it is durable (no-op where unsupported)."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "wb", **kwargs) -> Iterator[IO]:
    """Open a temporary file that replaces ``path`` atomically when the block ends.

    If the block raises, the temporary file is removed and ``path`` is left
    untouched.  ``mode`` is ``"wb"`` or ``"w"`` (then ``encoding`` defaults to
    UTF-8 and ``newline`` to ``""`` so the caller controls line ends).
    """
    if mode not in ("wb", "w"):
        raise ValueError(f"atomic_open supports modes 'wb' and 'w', not {mode!r}")
    path = Path(path)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + path.name + ".", dir=path.parent)
    except OSError as exc:
        if exc.errno in WRITE_ERRNOS:  # name the file asked for, not the temporary one
            raise OSError(exc.errno, exc.strerror, str(path)) from None
        raise
    if mode == "w":
        kwargs.setdefault("encoding", "utf-8")
        kwargs.setdefault("newline", "")
    try:
        # mkstemp creates 0600; give the file the mode a plain open() would
        # (or the mode of the file it replaces).
        try:
            perm = path.stat().st_mode & 0o7777
        except OSError:
            perm = 0o666 & ~_UMASK
        os.chmod(tmp, perm)
        with os.fdopen(fd, mode, **kwargs) as fh:
            yield fh
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        named = name_write_error(exc, path)
        if named is exc:
            raise
        raise named from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise
    fsync_dir(path.parent)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_open(path, "wb") as fh:
        fh.write(data)


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` (UTF-8, line ends as given) to ``path`` atomically."""
    with atomic_open(path, "w") as fh:
        fh.write(text)


def atomic_copy(src: str | Path, dst: str | Path, chunk: int = 1 << 20) -> None:
    """Copy ``src`` to ``dst`` atomically, keeping ``src``'s modification time."""
    src = Path(src)
    with src.open("rb") as fin, atomic_open(dst, "wb") as fout:
        while block := fin.read(chunk):
            fout.write(block)
    st = src.stat()
    os.utime(dst, ns=(st.st_atime_ns, st.st_mtime_ns))


def clean_temporaries(folder: str | Path) -> list[Path]:
    """Remove temporary files a killed run of this module left in ``folder``."""
    removed = []
    folder = Path(folder)
    if folder.is_dir():
        for p in folder.glob(TMP_PREFIX + "*"):
            with contextlib.suppress(OSError):
                p.unlink()
                removed.append(p)
    return removed


def sha256_file(path: str | Path, chunk: int = 1 << 20) -> str:
    """The hex sha256 of a file, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


class NotARegularFile(OSError):
    """A path names a FIFO, socket, device or folder where a regular file was expected."""


def kind_of(mode: int) -> str:
    """What a file of ``st_mode`` ``mode`` is, in words (``a FIFO (named pipe)``, ``a folder``)."""
    if stat.S_ISFIFO(mode):
        return "a FIFO (named pipe)"
    if stat.S_ISSOCK(mode):
        return "a socket"
    if stat.S_ISCHR(mode) or stat.S_ISBLK(mode):
        return "a device"
    if stat.S_ISDIR(mode):
        return "a folder"
    if stat.S_ISLNK(mode):
        return "a symbolic link"
    return "not a regular file"


def read_regular(path: str | os.PathLike) -> bytes:
    """The bytes of ``path``, refusing anything but a regular file without blocking on it.

    The file is opened with ``O_NONBLOCK`` and checked with ``fstat`` before
    a byte is read, so a FIFO named like a clip cannot hang the caller.

    Raises
    ------
    FileNotFoundError
        When ``path`` does not exist.
    NotARegularFile
        When it is a FIFO, socket, device or folder (``strerror`` says which).
    """
    fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise NotARegularFile(
                errno.EINVAL, f"{kind_of(st.st_mode)}, not an audio file", str(path)
            )
        os.set_blocking(fd, True)
        with os.fdopen(fd, "rb", closefd=False) as fh:
            return fh.read()
    finally:
        os.close(fd)
