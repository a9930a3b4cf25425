"""An opened source of any kind (zip, tar, folder) and the name checks every kind gets."""

from __future__ import annotations

import contextlib
import tarfile
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from dnia.ingest.archives import close_quietly, open_archive
from dnia.ingest.entry import Entry, IngestError
from dnia.ingest.folders import folder_entries, open_checked


class Source:
    """An opened source: its checked entries and a way to read one.

    Attributes
    ----------
    path:
        The source as given.
    kind:
        ``"zip"``, ``"tar"`` or ``"folder"``.
    entries:
        Its entries, checked (:class:`~dnia.ingest.entry.Entry`).
    bytes:
        The archive's size in bytes (0 for a folder).
    """

    def __init__(self, path: Path, *, follow_links: bool = False) -> None:
        self.path = path
        self._zip: zipfile.ZipFile | None = None
        self._tar: tarfile.TarFile | None = None
        if path.is_dir():
            self.kind = "folder"
            self.entries = folder_entries(path, follow_links)
            self.bytes = 0
            return
        self.kind, handle, self.entries, self.bytes = open_archive(path)
        if isinstance(handle, zipfile.ZipFile):
            self._zip = handle
        else:
            self._tar = handle

    @contextlib.contextmanager
    def open(self, entry: Entry) -> Iterator[BinaryIO]:
        """The bytes of ``entry``, read from the archive or the folder."""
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
            with open_checked(self.path, entry) as fh:
                yield fh

    def close(self) -> None:
        """Close the archive, if one is open."""
        for f in (self._zip, self._tar):
            close_quietly(f)


def check_names(source: Path, entries: list[Entry]) -> None:
    """Refuse names that appear twice, differ only in case, or are both a file and a folder."""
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
