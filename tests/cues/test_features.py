"""Per-second loudness (mean frame RMS) and pitch (Praat) on signals with known values."""

from __future__ import annotations

import numpy as np
import pytest

from dnia.cues import FeatureSettings, measure
from dnia.cues.features import per_second_loudness, per_second_pitch, pitch_track
from dnia.errors import DniaError
from tests.cues.signals import SR, voiced


def test_loudness_of_a_sine_is_its_rms_per_whole_second():
    sr = 16000
    t = np.arange(int(5.5 * sr)) / sr
    amp = np.where(t < 2, 0.4, 0.1)
    x = (amp * np.sin(2 * np.pi * 220 * t)).astype(np.float32)
    loud = per_second_loudness(x, sr)
    assert loud.shape == (5,)  # whole seconds only
    assert loud[:2] == pytest.approx([0.4 / np.sqrt(2)] * 2, rel=2e-3)
    assert loud[3:] == pytest.approx([0.1 / np.sqrt(2)] * 2, rel=2e-3)
    # Second [2, 3] is all quiet too, save the frame straddling 2.0 s (centre 2.0075 s).
    assert 0.1 / np.sqrt(2) < loud[2] < 0.11 / np.sqrt(2)
    assert per_second_loudness(np.zeros(sr * 3, np.float32), sr) == pytest.approx([0, 0, 0])
    assert per_second_loudness(np.zeros(100, np.float32), sr).shape == (0,)


def test_praat_pitch_of_a_harmonic_tone():
    x = voiced(6.0, f0=200.0)
    s = measure(x, SR)
    assert s.t.tolist() == [1, 2, 3, 4, 5, 6]
    assert s.duration_s == 6.0
    assert np.nanmax(np.abs(s.pitch_hz - 200.0)) < 2.0


@pytest.mark.parametrize("sr", [16000, 44100, 48000])
def test_pitch_does_not_depend_on_the_files_rate(sr):
    x = voiced(5.0, sr=sr, f0=160.0, f0_spans=((2.0, 4.0, 320.0),))
    s = measure(x, sr)
    assert s.pitch_hz[[0, 4]] == pytest.approx([160.0, 160.0], abs=2.0)
    assert s.pitch_hz[[2, 3]] == pytest.approx([320.0, 320.0], abs=3.0)


def test_silent_seconds_have_no_pitch():
    x = voiced(6.0, f0=180.0)
    x[SR * 1 : SR * 3] = 0.0  # seconds 2 and 3 silent
    s = measure(x, SR)
    assert np.isnan(s.pitch_hz[1]) and np.isnan(s.pitch_hz[2])
    assert np.isfinite(s.pitch_hz[[0, 3, 4, 5]]).all()
    assert s.loudness[1] < 0.01 < 0.1 < s.loudness[0]


def test_per_second_pitch_counts_voiced_frames():
    times = np.arange(0.005, 3.0, 0.01)
    f0 = np.full(times.size, np.nan)
    f0[(times > 0.2) & (times < 0.26)] = 100.0  # 6 frames in second 1
    f0[(times > 1.2) & (times < 1.24)] = 100.0  # 4 frames in second 2
    f0[(times > 2.0)] = 250.0
    out = per_second_pitch(times, f0, 3, time_step_s=0.01, min_voiced_s=0.05)
    assert out[0] == 100.0 and np.isnan(out[1]) and out[2] == 250.0


def test_bad_input():
    with pytest.raises(ValueError, match="mono"):
        measure(np.zeros((2, 16000), np.float32), SR)
    with pytest.raises(ValueError, match="sample_rate"):
        measure(np.zeros(16000, np.float32), 0)
    bad = np.zeros(16000, np.float32)
    bad[10] = np.nan
    with pytest.raises(DniaError, match="NaN"):
        measure(bad, SR)
    with pytest.raises(ValueError, match="ceiling"):
        FeatureSettings(pitch_floor_hz=300, pitch_ceiling_hz=200)
    t, f = pitch_track(np.zeros(100, np.float32), SR)
    assert t.size == f.size == 0
