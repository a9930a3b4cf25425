"""How precompute-cues reads a clip: checksum of the bytes, explicit (reported) downmix."""

from __future__ import annotations

import hashlib

import numpy as np
import pytest

from dnia.audio.decode import read_mono
from dnia.errors import DniaError
from tests.synth import write_audio


def test_mono_is_read_as_is(tmp_path):
    x = (0.25 * np.sin(np.linspace(0, 200, 16000))).astype(np.float32)
    p = write_audio(tmp_path / "a.wav", x, 16000)
    y, sr, sha, notes = read_mono(p)
    assert sr == 16000 and y.dtype == np.float32 and y.shape == (16000,)
    assert np.allclose(y, x, atol=1 / 32768)
    assert sha == hashlib.sha256(p.read_bytes()).hexdigest()
    assert notes == []


def test_stereo_is_averaged_and_says_so(tmp_path):
    left = np.full(8000, 0.5, np.float32)
    right = np.full(8000, -0.25, np.float32)
    p = write_audio(tmp_path / "s.wav", np.stack([left, right], axis=1), 8000)
    y, sr, _, notes = read_mono(p)
    assert sr == 8000 and y.shape == (8000,) and np.allclose(y, 0.125, atol=1e-4)
    assert notes == ["2 channels averaged to mono"]


def test_unreadable_and_empty(tmp_path):
    bad = tmp_path / "bad.wav"
    bad.write_bytes(b"RIFF....WAVEnope")
    with pytest.raises(DniaError, match=r"bad\.wav: cannot decode audio"):
        read_mono(bad)
    empty = write_audio(tmp_path / "e.wav", np.zeros(0, np.float32), 16000)
    with pytest.raises(DniaError, match="no samples"):
        read_mono(empty)
