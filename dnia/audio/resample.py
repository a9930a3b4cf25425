"""The one resampler of every model input: faster-whisper's ``decode_audio``, on samples.

Whisper (``dnia transcribe``, the faster-whisper, whisper-words and whisperx
aligners), wav2vec2, pocketsphinx and the ``hf-audio:`` / ``openai-audio:``
scorers all hear a clip through :func:`resample`, so a clip is the same
samples to every model.  It is what :func:`faster_whisper.audio.decode_audio`
does after decoding: FFmpeg's libswresample (through PyAV) to 16-bit mono at
the model's rate, then ``/ 32768``.  Fed the samples soundfile decodes, it
gives exactly ``decode_audio(path)``'s samples (tests/transcribe), so
``dnia transcribe`` hears what ``WhisperModel.transcribe(path)`` hears.

Why this one (``scripts/resamplers.py`` on the three real early clips,
Whisper tiny.en with the paper's prompt, beam 5): pooled WER 0.119 in int8
and in float32, equal to scipy's ``resample_poly`` (dnia's resampler before),
against 0.178 (int8) and 0.127 (float32) with soxr ``HQ``, under which tiny.en
adds a sentence nobody said to LU_001 in int8.

Samples already at the model's rate are returned as they are (no
resampling, so a float file at 16 kHz is not rounded to 16 bits as
``decode_audio`` would).  Memory: the 16-bit result and its float32 copy;
no float64 copy of a clip.  :data:`RESAMPLER` names it in the provenance of
every table whose values depend on the resampled samples, so a table
computed with another resampler is recomputed.
"""

from __future__ import annotations

from typing import Any

import numpy as np

#: The resampler as the provenance of the transcripts and words tables records it.
RESAMPLER = "libswresample s16 (faster-whisper decode_audio)"

#: Input frames handed to libswresample at a time (decode_audio's group size).
FRAME = 500_000


def resample(samples: Any, source_rate: int, rate: int) -> np.ndarray:
    """float32 mono ``samples`` from ``source_rate`` to ``rate`` Hz, float32, shape (frames,).

    Equal to ``faster_whisper.audio.decode_audio(path, sampling_rate=rate)``
    for a file whose decoded samples are ``samples`` (module docstring);
    the result is on the 16-bit grid (multiples of 1/32768), clipped to [-1, 1).
    """
    x = np.ascontiguousarray(samples, dtype=np.float32)
    if int(source_rate) == int(rate) or x.size == 0:
        return x
    import av  # deferred: PyAV (FFmpeg), faster-whisper's decoder

    resampler = av.audio.resampler.AudioResampler(format="s16", layout="mono", rate=int(rate))
    parts: list[np.ndarray] = []
    for i in range(0, len(x), FRAME):
        frame = av.AudioFrame.from_ndarray(x[None, i : i + FRAME], format="flt", layout="mono")
        frame.sample_rate = int(source_rate)
        parts.extend(f.to_ndarray().reshape(-1) for f in resampler.resample(frame))
    parts.extend(f.to_ndarray().reshape(-1) for f in resampler.resample(None))
    del resampler
    y = np.empty(sum(len(p) for p in parts), dtype=np.float32)
    start = 0
    for p in parts:
        y[start : start + len(p)] = p
        start += len(p)
    y /= 32768.0
    return y
