"""What every kind of source gives: checked entries, the error, the limits, the open flags."""

from __future__ import annotations

import os
import stat
from dataclasses import dataclass, field
from typing import Any

from dnia.errors import DniaError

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

#: The start of the name of the temporary folder a root is assembled in.
TMP_PREFIX = ".dnia-ingest-"
#: Flags that make ``os.open`` refuse a symbolic link as the last component
#: (0 where the platform has none) and keep binary data as is on Windows.
O_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
O_BINARY = getattr(os, "O_BINARY", 0)
O_NONBLOCK = getattr(os, "O_NONBLOCK", 0)


#: The kinds of file never laid out: a test of ``st_mode`` and how messages name it.
SPECIAL_FILE_KINDS = (
    (stat.S_ISLNK, "symbolic link"),
    (stat.S_ISCHR, "character device"),
    (stat.S_ISBLK, "block device"),
    (stat.S_ISFIFO, "FIFO (named pipe)"),
    (stat.S_ISSOCK, "socket"),
)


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
        ``_FileRef`` of
        :mod:`dnia.ingest.folders`).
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
