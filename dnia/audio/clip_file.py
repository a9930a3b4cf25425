"""A clip's audio file before it is decoded: a regular file, and not too long.

``dnia transcribe``, ``dnia decide`` and ``dnia ingest --recordings`` read
recordings someone gives them.  Two things are refused before a sample is
decoded, each with one line naming the file:

* a path that is not a regular file (a FIFO would hang the command, a
  device be read forever): it is opened without blocking (``O_NONBLOCK``)
  and checked on the descriptor (``fstat``), so nothing can be swapped in
  between;
* a clip longer than ``--max-duration-s`` (:data:`DEFAULT_MAX_DURATION_S`),
  from its header's frame count and rate (libsndfile reads the header only),
  since decoding a 2-hour recording takes gigabytes.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path
from typing import IO

from dnia.errors import DniaError
from dnia.fsutil import kind_of

#: The longest clip the commands decode unless ``--max-duration-s`` says otherwise, seconds
#: (10 minutes: the release's clips last seconds; a 10-minute 48 kHz stereo clip decodes to
#: about 230 MB of float32).
DEFAULT_MAX_DURATION_S = 600.0

_FLAGS = os.O_RDONLY | getattr(os, "O_NONBLOCK", 0) | getattr(os, "O_CLOEXEC", 0)


class ClipRefused(DniaError):
    """A clip that is not a regular file, or is longer than the limit (exit 2)."""


def open_clip(path: str | os.PathLike) -> IO[bytes]:
    """``path`` opened for reading, refusing anything but a regular file without blocking on it.

    Raises
    ------
    ClipRefused
        A FIFO, device, socket or folder, named.
    OSError
        The file cannot be opened (missing, no permission).
    """
    try:
        fd = os.open(path, _FLAGS)
    except IsADirectoryError:
        raise ClipRefused(f"{path}: is a folder; expected an audio file") from None
    except OSError as exc:
        if exc.errno == errno.ENXIO:  # a socket
            raise ClipRefused(f"{path}: is a socket; expected an audio file") from None
        raise
    try:
        mode = os.fstat(fd).st_mode
        if not stat.S_ISREG(mode):
            raise ClipRefused(f"{path}: is {kind_of(mode)}; expected an audio file")
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def clock(seconds: float) -> str:
    """``seconds`` as ``1 h 02 min 05 s`` / ``11 min 00 s`` / ``42.0 s``."""
    whole = int(seconds)
    h, rest = divmod(whole, 3600)
    m, s = divmod(rest, 60)
    if h:
        return f"{h} h {m:02d} min {s:02d} s"
    if m:
        return f"{m} min {s:02d} s"
    return f"{seconds:.1f} s"


def check_duration(name: str | os.PathLike, frames: int, rate: int, max_s: float | None) -> None:
    """Refuse a clip of ``frames`` frames at ``rate`` Hz longer than ``max_s`` seconds (None: no limit).

    Raises
    ------
    ClipRefused
        Naming ``name``, its duration and the limit.
    """
    if max_s is None or rate <= 0:
        return
    seconds = frames / rate
    if seconds > max_s:
        raise ClipRefused(
            f"{name}: the clip lasts {seconds:.1f} s ({clock(seconds)}), over the limit of "
            f"{max_s:g} s (--max-duration-s); cut it into shorter clips or raise the limit"
        )


def header_frames(fh: IO[bytes]) -> tuple[int, int] | None:
    """``(frames, rate)`` from the header of the audio in ``fh`` (then rewound), or None.

    None where libsndfile cannot read the header: the decoder reports that
    later, naming the file.
    """
    import soundfile as sf  # deferred: libsndfile

    pos = fh.tell()
    try:
        info = sf.info(fh)
    except (sf.LibsndfileError, RuntimeError, ValueError, TypeError, OSError):
        return None
    finally:
        fh.seek(pos)
    return int(info.frames), int(info.samplerate)


def check_clip(path: str | os.PathLike, max_s: float | None) -> None:
    """Refuse ``path`` unless it is a regular file no longer than ``max_s`` seconds.

    Raises
    ------
    ClipRefused
        Not a regular file, or longer than ``max_s`` (module docstring).
    OSError
        It cannot be opened.
    """
    with open_clip(path) as fh:
        found = header_frames(fh) if max_s is not None else None
    if found is not None:
        check_duration(Path(path), *found, max_s)
