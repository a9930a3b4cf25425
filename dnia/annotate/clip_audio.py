"""A clip's audio file as the listening study serves it: opened safely, then streamed.

The study's ``audio/`` folder is opened once when the app starts
(:class:`AudioFolder`); each request opens its clip's file inside that
folder (``dir_fd``), without following a symbolic link (``O_NOFOLLOW``) and
without blocking (``O_NONBLOCK``), then checks what it opened
(``fstat``: a regular file) and serves from that descriptor only, so a file
swapped between the check and the read cannot slip through.  What can go
wrong while the server runs is answered 4xx with one line, never 500, a
hang or a dropped connection:

==================================================  ======
the file was deleted (or its folder)                404
a FIFO, device, socket or folder in its place       409
a symbolic link in its place (it may lead anywhere)  409
it cannot be read (permissions, an I/O error)       409
==================================================  ======

:class:`ClipAudioResponse` answers ``GET`` and ``HEAD`` with the whole file,
or one ``Range: bytes=...`` with 206 (a range past the end: 416; several
ranges or one it cannot parse: the whole file, as RFC 9110 allows).
"""

from __future__ import annotations

import errno
import os
import stat
from dataclasses import dataclass
from email.utils import formatdate
from pathlib import Path
from typing import Any

import anyio

from dnia.annotate.web import LOG, Refused
from dnia.fsutil import kind_of

_NOFOLLOW = getattr(os, "O_NOFOLLOW", 0)
_NONBLOCK = getattr(os, "O_NONBLOCK", 0)
_DIRECTORY = getattr(os, "O_DIRECTORY", 0)
_CLOEXEC = getattr(os, "O_CLOEXEC", 0)
#: Whether files can be opened relative to a folder's descriptor here (not on Windows).
_DIR_FD = os.open in os.supports_dir_fd

#: Bytes read and sent at a time.
CHUNK = 64 * 1024


@dataclass
class OpenClip:
    """A clip's audio file, opened and checked: its descriptor, size (bytes) and mtime (Unix s)."""

    clip_id: str
    fd: int
    size: int
    mtime: float

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


class AudioFolder:
    """The study's ``audio/`` folder, opened once; its clips opened inside it (module docstring)."""

    def __init__(self, folder: str | os.PathLike) -> None:
        self.folder = Path(folder)
        self.fd = os.open(self.folder, os.O_RDONLY | _DIRECTORY | _CLOEXEC) if _DIR_FD else -1

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1

    def _open_name(self, parts: tuple[str, ...]) -> int:
        """The descriptor of ``folder/parts...``, no component a symbolic link."""
        if not _DIR_FD:
            return os.open(self.folder.joinpath(*parts), os.O_RDONLY | _NONBLOCK | _NOFOLLOW)
        fds: list[int] = []
        try:
            at = self.fd
            for name in parts[:-1]:
                at = os.open(name, os.O_RDONLY | _DIRECTORY | _NOFOLLOW | _CLOEXEC, dir_fd=at)
                fds.append(at)
            return os.open(parts[-1], os.O_RDONLY | _NONBLOCK | _NOFOLLOW | _CLOEXEC, dir_fd=at)
        finally:
            for fd in fds:
                os.close(fd)

    def open(self, clip_id: str, path: Path) -> OpenClip:
        """Open the audio of ``clip_id`` (``path``: inside the folder) for serving.

        Raises
        ------
        Refused
            404 when the file is gone, 409 when something else stands in its
            place or it cannot be read (module docstring); logged.
        """
        rel = Path(os.path.relpath(path, self.folder))
        shown = f"audio/{rel.as_posix()}"
        try:
            fd = self._open_name(rel.parts)
        except FileNotFoundError:
            raise _gone(clip_id, f"{shown} was deleted") from None
        except OSError as exc:
            raise _changed(clip_id, f"{shown}: {_open_reason(exc, self.folder / rel)}") from None
        try:
            st = os.fstat(fd)
            if not stat.S_ISREG(st.st_mode):
                raise _changed(clip_id, f"{shown} is {kind_of(st.st_mode)}, not an audio file")
            os.set_blocking(fd, True)
        except BaseException:
            os.close(fd)
            raise
        return OpenClip(clip_id, fd, st.st_size, st.st_mtime)


def _open_reason(exc: OSError, path: Path) -> str:
    """Why opening a clip failed, in words."""
    # O_NOFOLLOW on a link: ELOOP (Linux, macOS), EMLINK (FreeBSD).
    if exc.errno in (errno.ELOOP, errno.EMLINK) or os.path.islink(path):
        return "is now a symbolic link; a clip is served only from a file inside audio/"
    if exc.errno == errno.ENXIO:
        return "is a socket, not an audio file"
    return f"cannot be read ({exc.strerror or exc})"


def _gone(clip_id: str, why: str) -> Refused:
    return Refused(404, f"the audio of clip {clip_id} is not available: {why}", logged=True)


def _changed(clip_id: str, why: str) -> Refused:
    return Refused(409, f"the audio of clip {clip_id} cannot be served: {why}", logged=True)


def byte_range(header: str | None, size: int) -> tuple[int, int] | None:
    """The one byte range ``[start, end)`` a ``Range`` header asks of a ``size``-byte file.

    None: serve the whole file (no header, several ranges, or one that cannot
    be parsed, which a server may ignore).

    Raises
    ------
    Refused
        416 for a range that starts at or past the end.
    """
    if not header:
        return None
    unit, _, spec = header.partition("=")
    if unit.strip().lower() != "bytes" or "," in spec:
        return None
    first, dash, last = spec.strip().partition("-")
    first, last = first.strip(), last.strip()
    if not dash or not (first.isdigit() or first == "") or not (last.isdigit() or last == ""):
        return None
    if first == "":  # the last N bytes
        if last == "" or int(last) == 0:
            return None
        return max(0, size - int(last)), size
    start = int(first)
    end = size if last == "" else min(size, int(last) + 1)
    if start >= size:
        raise Refused(416, f"range {header[:40]!r} starts past the end of the {size}-byte file")
    if end <= start:
        return None
    return start, end


class ClipAudioResponse:
    """The ASGI answer that streams an :class:`OpenClip` (module docstring); closes it."""

    def __init__(self, clip: OpenClip, span: tuple[int, int] | None, *, head: bool) -> None:
        self.clip = clip
        self.span = span
        self.head = head
        self.status_code = 200 if span is None else 206
        self.background = None

    def _headers(self, start: int, end: int) -> list[tuple[bytes, bytes]]:
        out = [
            (b"content-type", b"audio/wav"),
            (b"accept-ranges", b"bytes"),
            (b"content-length", str(end - start).encode()),
            (b"last-modified", formatdate(self.clip.mtime, usegmt=True).encode()),
        ]
        if self.span is not None:
            out.append((b"content-range", f"bytes {start}-{end - 1}/{self.clip.size}".encode()))
        return out

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        clip = self.clip
        try:
            start, end = self.span or (0, clip.size)
            await send(
                {
                    "type": "http.response.start",
                    "status": self.status_code,
                    "headers": self._headers(start, end),
                }
            )
            pos = start
            while not self.head and pos < end:
                data = await anyio.to_thread.run_sync(os.pread, clip.fd, min(CHUNK, end - pos), pos)
                if not data:  # the file shrank while it was sent: end the connection, say why
                    LOG.warning(
                        "clip %s: its audio file shrank to %d bytes while being sent; "
                        "connection closed",
                        clip.clip_id,
                        pos,
                    )
                    return
                pos += len(data)
                await send({"type": "http.response.body", "body": data, "more_body": pos < end})
            if self.head or start == end:
                await send({"type": "http.response.body", "body": b"", "more_body": False})
        finally:
            clip.close()
