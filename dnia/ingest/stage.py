"""Writing a root: exact copies into a temporary folder beside or inside ROOT, then renames."""

from __future__ import annotations

import contextlib
import errno
import os
import re
import secrets
import shutil
from pathlib import Path
from typing import BinaryIO

from dnia.fsutil import fsync_dir
from dnia.ingest.entry import O_BINARY, O_NOFOLLOW, Entry, IngestError
from dnia.ingest.source import Source
from dnia.root import ANNOTATION, AUDIO_DIR, MANIFEST

_COPY_BLOCK = 1 << 20


def copy_exact(fin: BinaryIO, dst: Path, declared: int, what: str, mode: int = 0o666) -> int:
    """Copy ``declared`` bytes to a new file ``dst`` of mode ``mode & ~umask``."""
    n = 0
    fd = os.open(dst, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | O_NOFOLLOW | O_BINARY, mode)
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


def same_or_nested(a: Path, b: Path) -> bool:
    a, b = a.resolve(), b.resolve()
    return a == b or a in b.parents or b in a.parents


def free_bytes(folder: Path) -> int | None:
    try:
        return shutil.disk_usage(folder).free
    except OSError:
        return None


def make_stage(parent: Path, prefix: str) -> Path:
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


def missing_parents(folder: Path) -> list[Path]:
    """``folder`` and its ancestors that do not exist yet, deepest first."""
    missing = []
    p = folder
    while not p.exists() and p != p.parent:
        missing.append(p)
        p = p.parent
    return missing


#: The random part of a staging folder's name (:func:`make_stage`): 8 hex digits.
_STAGE_TOKEN = re.compile(r"[0-9a-f]{8}")


def clean_leftovers(folder: Path, prefix: str) -> list[Path]:
    """Remove the staging folders ``folder/prefix<8 hex digits>`` a killed run left.

    Only names :func:`make_stage` gives with exactly this ``prefix`` match
    (``.dnia-ingest-root-`` never matches the stage of a root named
    ``root-b``), and the caller holds the lock that every run staging there
    holds (:func:`dnia.lock.writing_root`), so no live run's folder is removed.

    Returns
    -------
    list of Path
        The folders removed.
    """
    removed = []
    if folder.is_dir():
        for p in folder.glob(prefix + "*"):
            if not _STAGE_TOKEN.fullmatch(p.name[len(prefix) :]):
                continue
            if p.is_dir() and not p.is_symlink():
                shutil.rmtree(p, ignore_errors=True)
                removed.append(p)
    return removed


def remove_empty(folders: list[Path]) -> None:
    """Remove the folders this run created (deepest first) where they are still empty."""
    for p in folders:
        with contextlib.suppress(OSError):
            p.rmdir()


def extract(src: Source, e: Entry, dst: Path) -> None:
    what = f"{src.path}: entry {e.name!r}"
    try:
        with src.open(e) as fin:
            copy_exact(fin, dst, e.size, what, e.mode)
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


def commit_stage(stage: Path, to: Path, exists: bool) -> bool:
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
