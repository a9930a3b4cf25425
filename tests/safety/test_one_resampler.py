"""Every model input is resampled by one resampler, faster-whisper's ``decode_audio``.

The bug class: two models hearing the same clip through different
resamplers (Whisper through scipy's ``resample_poly``, ``hf-audio:``
through soxr), and ``dnia transcribe`` hearing other samples than
faster-whisper does on the file.  Each path that brings a clip to a model's
rate must give ``decode_audio(path)``'s samples, at rates and sample formats
the real clips do not have, and every words/transcripts cache key names the
resampler so a table computed with another one is recomputed.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dnia.align.signal import align_input, to_model_rate
from dnia.audio.resample import RESAMPLER, resample
from dnia.eval.scorers.audio_clip import hear
from dnia.prompting.item import PromptItem

decode_audio = pytest.importorskip("faster_whisper.audio").decode_audio


@pytest.mark.parametrize(
    ("rate", "subtype", "target"),
    [(44_100, "FLOAT", 16_000), (22_050, "PCM_16", 16_000), (32_000, "PCM_24", 24_000)],
)
def test_every_model_input_is_decode_audios_samples(
    tmp_path: Path, rate: int, subtype: str, target: int
) -> None:
    rng = np.random.default_rng(rate)
    t = np.arange(int(rate * 2.3)) / rate
    x = 0.4 * np.sin(2 * np.pi * 300 * t) + 0.05 * rng.standard_normal(t.size)
    path = tmp_path / "clip.wav"
    sf.write(path, x, rate, subtype=subtype)
    samples, _ = sf.read(path, dtype="float32")
    want = decode_audio(str(path), sampling_rate=target)
    assert np.array_equal(resample(samples, rate, target), want)
    assert np.array_equal(to_model_rate(samples, rate, target), want)  # every aligner
    assert np.array_equal(align_input(samples, rate, "a b", target)[0], want)
    heard = hear(PromptItem("X", "audio", "p", audio=str(path)), "hf-audio:x", rate=target)
    assert heard.sample_rate == target and np.array_equal(heard.samples, want)  # the scorers


def test_a_clip_at_the_model_rate_is_not_resampled() -> None:
    x = np.linspace(-0.5, 0.5, 1601, dtype=np.float32)
    assert np.array_equal(resample(x, 16_000, 16_000), x)


def test_every_cache_key_names_the_resampler() -> None:
    from dnia.align.registry import ALIGNER_TABLE
    from dnia.cues.pipeline import align_request

    for name in ALIGNER_TABLE:
        try:
            ALIGNER_TABLE[name].load()
        except ImportError:
            continue
        assert align_request(name)["resampler"] == RESAMPLER, name
