"""Decode a clip's audio to float32 with soundfile, never downmixing.

``datasets`` decodes ``Audio`` columns through torchcodec and FFmpeg
(docs/architecture.md).  DNIA keeps the column undecoded (``bytes`` and
``path``) and decodes here instead, which needs neither.
"""

from __future__ import annotations

import io
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from dnia.audio.facts import soundfile_reason
from dnia.audio.wav import pcm16_to_float32, pcm16_view
from dnia.errors import AudioError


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


def decode(example: Mapping[str, Any], column: str = "audio") -> dict[str, Any]:
    """Return ``example`` with its audio column decoded (see :func:`decode_audio_value`).

    Use on one row (``decode(ds[0])``) or as a batched ``with_transform``
    via :func:`decode_batch`.
    """
    out = dict(example)
    out[column] = decode_audio_value(example.get(column))
    return out


def decode_batch(batch: Mapping[str, list[Any]], column: str = "audio") -> dict[str, list[Any]]:
    """Batched form for ``Dataset.with_transform(decode_batch)``."""
    out = dict(batch)
    if column in batch:
        out[column] = [decode_audio_value(v) for v in batch[column]]
    return out
