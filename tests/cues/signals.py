"""Synthetic voiced signals with loudness steps and pitch jumps at known seconds."""

from __future__ import annotations

import numpy as np

SR = 16000


def voiced(
    seconds: float,
    *,
    sr: int = SR,
    f0: float = 140.0,
    f0_spans: tuple[tuple[float, float, float], ...] = (),
    gain_spans: tuple[tuple[float, float, float], ...] = (),
    peak: float = 0.5,
    seed: int = 0,
) -> np.ndarray:
    """A harmonic (5 partials), syllable-modulated voiced signal, float32 mono.

    ``f0_spans``: (start_s, end_s, f0_hz) where the fundamental differs;
    ``gain_spans``: (start_s, end_s, gain) multiplying the amplitude there.
    """
    rng = np.random.default_rng(seed)
    t = np.arange(round(seconds * sr)) / sr
    f = np.full(t.size, float(f0))
    for a, b, hz in f0_spans:
        f[(t >= a) & (t < b)] = hz
    phase = 2 * np.pi * np.cumsum(f) / sr
    x = sum(np.sin(k * phase) / k for k in range(1, 6))
    env = 0.7 + 0.3 * np.sin(2 * np.pi * 4.0 * t) ** 2
    g = np.ones(t.size)
    for a, b, gain in gain_spans:
        g[(t >= a) & (t < b)] = gain
    x = x * env * g
    x = x / np.max(np.abs(x)) * peak
    x = x + 1e-4 * rng.standard_normal(t.size)
    return x.astype(np.float32)
