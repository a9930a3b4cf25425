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
    The frame-wise F0 of the tracker :attr:`FeatureSettings.pitch_tracker`
    names (:data:`dnia.cues.trackers.PITCH_TRACKERS`, 10 ms hop), averaged
    over the frames of each second that have an estimate, in Hz.  The
    default, ``praat``, is Praat's autocorrelation pitch tracker
    (praat-parselmouth, ``Sound.to_pitch_ac``, floor 75 Hz, ceiling 600 Hz),
    which decides per frame whether it is voiced, so the second's pitch is
    the mean F0 of its voiced frames.  ``piptrack``, ``yin`` and
    ``pyin-filled`` have no voicing decision: pauses get estimates too, and
    a second's pitch can jump by octaves (README.md says how often each fires
    at the paper's thresholds).  A second with less than
    :attr:`FeatureSettings.min_voiced_s` (50 ms) of frames with an estimate
    has no pitch (``None``/NaN): a pause, or too little voicing to trust
    (Praat's few isolated voiced frames are often octave errors).  The audio
    is resampled to 16 kHz for the tracker (polyphase, deterministic), which
    doubles Praat's speed and does not move F0 measurably.

Only whole seconds are measured: a clip of 19.7 s has 19 seconds, whose
``t`` (the end of the second, the time Algorithm 1 reports a change at) is
1, 2, ..., 19.  The partial last second lies in the last three seconds,
which Algorithm 1 ignores anyway.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, fields, replace
from typing import Any

import numpy as np

from dnia.cues.trackers import (
    DEFAULT_PITCH_TRACKER,
    PITCH_TRACKERS,
    check_audio,
    get_pitch_tracker,
    tracker_named,
)

#: The name of the default pitch tracker, as the provenance records it.
PITCH_TRACKER = PITCH_TRACKERS[DEFAULT_PITCH_TRACKER].label


@dataclass(frozen=True)
class FeatureSettings:
    """How the per-second series are measured (all times in seconds).

    Attributes
    ----------
    frame_s, hop_s:
        RMS frame length and hop.
    pitch_floor_hz, pitch_ceiling_hz, pitch_time_step_s:
        The pitch range (Praat's, yin's and pyin-filled's; piptrack keeps
        librosa's 150-4000 Hz) and the trackers' frame step.
    pitch_rate_hz:
        Sample rate the tracker runs at (audio at a lower rate is not
        upsampled).
    min_voiced_s:
        Time of frames with an estimate (voiced frames, for Praat) a second
        needs to have a pitch.
    pitch_tracker:
        A name of :data:`dnia.cues.trackers.PITCH_TRACKERS` (``praat``, the
        default; ``piptrack``, ``yin``, ``pyin-filled``).
    """

    frame_s: float = 0.025
    hop_s: float = 0.010
    pitch_floor_hz: float = 75.0
    pitch_ceiling_hz: float = 600.0
    pitch_time_step_s: float = 0.010
    pitch_rate_hz: int = 16000
    min_voiced_s: float = 0.05
    pitch_tracker: str = DEFAULT_PITCH_TRACKER

    def __post_init__(self) -> None:
        get_pitch_tracker(self.pitch_tracker)  # ValueError naming the known ones
        for name in ("frame_s", "hop_s", "pitch_floor_hz", "pitch_time_step_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0, not {getattr(self, name)!r}")
        if not self.pitch_ceiling_hz > self.pitch_floor_hz:
            raise ValueError("pitch_ceiling_hz must be above pitch_floor_hz")
        if self.pitch_rate_hz < 2 * self.pitch_ceiling_hz:
            raise ValueError("pitch_rate_hz must be at least twice pitch_ceiling_hz")
        if self.min_voiced_s < 0:
            raise ValueError("min_voiced_s must be >= 0")

    def as_dict(self) -> dict[str, Any]:
        """The settings for provenance (and the frames' cache key).

        ``pitch_tracker`` is the tracker's label (Praat's: ``"praat-parselmouth
        to_pitch_ac"``, as before the other trackers existed, so frames
        measured then are still reused); a tracker with fixed parameters of its
        own adds them as ``tracker_parameters``.
        """
        entry = get_pitch_tracker(self.pitch_tracker)
        own = {k: v for k, v in asdict(self).items() if k != "pitch_tracker"}
        extra = {"tracker_parameters": dict(entry.parameters)} if entry.parameters else {}
        return {"pitch_tracker": entry.label, **own, **extra}

    @classmethod
    def from_dict(cls, params: Mapping[str, Any]) -> FeatureSettings:
        """The settings a provenance's :meth:`as_dict` recorded (unknown keys ignored).

        Raises
        ------
        ValueError
            A tracker or a value these settings do not accept.
        """
        known = {f.name for f in fields(cls)} - {"pitch_tracker"}
        kwargs = {k: v for k, v in params.items() if k in known}
        label = params.get("pitch_tracker", PITCH_TRACKER)
        name = tracker_named(str(label))
        if name is None:
            raise ValueError(f"unknown pitch tracker {label!r}")
        return cls(**kwargs, pitch_tracker=name)

    def with_tracker(self, pitch_tracker: str | None) -> FeatureSettings:
        """These settings with another pitch tracker (``None``: these)."""
        return self if pitch_tracker is None else replace(self, pitch_tracker=pitch_tracker)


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
        Mean F0 per second in Hz (of the voiced frames, for Praat), NaN where
        the second has no pitch, shape (n,).
    duration_s:
        The clip's duration in seconds.
    """

    t: np.ndarray
    loudness: np.ndarray
    pitch_hz: np.ndarray
    duration_s: float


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
    x = check_audio(samples, sample_rate)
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


def pitch_track(
    samples: np.ndarray,
    sample_rate: int,
    settings: FeatureSettings | None = None,
    *,
    pitch_tracker: str | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The frame-wise F0 of a clip, by the settings' tracker (or ``pitch_tracker``).

    Returns
    -------
    times, f0:
        Frame centres in seconds and F0 in Hz (NaN where the frame has no
        estimate: unvoiced, for Praat), float64, shape (frames,) each.
    """
    settings = (settings or FeatureSettings()).with_tracker(pitch_tracker)
    return get_pitch_tracker(settings.pitch_tracker).function(samples, sample_rate, settings)


def per_second_pitch(
    times: np.ndarray,
    f0: np.ndarray,
    n_seconds: int,
    *,
    time_step_s: float = 0.010,
    min_voiced_s: float = 0.05,
) -> np.ndarray:
    """Mean F0 of each whole second's frames with an estimate, NaN where they are too few.

    Parameters
    ----------
    times, f0:
        Frame times (s) and F0 (Hz, NaN where a frame has no estimate:
        unvoiced, for Praat), shape (frames,).
    n_seconds:
        Whole seconds of the clip.
    time_step_s:
        The tracker's frame step (s): ``min_voiced_s / time_step_s`` frames
        (at least one) give a second a pitch.
    min_voiced_s:
        Time of frames with an estimate a second needs.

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
    samples: np.ndarray,
    sample_rate: int,
    settings: FeatureSettings | None = None,
    *,
    pitch_tracker: str | None = None,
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
    pitch_tracker:
        A tracker name replacing the settings' (``"praat"``, ``"piptrack"``,
        ``"yin"``, ``"pyin-filled"``); ``None`` keeps it.
    """
    settings = (settings or FeatureSettings()).with_tracker(pitch_tracker)
    x = check_audio(samples, sample_rate)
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
