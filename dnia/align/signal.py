"""The audio an aligner is given: checked, and resampled to what its model needs.

Every backend takes float32 mono samples at any rate (``Aligner.align``) and
resamples internally: Whisper and wav2vec2 models need 16 kHz float32,
pocketsphinx 16 kHz int16.  Resampling is dnia's one resampler of every
model input, soxr at its ``HQ`` quality (:func:`dnia.audio.resample.resample`,
no float64 copy of a whole clip).
"""

from __future__ import annotations

import numpy as np

from dnia.align.base import release_words
from dnia.audio.resample import RESAMPLER, resample
from dnia.errors import AudioError, DniaError

#: The sample rate every bundled model expects, Hz.
MODEL_RATE = 16_000
#: The cache rule of every backend whose input goes through :func:`to_model_rate`: words
#: computed from samples another resampler made are aligned again.
INPUT_RULES: dict[str, str] = {"resampler": RESAMPLER}


def check_audio(audio: np.ndarray, sample_rate: int) -> np.ndarray:
    """Validate one clip's samples and return them as a float32 1-D array.

    Parameters
    ----------
    audio:
        Samples in [-1, 1), shape (frames,).  A multi-channel array is refused
        rather than downmixed silently (docs/architecture.md): pass one channel.
    sample_rate:
        Hz, a positive integer.

    Raises
    ------
    AudioError
        Not 1-D, empty, non-finite samples, or a non-positive rate.
    """
    if isinstance(sample_rate, bool) or not isinstance(sample_rate, int | np.integer):
        raise AudioError(f"sample_rate must be an integer number of Hz, got {sample_rate!r}")
    if sample_rate <= 0:
        raise AudioError(f"sample_rate must be positive, got {sample_rate}")
    x = np.asarray(audio)
    if x.ndim != 1:
        raise AudioError(
            f"audio must be mono with shape (frames,), got shape {x.shape}; "
            "select or mix the channel you want explicitly"
        )
    if x.size == 0:
        raise AudioError("audio is empty (0 frames)")
    if not np.issubdtype(x.dtype, np.floating):
        raise AudioError(f"audio must be floating point samples in [-1, 1), got dtype {x.dtype}")
    x = x.astype(np.float32, copy=False)
    if not np.all(np.isfinite(x)):
        raise AudioError("audio holds NaN or infinite samples")
    return x


def to_model_rate(audio: np.ndarray, sample_rate: int, rate: int = MODEL_RATE) -> np.ndarray:
    """Checked samples resampled to ``rate`` Hz (:func:`dnia.audio.resample.resample`),
    float32, shape (about frames * rate / sample_rate,)."""
    return resample(check_audio(audio, sample_rate), int(sample_rate), rate)


def to_int16(audio: np.ndarray) -> np.ndarray:
    """float32 samples in [-1, 1) as int16 PCM (clipped at full scale), shape unchanged."""
    return np.clip(np.round(audio * 32768.0), -32768, 32767).astype(np.int16)


def duration_s(audio: np.ndarray, sample_rate: int) -> float:
    """Length of ``audio`` in seconds."""
    return float(len(audio)) / float(sample_rate)


def align_input(
    audio: np.ndarray, sample_rate: int, text: str, rate: int = MODEL_RATE
) -> tuple[np.ndarray, float, list[str]]:
    """What ``Aligner.align`` works on: the samples at ``rate`` Hz, their seconds, the words.

    Raises
    ------
    DniaError
        ``text`` is not a string.
    AudioError
        See :func:`check_audio`.
    """
    if not isinstance(text, str):
        raise DniaError(f"text must be a string, got {type(text).__name__}")
    x = to_model_rate(audio, sample_rate, rate)
    return x, duration_s(x, rate), release_words(text)
