"""A clip's audio as an audio scorer hears it: mono, at the model's rate, within its window.

Both audio backends (``hf-audio:``, ``openai-audio:``) read an item's file
(:attr:`dnia.prompting.item.PromptItem.audio`) here: decoded to float32
mono (channels averaged), checked against the sha256 the run recorded (a
file replaced mid-run would be scored under the old file's hash), resampled
with soxr (its ``HQ`` quality: :func:`dnia.audio.resample.resample`, the
resampler of every model input) where the model wants another rate, and
refused, naming the clip, where it is longer than the model's audio window:
a clip is never cut short silently.  :func:`wav_bytes` encodes samples as
the 16-bit PCM WAV an ``input_audio`` part carries.
"""

from __future__ import annotations

import io
from dataclasses import dataclass
from typing import Any

import numpy as np
import soundfile as sf

from dnia.audio.decode import load_mono
from dnia.audio.resample import resample
from dnia.errors import DniaError
from dnia.prompting.item import PromptItem


@dataclass(frozen=True)
class HeardClip:
    """An item's audio as the model hears it.

    Attributes
    ----------
    samples:
        float32 mono samples in [-1, 1).
    sample_rate:
        Their rate, Hz.
    """

    samples: Any
    sample_rate: int


def hear(
    item: PromptItem, spec: str, *, rate: int | None = None, window_s: float | None = None
) -> HeardClip:
    """The audio of ``item``, at ``rate`` Hz (default the file's own), at most ``window_s`` long.

    Raises
    ------
    DniaError
        Naming the clip: the item has no audio, the file cannot be decoded,
        its bytes changed since the run hashed them, or it is longer than
        ``window_s`` seconds.
    """
    if not item.audio:
        raise DniaError(f"{spec}: {item.clip_id} ({item.mode}) has no audio to hear")
    clip = load_mono(item.audio)
    if item.audio_sha256 and clip.sha256 != item.audio_sha256:
        raise DniaError(
            f"{item.audio}: the file changed while the run was scoring clip {item.clip_id} "
            "(its sha256 differs from the one the run recorded); run again"
        )
    seconds = len(clip.samples) / clip.sample_rate
    if window_s is not None and seconds > window_s + 1e-9:
        raise DniaError(
            f"{spec}: clip {item.clip_id} ({item.audio}) is {seconds:.2f} s long, longer than "
            f"the model's audio window of {window_s:g} s; it is never cut short: trim the clip "
            "or use a model with a longer window"
        )
    target = rate or clip.sample_rate
    return HeardClip(resample(clip.samples, clip.sample_rate, target), target)


def wav_bytes(samples: Any, rate: int) -> bytes:
    """``samples`` (float32 mono in [-1, 1)) as a 16-bit PCM WAV file's bytes."""
    buf = io.BytesIO()
    sf.write(buf, np.asarray(samples, dtype=np.float32), rate, format="WAV", subtype="PCM_16")
    return buf.getvalue()
