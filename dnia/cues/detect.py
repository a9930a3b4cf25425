"""Algorithm 1 of the paper: the largest loudness and pitch changes of a clip.

The paper's appendix "Pitch and Loudness Shifts Detection" gives it as::

    L, P <- {}, {}
    l_prev, p_prev <- loudness and pitch at [t_0, t_1]
    for each second t_i:
        l, p <- avg_loudness([t_i, t_i+1]), calculate_pitch([t_i, t_i+1])
        if |l - l_prev| > theta_l: append (t_i+1, |l - l_prev|) to L
        if |p - p_prev| > theta_p: append (t_i+1, |p - p_prev|) to P
        l_prev, p_prev <- l, p
    t_l <- argmax over L;  t_p <- argmax over P

and the main text adds that changes in the first and last three seconds are
ignored.  This module runs it on the per-second series of
:mod:`dnia.cues.features` (or of a stored ``frames`` table, so a threshold
study needs no audio), exactly so:

* A change compares two consecutive whole seconds ``[t-2, t-1]`` and
  ``[t-1, t]`` and is reported at ``t`` (the end of the later second,
  Algorithm 1's ``t_i+1``); its ``delta`` is the absolute difference.
* It is a candidate when ``delta > threshold`` (strictly, as written).
* Edge exclusion: a change counts only when both seconds lie wholly inside
  ``[edge_s, duration - edge_s]``, i.e. ``t - 2 >= edge_s`` and
  ``t <= duration - edge_s``; with the paper's 3 s, the first change that
  counts is at ``t = 5`` (seconds [3, 4] and [4, 5]).
* The cue is the candidate of largest ``delta``; of equal ones, the earliest.
* A second without a pitch (no voiced frames, see
  :mod:`dnia.cues.features`) makes no pitch change with either neighbour:
  Algorithm 1 compares consecutive seconds only, and a pause has no pitch
  to compare.
* The direction is kept beside the absolute delta: loudness ``increase`` or
  ``decrease``, pitch ``rise`` or ``fall``.

Defaults are the paper's: theta_l = 0.03 (linear loudness), theta_p = 300 Hz,
edges 3 s; its sensitivity study also uses 0.05 and 500 Hz.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from typing import Any

import numpy as np

#: The paper's defaults.
LOUDNESS_THRESHOLD = 0.03
PITCH_THRESHOLD_HZ = 300.0
EDGE_EXCLUSION_S = 3.0

_EPS = 1e-9


@dataclass(frozen=True)
class Change:
    """A change between two consecutive seconds.

    Attributes
    ----------
    time:
        Seconds from the clip's start: the end of the later second.
    delta:
        Absolute change (linear loudness, or Hz).
    direction:
        ``"increase"``/``"decrease"`` (loudness) or ``"rise"``/``"fall"`` (pitch).
    """

    time: float
    delta: float
    direction: str


@dataclass(frozen=True)
class Detection:
    """What Algorithm 1 found in one clip, and with which parameters."""

    loudness: Change | None
    pitch: Change | None
    loudness_threshold: float
    pitch_threshold_hz: float
    edge_exclusion_s: float
    loudness_candidates: tuple[Change, ...] = field(default=(), repr=False)
    pitch_candidates: tuple[Change, ...] = field(default=(), repr=False)


def _check_threshold(name: str, value: float) -> float:
    value = float(value)
    if not math.isfinite(value) or value < 0:
        raise ValueError(f"{name} must be a finite number >= 0, not {value!r}")
    return value


def candidates(
    t: np.ndarray,
    values: np.ndarray,
    threshold: float,
    *,
    duration_s: float,
    edge_s: float = EDGE_EXCLUSION_S,
    up: str = "increase",
    down: str = "decrease",
) -> list[Change]:
    """Consecutive-second changes above ``threshold`` outside the edges.

    Parameters
    ----------
    t:
        End of each second, seconds, shape (n,), increasing by 1.
    values:
        The per-second series, shape (n,); NaN where a second has no value.
    threshold:
        A change counts when strictly larger.
    duration_s:
        The clip's duration, seconds (for the end edge).
    edge_s:
        Seconds at each end in which changes are ignored.
    up, down:
        Direction names for a rise and a fall of the value.

    Returns
    -------
    list of Change
        In time order.
    """
    t = np.asarray(t, dtype=np.float64)
    v = np.asarray(values, dtype=np.float64)
    if t.shape != v.shape or t.ndim != 1:
        raise ValueError(f"t and values must be 1-D of one shape, not {t.shape} and {v.shape}")
    if t.size > 1 and not np.all(np.abs(np.diff(t) - 1.0) < 1e-6):
        raise ValueError("t must hold consecutive whole seconds (1, 2, 3, ...)")
    out: list[Change] = []
    for i in range(1, t.size):
        start_of_earlier = t[i - 1] - 1.0
        if start_of_earlier < edge_s - _EPS or t[i] > duration_s - edge_s + _EPS:
            continue
        if not (math.isfinite(v[i]) and math.isfinite(v[i - 1])):
            continue
        diff = float(v[i] - v[i - 1])
        if abs(diff) > threshold:
            out.append(Change(float(t[i]), abs(diff), up if diff > 0 else down))
    return out


def largest(changes: Iterable[Change]) -> Change | None:
    """The change of largest delta (the earliest of equal ones), or None."""
    best: Change | None = None
    for c in changes:
        if best is None or c.delta > best.delta:
            best = c
    return best


def detect_cues(
    t: np.ndarray,
    loudness: np.ndarray,
    pitch_hz: np.ndarray,
    *,
    duration_s: float | None = None,
    loudness_threshold: float = LOUDNESS_THRESHOLD,
    pitch_threshold_hz: float = PITCH_THRESHOLD_HZ,
    edge_s: float = EDGE_EXCLUSION_S,
) -> Detection:
    """Run Algorithm 1 on a clip's per-second series.

    Parameters
    ----------
    t, loudness, pitch_hz:
        Shape (n,) each: end of each whole second (1, 2, ..., n), mean frame
        RMS, the per-second pitch in Hz (mean voiced F0 with Praat, the default;
        NaN/None where the second has none).
    duration_s:
        The clip's duration in seconds; ``None`` takes the last ``t``, which
        gives the same result whenever ``edge_s`` is a whole number of
        seconds (the partial last second is never compared).
    loudness_threshold, pitch_threshold_hz, edge_s:
        theta_l, theta_p and the edge exclusion (the paper's 0.03, 300 Hz, 3 s).
    """
    lt = _check_threshold("loudness_threshold", loudness_threshold)
    pt = _check_threshold("pitch_threshold_hz", pitch_threshold_hz)
    edge = _check_threshold("edge_s", edge_s)
    t = np.asarray(t, dtype=np.float64)
    loud = np.asarray(_nan_for_none(loudness), dtype=np.float64)
    pitch = np.asarray(_nan_for_none(pitch_hz), dtype=np.float64)
    if duration_s is None:
        duration_s = float(t[-1]) if t.size else 0.0
    lc = candidates(t, loud, lt, duration_s=duration_s, edge_s=edge)
    pc = candidates(t, pitch, pt, duration_s=duration_s, edge_s=edge, up="rise", down="fall")
    return Detection(
        loudness=largest(lc),
        pitch=largest(pc),
        loudness_threshold=lt,
        pitch_threshold_hz=pt,
        edge_exclusion_s=edge,
        loudness_candidates=tuple(lc),
        pitch_candidates=tuple(pc),
    )


def _kind_cue(
    series: Any, settings: Any, *, kind: str, column: str, threshold: str, up: str, down: str
) -> dict[str, Any]:
    """One kind's ``cues`` columns: Algorithm 1 on the series' ``column`` (None read as NaN)."""
    values = np.asarray(_nan_for_none(getattr(series, column)), dtype=np.float64)
    theta = _check_threshold(threshold, getattr(settings, threshold))
    edge = _check_threshold("edge_s", settings.edge_exclusion_s)
    found = largest(
        candidates(
            series.t, values, theta, duration_s=series.duration_s, edge_s=edge, up=up, down=down
        )
    )
    return {
        f"{kind}_time": found.time if found else None,
        f"{kind}_delta": found.delta if found else None,
        f"{kind}_direction": found.direction if found else None,
        threshold: theta,
    }


def loudness_cue(series: Any, settings: Any) -> dict[str, Any]:
    """The loudness kind's detector (:data:`dnia.cue_kinds.KINDS`): its ``cues`` columns.

    Parameters
    ----------
    series:
        A :class:`dnia.cues.features.SecondSeries` (``t``, ``loudness``, ``duration_s``).
    settings:
        A :class:`dnia.cues.clip.CueSettings` (``loudness_threshold``, linear;
        ``edge_exclusion_s``, seconds).
    """
    return _kind_cue(
        series,
        settings,
        kind="loudness",
        column="loudness",
        threshold="loudness_threshold",
        up="increase",
        down="decrease",
    )


def pitch_cue(series: Any, settings: Any) -> dict[str, Any]:
    """The pitch kind's detector: its ``cues`` columns (``pitch_threshold_hz``, Hz)."""
    return _kind_cue(
        series,
        settings,
        kind="pitch",
        column="pitch_hz",
        threshold="pitch_threshold_hz",
        up="rise",
        down="fall",
    )


def _nan_for_none(values: Any) -> Any:
    if isinstance(values, np.ndarray):
        return values
    return [math.nan if v is None else v for v in values]


def detect_from_frames(
    frames: Any,
    *,
    durations: Mapping[str, float] | None = None,
    loudness_threshold: float = LOUDNESS_THRESHOLD,
    pitch_threshold_hz: float = PITCH_THRESHOLD_HZ,
    edge_s: float = EDGE_EXCLUSION_S,
) -> dict[str, Detection]:
    """Algorithm 1 on every clip of a ``frames`` table, at any thresholds.

    Parameters
    ----------
    frames:
        A ``frames`` table (``pyarrow.Table`` of :data:`dnia.schema.FRAMES`)
        or an iterable of its rows as dicts.
    durations:
        Clip id -> duration in seconds (the ``durations_s`` of the table's
        provenance); a clip not in it uses its last ``t`` (see
        :func:`detect_cues`).
    loudness_threshold, pitch_threshold_hz, edge_s:
        As :func:`detect_cues`.

    Returns
    -------
    dict
        Clip id -> :class:`Detection`, in the table's clip order.
    """
    rows = frames.to_pylist() if hasattr(frames, "to_pylist") else list(frames)
    by_clip: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_clip.setdefault(r["clip_id"], []).append(r)
    out: dict[str, Detection] = {}
    for cid, rs in by_clip.items():
        rs = sorted(rs, key=lambda r: r["t"])
        out[cid] = detect_cues(
            np.array([r["t"] for r in rs], dtype=np.float64),
            [r["loudness"] for r in rs],
            [r["pitch_hz"] for r in rs],
            duration_s=(durations or {}).get(cid),
            loudness_threshold=loudness_threshold,
            pitch_threshold_hz=pitch_threshold_hz,
            edge_s=edge_s,
        )
    return out
