"""The audio checks and resampling every aligner shares."""

from __future__ import annotations

import numpy as np
import pytest

from dnia.align.signal import check_audio, to_int16, to_model_rate
from dnia.errors import AudioError


def test_resampling_48k_keeps_frequency_and_length():
    sr = 48000
    t = np.arange(int(2.5 * sr)) / sr
    x = (0.5 * np.sin(2 * np.pi * 440.0 * t)).astype(np.float32)
    y = to_model_rate(x, sr)
    assert y.dtype == np.float32 and y.shape == (int(2.5 * 16000),)
    spectrum = np.abs(np.fft.rfft(y))
    peak_hz = np.argmax(spectrum) * 16000 / len(y)
    assert peak_hz == pytest.approx(440.0, abs=1.0)
    assert np.max(np.abs(y[1000:-1000])) == pytest.approx(0.5, rel=0.01)


def test_audio_at_the_model_rate_is_passed_through():
    x = np.linspace(-0.5, 0.5, 1600, dtype=np.float32)
    assert np.array_equal(to_model_rate(x, 16000), x)


@pytest.mark.parametrize(
    ("audio", "sr", "message"),
    [
        (np.zeros((2, 100), np.float32), 16000, "mono"),
        (np.zeros(0, np.float32), 16000, "empty"),
        (np.array([0.0, np.nan], np.float32), 16000, "NaN"),
        (np.zeros(10, np.int16), 16000, "floating"),
        (np.zeros(10, np.float32), 0, "positive"),
        (np.zeros(10, np.float32), 16000.0, "integer"),
    ],
)
def test_bad_audio_is_refused_with_a_reason(audio, sr, message):
    with pytest.raises(AudioError, match=message):
        check_audio(audio, sr)


def test_int16_conversion_clips_at_full_scale():
    assert to_int16(np.array([0.0, 0.5, 1.0, -1.0, -2.0], np.float32)).tolist() == [
        0,
        16384,
        32767,
        -32768,
        -32768,
    ]
