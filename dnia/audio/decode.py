"""Decode a clip's audio to float32 with soundfile, never downmixing.

``datasets`` decodes ``Audio`` columns through torchcodec and FFmpeg
(docs/architecture.md).  DNIA keeps the column undecoded (``bytes`` and
``path``) and decodes here instead, which needs neither:
``ds.map(dnia.audio.decode)`` adds ``array`` (float32) and ``sampling_rate``
columns and leaves ``audio`` as it is.

:func:`load_mono` is how ``dnia precompute-cues`` and ``dnia plot`` read a
clip instead: averaged to mono (and saying so), with its checksum and what
is wrong with it (truncated, all-silent).
"""

from __future__ import annotations

import hashlib
import io
import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from dnia.audio.clip_file import check_duration, header_frames, open_clip
from dnia.audio.facts import SILENT_BELOW_DBFS, soundfile_reason, wav_damage
from dnia.audio.wav import pcm16_to_float32, pcm16_view
from dnia.errors import AudioError, DniaError


def decode_audio_value(value: Mapping[str, Any] | None) -> dict[str, Any] | None:
    """Decode one ``{"bytes", "path"}`` audio struct.

    Returns
    -------
    dict or None
        ``{"array": float32 ndarray, "sampling_rate": int, "path": str | None}``.
        ``array`` has shape (frames,) for mono and (channels, frames) for
        multi-channel files (the layout ``datasets`` uses); samples are in
        [-1, 1) full scale.  ``None`` when the audio is absent.

    Raises
    ------
    AudioError
        When the file cannot be read, is empty (0 bytes) or cannot be
        decoded; the message names the file and the reason.
    """
    if value is None:
        return None
    data = value.get("bytes")
    path = value.get("path")
    if not data and not path:
        return None
    if not data:
        try:
            data = Path(path).read_bytes()
        except OSError as exc:
            raise AudioError(f"{path}: cannot read audio ({exc.strerror or exc})") from None
        if not data:
            raise AudioError(f"{path}: the audio file is empty (0 bytes)")
    fast = pcm16_view(data)
    if fast is not None:  # the release's format: numpy instead of libsndfile, same samples
        view, sr = fast
        samples = pcm16_to_float32(view[:, 0] if view.shape[1] == 1 else view)
        array = samples if samples.ndim == 1 else np.ascontiguousarray(samples.T)
        return {"array": array, "sampling_rate": int(sr), "path": path}
    try:
        samples, sr = sf.read(io.BytesIO(data), dtype="float32")
    except (sf.LibsndfileError, RuntimeError, ValueError) as exc:
        reason = soundfile_reason(exc)
        raise AudioError(f"{path or '<bytes>'}: cannot decode audio ({reason})") from None
    # Mono comes back 1-D already; multi-channel as (frames, channels) -> (channels, frames).
    array = samples if samples.ndim == 1 else np.ascontiguousarray(samples.T)
    return {"array": array, "sampling_rate": int(sr), "path": path}


ARRAY_COLUMN = "array"
"""The column :func:`decode` writes the samples into."""
RATE_COLUMN = "sampling_rate"
"""The column :func:`decode` writes the sampling rate (Hz) into."""


def decode(example: Mapping[str, Any], column: str = "audio") -> dict[str, Any]:
    """Decode ``example``'s audio into new ``array`` and ``sampling_rate`` columns.

    Works on one row and on a batch alike, so it is the function to hand to
    ``datasets``::

        ds = ds.map(dnia.audio.decode)                       # one row at a time
        ds = ds.map(dnia.audio.decode, batched=True, num_proc=2)
        ds = ds.with_transform(dnia.audio.decode)            # decoded on access
        row = dnia.audio.decode(ds[0])                       # a single row

    The ``audio`` column is returned as it came (``{"bytes", "path"}``), so
    ``datasets`` never has to encode audio, which would need torchcodec and
    FFmpeg.  Decoding is soundfile's (see :func:`decode_audio_value`).

    Parameters
    ----------
    example:
        A row (``column`` holds one ``{"bytes", "path"}`` struct or ``None``)
        or a batch (``column`` holds a list of them), as ``map`` and
        ``with_transform`` pass it.
    column:
        The audio column to read.

    Returns
    -------
    dict
        ``example`` plus ``array`` (float32 samples in [-1, 1) full scale,
        shape (frames,) for mono, (channels, frames) otherwise; ``None`` for
        a clip without audio) and ``sampling_rate`` (Hz, int; ``None``
        without audio); in a batch each is a list with one entry per row.
        After ``map`` the arrays are stored as lists of float32; read them
        back as arrays with ``ds.with_format("numpy", columns=["array"])``.

    Raises
    ------
    AudioError
        When ``column`` is absent, or a clip cannot be read or decoded (the
        message names the file).
    """
    if column not in example:
        raise AudioError(
            f"no {column!r} column to decode (columns: {', '.join(map(str, example)) or 'none'})"
        )
    value = example[column]
    out = dict(example)
    if isinstance(value, list):  # a batch: map(batched=True) or with_transform
        decoded = [decode_audio_value(v) for v in value]
        out[ARRAY_COLUMN] = [d["array"] if d else None for d in decoded]
        out[RATE_COLUMN] = [d["sampling_rate"] if d else None for d in decoded]
    else:
        one = decode_audio_value(value)
        out[ARRAY_COLUMN] = one["array"] if one else None
        out[RATE_COLUMN] = one["sampling_rate"] if one else None
    return out


def decode_batch(batch: Mapping[str, list[Any]], column: str = "audio") -> dict[str, list[Any]]:
    """The batched form of :func:`decode` (which handles batches itself)."""
    return decode(batch, column)


@dataclass
class MonoAudio:
    """A clip as precompute-cues reads it (see :func:`load_mono`)."""

    samples: Any  # float32 ndarray, shape (frames,), full scale [-1, 1)
    sample_rate: int  # Hz
    sha256: str  # of the file's bytes
    notes: list[str]  # what was done to the audio (a downmix)
    warnings: list[str]  # what is wrong with it (truncated, all-silent), without the path


def load_mono(path: str | Path, *, max_duration_s: float | None = None) -> MonoAudio:
    """Read a clip: float32 mono samples, rate, checksum, notes and warnings.

    Multi-channel audio is averaged to mono and a note says so.  A truncated
    file (a WAV data chunk, or a header's frame count, promising more than
    the file holds) and an all-silent one (peak below
    :data:`~dnia.audio.facts.SILENT_BELOW_DBFS` dBFS) are read and get a
    warning.  Memory: the file's bytes, its float32 samples and (for
    several channels) the float32 mono mix; nothing in float64.

    Parameters
    ----------
    max_duration_s:
        Refuse a clip longer than this many seconds, from its header, before
        decoding it (None: no limit; the commands pass ``--max-duration-s``).

    Raises
    ------
    DniaError
        Naming the file: not a regular file (a FIFO, a device), longer than
        ``max_duration_s``, it cannot be read, is empty (0 bytes), cannot be
        decoded or holds no samples.
    """
    try:
        with open_clip(path) as fh:
            found = header_frames(fh) if max_duration_s is not None else None
            if found is not None:
                check_duration(path, *found, max_duration_s)
            data = fh.read()
    except OSError as exc:
        raise DniaError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not data:
        raise DniaError(f"{path} is empty (0 bytes); expected audio")
    sha = hashlib.sha256(data).hexdigest()
    try:
        with sf.SoundFile(io.BytesIO(data)) as f:
            declared = f.frames
            x = f.read(dtype="float32", always_2d=True)
            sr = f.samplerate
    except (sf.LibsndfileError, RuntimeError, ValueError) as exc:
        raise DniaError(f"{path}: cannot decode audio ({soundfile_reason(exc)})") from None
    notes: list[str] = []
    if x.shape[1] > 1:
        notes.append(f"{x.shape[1]} channels averaged to mono")
        mono = mix_to_mono(x)
    else:
        mono = x.reshape(-1)  # (frames, 1) -> (frames,): a view, no copy
    if mono.size == 0:
        raise DniaError(f"{path}: the audio has no samples")
    return MonoAudio(mono, int(sr), sha, notes, _audio_warnings(data, x, declared, sr))


#: Frames averaged at a time by :func:`mix_to_mono` (float64 only within a block).
MIX_BLOCK_FRAMES = 1 << 16


def mix_to_mono(x: np.ndarray) -> np.ndarray:
    """The mean of the channels of ``x`` (frames, channels), float32, shape (frames,).

    The same values as ``x.mean(axis=1, dtype=float64).astype(float32)``,
    computed :data:`MIX_BLOCK_FRAMES` frames at a time, so no float64 copy of
    a whole clip is made.
    """
    out = np.empty(x.shape[0], dtype=np.float32)
    for i in range(0, x.shape[0], MIX_BLOCK_FRAMES):
        block = x[i : i + MIX_BLOCK_FRAMES]
        out[i : i + len(block)] = block.mean(axis=1, dtype=np.float64)
    return out


def _audio_warnings(data: bytes, x: np.ndarray, declared: int, sr: int) -> list[str]:
    """What is wrong with decoded audio ``x`` (frames, channels) of file bytes ``data``.

    ``declared`` is the header's frame count, ``sr`` the rate in Hz.
    """
    warnings: list[str] = []
    present = f"the cues cover the {x.shape[0] / sr:.2f} s present"
    damage = wav_damage(data)
    if damage:
        warnings.append(f"{damage}; {present}")
    elif x.shape[0] < declared:
        warnings.append(
            f"truncated: the header declares {declared} frames but {x.shape[0]} decode; {present}"
        )
    peak = float(max(x.max(), -x.min())) if x.size else 0.0  # no |x| copy of the clip
    if peak == 0.0 or 20.0 * math.log10(peak) < SILENT_BELOW_DBFS:
        level = "all zero" if peak == 0.0 else f"peak {20.0 * math.log10(peak):.1f} dBFS"
        warnings.append(f"all-silent ({level}); its cues describe no speech")
    return warnings


def read_mono(path: str | Path) -> tuple[Any, int, str, list[str]]:
    """Read a clip: float32 mono samples, rate, sha256 of the file, notes.

    See :func:`load_mono` (which also returns the warnings).
    """
    a = load_mono(path)
    return a.samples, a.sample_rate, a.sha256, a.notes
