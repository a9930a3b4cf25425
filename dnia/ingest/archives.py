"""Zip and tar sources: their entries checked (names, kinds, encryption) and zip bombs refused."""

from __future__ import annotations

import contextlib
import dataclasses
import re
import stat
import tarfile
import zipfile
import zlib
from pathlib import Path

from dnia.ingest.entry import RATIO_FLOOR_BYTES, SPECIAL_FILE_KINDS, Entry, IngestError


def open_archive(path: Path) -> tuple[str, zipfile.ZipFile | tarfile.TarFile, list[Entry], int]:
    """Open the zip or tar ``path``: its kind, the open archive, its checked entries, its bytes.

    Raises
    ------
    IngestError
        For an unreadable file, a corrupt archive or a refused entry (the
        archive is closed then).
    """
    try:
        with path.open("rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise IngestError(f"{path}: cannot read ({exc.strerror or exc})") from None
    st = path.stat()
    # An archive's entries are as private as the archive: never wider than its mode.
    mode = stat.S_IMODE(st.st_mode) & 0o666
    handle: zipfile.ZipFile | tarfile.TarFile | None = None
    try:
        if magic[:2] == b"PK":
            kind = "zip"
            handle = zipfile.ZipFile(path)
            entries = _zip_entries(path, handle)
        else:
            kind = "tar"
            # Open for the life of the source; Source.close() closes it.
            handle = tarfile.open(path, "r:*")  # noqa: SIM115
            entries = _tar_entries(path, handle)
        return kind, handle, [dataclasses.replace(e, mode=mode) for e in entries], st.st_size
    except IngestError:
        close_quietly(handle)
        raise
    except (zipfile.BadZipFile, tarfile.TarError, EOFError, OSError, zlib.error) as exc:
        close_quietly(handle)
        raise IngestError(
            f"{path}: not a readable zip or tar archive ({exc}); expected a .zip, a .tar "
            "(.gz, .bz2, .xz) or a folder"
        ) from None
    except Exception as exc:  # lzma/bz2 raise their own errors on corrupt streams
        close_quietly(handle)
        raise IngestError(f"{path}: corrupt archive ({type(exc).__name__}: {exc})") from None


def close_quietly(handle: zipfile.ZipFile | tarfile.TarFile | None) -> None:
    """Close an archive where one is open, whatever closing raises."""
    if handle is not None:
        with contextlib.suppress(Exception):
            handle.close()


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


def _zip_entries(source: Path, zf: zipfile.ZipFile) -> list[Entry]:
    out = []
    for info in zf.infolist():
        parts = _split_name(source, info.filename)
        mode = info.external_attr >> 16
        for test, kind in SPECIAL_FILE_KINDS:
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


def check_sizes(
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
