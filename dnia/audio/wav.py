"""A fast path for the release's own format: little-endian RIFF/WAVE, 16-bit PCM.

libsndfile (through soundfile) decodes every format, but for plain 16-bit PCM
WAV (the release's format) reading the bytes and viewing the data chunk with
numpy is several times faster and gives the same samples (soundfile scales
int16 to float by 1/32768, as :func:`pcm16_to_float32` does, exactly).
Anything else (other subtypes, RF64, big-endian RIFX, damaged chunks) returns
``None`` here and the caller falls back to soundfile.
"""

from __future__ import annotations

import struct
from collections.abc import Iterator

import numpy as np

_PCM = 1
_EXTENSIBLE = 0xFFFE
#: The KSDATAFORMAT_SUBTYPE_PCM GUID of WAVE_FORMAT_EXTENSIBLE, as stored.
_PCM_GUID = bytes.fromhex("0100000000001000800000aa00389b71")


def iter_chunks(data: bytes) -> Iterator[tuple[bytes, int, int]]:
    """Yield ``(chunk id, payload offset, declared size)`` of a RIFF/WAVE file's chunks.

    Stops at the first chunk whose header does not fit in ``data``; the
    declared size may exceed what ``data`` holds (a truncated file).
    """
    pos = 12
    while pos + 8 <= len(data):
        cid = data[pos : pos + 4]
        (size,) = struct.unpack_from("<I", data, pos + 4)
        yield cid, pos + 8, size
        pos += 8 + size + (size & 1)


def pcm16_view(data: bytes) -> tuple[np.ndarray, int] | None:
    """The samples of a 16-bit PCM WAV as an int16 view of ``data``, shape (frames, channels).

    Returns ``(samples, sample_rate)``, or ``None`` when ``data`` is not a
    complete little-endian 16-bit PCM RIFF/WAVE file (the caller then uses
    soundfile, which also reports what is wrong).
    """
    if len(data) < 44 or data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        return None
    fmt = None
    for cid, off, size in iter_chunks(data):
        if cid == b"fmt ":
            if size < 16 or off + size > len(data):
                return None
            tag, channels, rate, _, align, bits = struct.unpack_from("<HHIIHH", data, off)
            if tag == _EXTENSIBLE:
                if size < 40 or data[off + 24 : off + 40] != _PCM_GUID:
                    return None
            elif tag != _PCM:
                return None
            if bits != 16 or channels < 1 or rate < 1 or align != 2 * channels:
                return None
            fmt = (channels, rate)
        elif cid == b"data":
            if fmt is None or off + size > len(data) or size % (2 * fmt[0]):
                return None
            channels, rate = fmt
            samples = np.frombuffer(data, dtype="<i2", count=size // 2, offset=off)
            return samples.reshape(-1, channels), rate
    return None


def pcm16_to_float32(samples: np.ndarray) -> np.ndarray:
    """int16 samples to float32 in [-1, 1), scaled by 1/32768 exactly as soundfile does."""
    out = samples.astype(np.float32)
    out *= np.float32(1.0 / 32768.0)
    return out
