"""Crash-safe file writing: a temporary file in the same folder, fsync, rename.

An interrupted run leaves every file either as it was or complete (DESIGN.md
section 5).  The temporary file lives beside the target so the final
``os.replace`` is an atomic rename on the same file system; the folder is
fsynced afterwards so the rename itself survives a power cut.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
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
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + path.name + ".", dir=path.parent)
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
