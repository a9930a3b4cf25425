"""Per-second loudness and pitch: the two series Algorithm 1 compares.

The paper's Algorithm 1 needs, for each one-second segment ``[t_i, t_i+1]``
of a clip, its average loudness and its pitch.  The paper names neither
measure; the toolkit uses:

Loudness
    The mean frame RMS of the samples (linear amplitude, samples in
    [-1, 1) full scale): frames of :attr:`FeatureSettings.frame_s` (25 ms)
    every :attr:`FeatureSettings.hop_s` (10 ms), each frame counted in the
    second its centre falls in.  This is the linear scale the paper's
    threshold theta_l = 0.03 fits: speech peaking near full scale has frame
    RMS around 0.05-0.2, pauses below 0.01.
Pitch
    Praat's autocorrelation pitch tracker (praat-parselmouth,
    ``Sound.to_pitch_ac``, floor 75 Hz, ceiling 600 Hz, 10 ms step), which
    decides per frame whether it is voiced.  The second's pitch is the mean
    F0 of its voiced frames, in Hz.  A second with less than
    :attr:`FeatureSettings.min_voiced_s` (50 ms) of voiced frames has no
    pitch (``None``/NaN): a pause, or too little voicing to trust (Praat's
    few isolated voiced frames are often octave errors).  The audio is
    resampled to 16 kHz for the tracker (polyphase, deterministic), which
    doubles its speed and does not move F0 measurably.

Only whole seconds are measured: a clip of 19.7 s has 19 seconds, whose
``t`` (the end of the second, the time Algorithm 1 reports a change at) is
1, 2, ..., 19.  The partial last second lies in the last three seconds,
which Algorithm 1 ignores anyway.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from dnia.errors import DependencyError, DniaError

#: The name of the pitch tracker, as the provenance records it.
PITCH_TRACKER = "praat-parselmouth to_pitch_ac"


@dataclass(frozen=True)
class FeatureSettings:
    """How the per-second series are measured (all times in seconds).

    Attributes
    ----------
    frame_s, hop_s:
        RMS frame length and hop.
    pitch_floor_hz, pitch_ceiling_hz, pitch_time_step_s:
        Praat's pitch floor, ceiling and time step.
    pitch_rate_hz:
        Sample rate the tracker runs at (audio at a lower rate is not
        upsampled).
    min_voiced_s:
        Voiced time a second needs to have a pitch.
    """

    frame_s: float = 0.025
    hop_s: float = 0.010
    pitch_floor_hz: float = 75.0
    pitch_ceiling_hz: float = 600.0
    pitch_time_step_s: float = 0.010
    pitch_rate_hz: int = 16000
    min_voiced_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("frame_s", "hop_s", "pitch_floor_hz", "pitch_time_step_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, not {getattr(self, name)!r}")
        if not self.pitch_ceiling_hz > self.pitch_floor_hz:
            raise ValueError("pitch_ceiling_hz must be above pitch_floor_hz")
        if self.pitch_rate_hz < 2 * self.pitch_ceiling_hz:
            raise ValueError("pitch_rate_hz must be at least twice pitch_ceiling_hz")
        if self.min_voiced_s < 0:
            raise ValueError("min_voiced_s must be >= 0")

    def as_dict(self) -> dict:
        """The settings with the tracker's name, for provenance."""
        return {"pitch_tracker": PITCH_TRACKER, **asdict(self)}


@dataclass
class SecondSeries:
    """Per-second loudness and pitch of one clip.

    Attributes
    ----------
    t:
        End of each whole second, seconds, shape (n,): 1, 2, ..., n.
    loudness:
        Mean frame RMS per second (linear, 0..1), shape (n,).
    pitch_hz:
        Mean voiced F0 per second in Hz, NaN where the second has no pitch,
        shape (n,).
    duration_s:
        The clip's duration in seconds.
    """

    t: np.ndarray
    loudness: np.ndarray
    pitch_hz: np.ndarray
    duration_s: float


def _check_audio(samples: np.ndarray, sample_rate: int) -> np.ndarray:
    x = np.asarray(samples)
    if x.ndim != 1:
        raise ValueError(f"samples must be mono, shape (frames,), not {x.shape}")
    if not isinstance(sample_rate, (int, np.integer)) or sample_rate <= 0:
        raise ValueError(f"sample_rate must be a positive int (Hz), not {sample_rate!r}")
    if x.size and not np.isfinite(x).all():
        raise DniaError("the audio holds NaN or infinite samples")
    return x


def whole_seconds(n_samples: int, sample_rate: int) -> int:
    """How many whole seconds ``n_samples`` at ``sample_rate`` Hz hold."""
    return int(n_samples // sample_rate)


def per_second_loudness(
    samples: np.ndarray, sample_rate: int, *, frame_s: float = 0.025, hop_s: float = 0.010
) -> np.ndarray:
    """Mean frame RMS of each whole second.

    Parameters
    ----------
    samples:
        Mono samples in [-1, 1), shape (frames,).
    sample_rate:
        Hz.
    frame_s, hop_s:
        Frame length and hop in seconds.

    Returns
    -------
    ndarray
        float64, shape (whole seconds,).  A second without a complete frame
        (audio shorter than a frame) is 0.
    """
    x = _check_audio(samples, sample_rate)
    n_sec = whole_seconds(x.size, sample_rate)
    flen = max(1, round(frame_s * sample_rate))
    hop = max(1, round(hop_s * sample_rate))
    if n_sec == 0:
        return np.zeros(0)
    if x.size < flen:
        return np.zeros(n_sec)
    sq = np.empty(x.size + 1)
    sq[0] = 0.0
    np.cumsum(np.square(x, dtype=np.float64), out=sq[1:])
    starts = np.arange(0, x.size - flen + 1, hop)
    energy = (sq[starts + flen] - sq[starts]) / flen
    rms = np.sqrt(np.maximum(energy, 0.0))
    second = (starts + flen / 2) // sample_rate
    keep = second < n_sec
    second = second[keep].astype(np.int64)
    sums = np.bincount(second, weights=rms[keep], minlength=n_sec)
    counts = np.bincount(second, minlength=n_sec)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = np.where(counts > 0, sums / np.maximum(counts, 1), 0.0)
    return out


def _resample(x: np.ndarray, sample_rate: int, target: int) -> tuple[np.ndarray, int]:
    if sample_rate <= target:
        return np.asarray(x, dtype=np.float64), sample_rate
    from scipy.signal import resample_poly  # deferred: scipy

    g = math.gcd(int(sample_rate), int(target))
    y = resample_poly(np.asarray(x, dtype=np.float64), target // g, sample_rate // g)
    return y, target


def pitch_track(
    samples: np.ndarray, sample_rate: int, settings: FeatureSettings | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Praat's frame-wise F0 of a clip.

    Returns
    -------
    times, f0:
        Frame centres in seconds and F0 in Hz (NaN where unvoiced), float64,
        shape (frames,) each.
    """
    settings = settings or FeatureSettings()
    x = _check_audio(samples, sample_rate)
    try:
        import parselmouth  # deferred: Praat
    except ImportError:  # pragma: no cover - a core dependency
        raise DependencyError(
            "the pitch tracker needs praat-parselmouth: pip install praat-parselmouth"
        ) from None
    y, rate = _resample(x, sample_rate, settings.pitch_rate_hz)
    # Praat needs at least a few periods of the floor to analyse anything.
    if y.size < int(3.0 / settings.pitch_floor_hz * rate) + 1:
        return np.zeros(0), np.zeros(0)
    snd = parselmouth.Sound(y, sampling_frequency=float(rate))
    pitch = snd.to_pitch_ac(
        time_step=settings.pitch_time_step_s,
        pitch_floor=settings.pitch_floor_hz,
        pitch_ceiling=settings.pitch_ceiling_hz,
    )
    f0 = np.array(pitch.selected_array["frequency"], dtype=np.float64)
    f0[f0 <= 0] = np.nan
    return np.asarray(pitch.xs(), dtype=np.float64), f0


def per_second_pitch(
    times: np.ndarray,
    f0: np.ndarray,
    n_seconds: int,
    *,
    time_step_s: float = 0.010,
    min_voiced_s: float = 0.05,
) -> np.ndarray:
    """Mean voiced F0 of each whole second, NaN where it has too little voicing.

    Parameters
    ----------
    times, f0:
        Frame times (s) and F0 (Hz, NaN unvoiced), shape (frames,).
    n_seconds:
        Whole seconds of the clip.
    time_step_s:
        The tracker's frame step (s): ``min_voiced_s / time_step_s`` frames
        (at least one) make a second voiced.
    min_voiced_s:
        Voiced time a second needs.

    Returns
    -------
    ndarray
        float64, shape (n_seconds,).
    """
    times = np.asarray(times, dtype=np.float64)
    f0 = np.asarray(f0, dtype=np.float64)
    if times.shape != f0.shape:
        raise ValueError(f"times and f0 differ in shape: {times.shape} vs {f0.shape}")
    out = np.full(n_seconds, np.nan)
    if n_seconds == 0 or times.size == 0:
        return out
    voiced = np.isfinite(f0)
    second = np.floor(times).astype(np.int64)
    keep = voiced & (second >= 0) & (second < n_seconds)
    sums = np.bincount(second[keep], weights=f0[keep], minlength=n_seconds)
    counts = np.bincount(second[keep], minlength=n_seconds)
    need = max(1, math.ceil(min_voiced_s / time_step_s - 1e-9))
    ok = counts >= need
    out[ok] = sums[ok] / counts[ok]
    return out


def measure(
    samples: np.ndarray, sample_rate: int, settings: FeatureSettings | None = None
) -> SecondSeries:
    """The per-second loudness and pitch of a mono clip (Algorithm 1's inputs).

    Parameters
    ----------
    samples:
        Mono samples in [-1, 1), shape (frames,).
    sample_rate:
        Hz.
    settings:
        How to measure (defaults: :class:`FeatureSettings`).
    """
    settings = settings or FeatureSettings()
    x = _check_audio(samples, sample_rate)
    n_sec = whole_seconds(x.size, sample_rate)
    loud = per_second_loudness(x, sample_rate, frame_s=settings.frame_s, hop_s=settings.hop_s)
    times, f0 = pitch_track(x, sample_rate, settings)
    pitch = per_second_pitch(
        times,
        f0,
        n_sec,
        time_step_s=settings.pitch_time_step_s,
        min_voiced_s=settings.min_voiced_s,
    )
    return SecondSeries(
        t=np.arange(1, n_sec + 1, dtype=np.float64),
        loudness=loud,
        pitch_hz=pitch,
        duration_s=x.size / sample_rate,
    )
