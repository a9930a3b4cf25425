"""Write new samples into a file of the same format, changing nothing else.

For a little-endian RIFF/WAVE file (PCM 16/24/32-bit or IEEE float) the new
samples replace the bytes of the ``data`` chunk and every other byte of the
file (headers, ``LIST``/``bext``/``cue`` chunks, padding) is kept as it was.
Any other format (FLAC, AIFF, big-endian WAV, ...) is re-encoded by
libsndfile with the same format, subtype, endianness, sample rate, channels
and text metadata.

A float WAV written by libsndfile carries a ``PEAK`` chunk (the peak value
and position of each channel); when samples are replaced it is rewritten to
describe the new samples, so no stale level is left in the header.
"""

from __future__ import annotations

import io
import struct
from dataclasses import dataclass

import numpy as np
import soundfile as sf

from dnia.audio.facts import full_scale

# WAVE format tags and the sub-format GUID tail of WAVE_FORMAT_EXTENSIBLE.
_WAVE_PCM = 1
_WAVE_FLOAT = 3
_WAVE_EXTENSIBLE = 0xFFFE
_GUID_TAIL = b"\x00\x00\x00\x00\x10\x00\x80\x00\x00\xaa\x00\x38\x9b\x71"

# (format tag, bits per sample) of each subtype the data chunk can hold directly.
_WAV_SUBTYPE = {
    "PCM_16": (_WAVE_PCM, 16),
    "PCM_24": (_WAVE_PCM, 24),
    "PCM_32": (_WAVE_PCM, 32),
    "FLOAT": (_WAVE_FLOAT, 32),
    "DOUBLE": (_WAVE_FLOAT, 64),
}


@dataclass(frozen=True)
class WavData:
    """Where the samples of a RIFF/WAVE file lie.

    Attributes
    ----------
    offset, size:
        Byte offset of the ``data`` chunk's payload and its declared size.
    format_tag:
        1 (PCM) or 3 (IEEE float), the extensible sub-format resolved.
    channels, bits, block_align:
        From the ``fmt `` chunk; ``block_align`` is bytes per frame.
    peak_offset:
        Byte offset of a ``PEAK`` chunk's payload (version, timestamp, then
        value and position per channel), or ``None`` when there is none.
    """

    offset: int
    size: int
    format_tag: int
    channels: int
    bits: int
    block_align: int
    peak_offset: int | None = None


def locate_wav_data(data: bytes) -> WavData | None:
    """Find the ``fmt `` and ``data`` chunks of a little-endian WAV file, or ``None``.

    ``None`` for anything else (RIFX, RF64, no ``fmt `` before ``data``, a
    data chunk running past the end of the file or of unknown size).
    """
    if len(data) < 12 or data[:4] != b"RIFF" or data[8:12] != b"WAVE":
        return None
    pos = 12
    fmt: tuple[int, int, int, int] | None = None
    found: WavData | None = None
    peak: tuple[int, int] | None = None
    while pos + 8 <= len(data):
        cid = data[pos : pos + 4]
        (size,) = struct.unpack_from("<I", data, pos + 4)
        body = pos + 8
        if cid == b"fmt ":
            if size < 16 or body + size > len(data):
                return None
            tag, channels, _rate, _bytes_per_s, block_align, bits = struct.unpack_from(
                "<HHIIHH", data, body
            )
            if tag == _WAVE_EXTENSIBLE:
                if size < 40 or data[body + 26 : body + 40] != _GUID_TAIL:
                    return None
                (tag,) = struct.unpack_from("<H", data, body + 24)
            fmt = (tag, channels, bits, block_align)
        elif cid == b"PEAK":
            peak = (body, size)
        elif cid == b"data" and found is None:
            if fmt is None or size == 0xFFFFFFFF or body + size > len(data):
                return None
            tag, channels, bits, block_align = fmt
            found = WavData(body, size, tag, channels, bits, block_align)
        pos = body + size + (size & 1)
    if found is None:
        return None
    if peak is not None:
        body, size = peak
        if size != 8 + 8 * found.channels or body + size > len(data):
            return None  # a PEAK chunk we cannot rewrite: re-encode instead
        found = WavData(**{**found.__dict__, "peak_offset": body})
    return found


def _wav_payload(samples: np.ndarray, subtype: str) -> bytes:
    """Samples (frames, channels) in native type as interleaved little-endian bytes."""
    if subtype == "PCM_16":
        return samples.astype("<i2", copy=False).tobytes()
    if subtype == "PCM_24":
        units = np.right_shift(samples, 8).astype("<i4")
        return units.view(np.uint8).reshape(-1, 4)[:, :3].tobytes()
    if subtype == "PCM_32":
        return samples.astype("<i4", copy=False).tobytes()
    if subtype == "FLOAT":
        return samples.astype("<f4", copy=False).tobytes()
    if subtype == "DOUBLE":
        return samples.astype("<f8", copy=False).tobytes()
    raise ValueError(f"no WAV payload for subtype {subtype}")


def splice_wav(data: bytes, samples: np.ndarray, subtype: str) -> bytes | None:
    """``data`` (a WAV file) with its samples replaced by ``samples``, or ``None``.

    ``None`` when the file is not a WAV whose data chunk holds exactly
    ``samples.shape[0]`` frames of ``subtype`` (then re-encode instead).
    """
    layout = locate_wav_data(data)
    expected = _WAV_SUBTYPE.get(subtype)
    if layout is None or expected is None:
        return None
    frames, channels = samples.shape
    if (layout.format_tag, layout.bits) != expected or layout.channels != channels:
        return None
    if (
        layout.block_align != channels * layout.bits // 8
        or layout.size != frames * layout.block_align
    ):
        return None
    payload = _wav_payload(samples, subtype)
    out = data[: layout.offset] + payload + data[layout.offset + layout.size :]
    if layout.peak_offset is not None:
        out = _rewrite_peak(out, layout.peak_offset, samples, subtype)
    return out


def _rewrite_peak(data: bytes, offset: int, samples: np.ndarray, subtype: str) -> bytes:
    """``data`` with the PEAK chunk at ``offset`` describing ``samples`` (version and time kept)."""
    if samples.shape[0] == 0:
        return data
    magnitude = np.abs(samples.astype(np.float64))
    positions = np.argmax(magnitude, axis=0)
    entries = b"".join(
        struct.pack("<fI", float(magnitude[pos, ch]) / full_scale(subtype), int(pos))
        for ch, pos in enumerate(positions)
    )
    start = offset + 8  # after version and timestamp
    return data[:start] + entries + data[start + len(entries) :]


def reencode(data: bytes, samples: np.ndarray) -> bytes:
    """Encode ``samples`` with the format, subtype, endianness, rate and metadata of ``data``."""
    with sf.SoundFile(io.BytesIO(data)) as src:
        fmt, subtype, endian = src.format, src.subtype, src.endian
        rate, channels = src.samplerate, src.channels
        metadata = {k: v for k, v in src.copy_metadata().items() if v}
    buf = io.BytesIO()
    with sf.SoundFile(
        buf,
        "w",
        samplerate=rate,
        channels=channels,
        subtype=subtype,
        endian=endian,
        format=fmt,
    ) as dst:
        for key, value in metadata.items():
            setattr(dst, key, value)
        dst.write(samples)
    return buf.getvalue()


def encode_like(data: bytes, samples: np.ndarray, subtype: str) -> bytes:
    """New file bytes: ``data`` with ``samples`` in place of its own (see the module docstring)."""
    spliced = splice_wav(data, samples, subtype)
    return spliced if spliced is not None else reencode(data, samples)
