"""Folder sources: every file walked and checked, links refused or followed inside, files reopened safely."""

from __future__ import annotations

import contextlib
import errno
import os
import stat
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import BinaryIO

from dnia.ingest.entry import (
    O_BINARY,
    O_NOFOLLOW,
    O_NONBLOCK,
    SPECIAL_FILE_KINDS,
    Entry,
    IngestError,
)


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


def folder_entries(source: Path, follow_links: bool = False) -> list[Entry]:
    """Every file of the folder ``source``, checked (see :mod:`dnia.ingest`)."""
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
                kind = next((k for t, k in SPECIAL_FILE_KINDS if t(st.st_mode)), "special file")
                raise _refuse_entry(source, rel, f"is a {kind}")
        stack.extend(reversed(subdirs))  # walked in name order, depth first
    return out


@contextlib.contextmanager
def open_checked(source: Path, entry: Entry) -> Iterator[BinaryIO]:
    """Open the folder's file ``entry`` without following a link; it must be the file checked.

    Raises
    ------
    IngestError
        When the file was replaced (by a link, or another file) since it was checked.
    """
    ref: _FileRef = entry.ref
    changed = IngestError(
        f"{source}: {entry.name!r} changed since it was checked (it is no longer "
        "the file checked); refused, nothing was written"
    )
    try:
        fd = os.open(ref.path, os.O_RDONLY | O_NOFOLLOW | O_NONBLOCK | O_BINARY)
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
