"""Algorithm 1: loudness steps and pitch jumps at known seconds, edges, thresholds, ties."""

from __future__ import annotations

import numpy as np
import pytest

from dnia.cues import detect_cues, detect_from_frames, measure
from dnia.cues.clip import series_rows
from dnia.tables import table_from_rows
from tests.cues.signals import SR, voiced


def _detect(x, **kw):
    s = measure(x, SR)
    return s, detect_cues(s.t, s.loudness, s.pitch_hz, duration_s=s.duration_s, **kw)


def test_loudness_drop_found_at_the_end_of_the_first_quiet_second():
    # Quiet from 9 s to 12 s, back in two steps; a deeper dip inside the first 3 s and
    # another inside the last 3 s, which must be ignored.
    x = voiced(
        20.0,
        gain_spans=((1.0, 2.0, 0.05), (9.0, 12.0, 0.2), (12.0, 13.0, 0.6), (18.0, 19.0, 0.05)),
    )
    s, d = _detect(x)
    assert d.loudness is not None
    # Seconds [8, 9] (loud) and [9, 10] (quiet): Algorithm 1 reports t_{i+1} = 10.
    assert (d.loudness.time, d.loudness.direction) == (10.0, "decrease")
    assert d.loudness.delta == pytest.approx(s.loudness[8] - s.loudness[9])
    assert d.loudness.delta > 0.03
    times = [c.time for c in d.loudness_candidates]
    assert all(5.0 <= t <= 17.0 for t in times)  # none from the edges
    assert 13.0 in times and 14.0 in times  # the return, in two smaller steps
    assert d.pitch is None  # one fundamental throughout


def test_pitch_jump_found_and_thresholds_settable():
    x = voiced(18.0, f0=140.0, f0_spans=((0.5, 2.0, 560.0), (11.0, 13.0, 480.0)))
    s, d = _detect(x)
    assert d.pitch is not None
    assert (d.pitch.time, d.pitch.direction) == (12.0, "rise")  # [10, 11] -> [11, 12]
    assert d.pitch.delta == pytest.approx(340.0, abs=10.0)
    assert [c.time for c in d.pitch_candidates] == [12.0, 14.0]  # the rise and the fall
    assert d.pitch_candidates[1].direction == "fall"
    # The jump from 560 Hz back to 140 Hz at t = 3, inside the first 3 s, is larger
    # than the threshold and no candidate.
    assert s.pitch_hz[1] - s.pitch_hz[2] > 400.0
    # The sensitivity study's 500 Hz: no pitch cue; loudness 0.05 / 0.03 alike here.
    _, d500 = _detect(x, pitch_threshold_hz=500.0)
    assert d500.pitch is None and d500.pitch_threshold_hz == 500.0


def test_edges_are_whole_seconds_inside_the_window():
    t = np.arange(1.0, 21.0)  # a 20.4 s clip: seconds 1..20
    loud = np.full(20, 0.05)
    pitch = np.full(20, 150.0)
    loud[3] = 0.5  # second [3, 4]: changes at 4 (from [2, 3]) and 5 (to [4, 5])
    pitch[16] = 900.0  # second [16, 17]: changes at 17 and 18
    d = detect_cues(t, loud, pitch, duration_s=20.4)
    # t = 4 compares [2, 3] (in the first 3 s): ignored; t = 5 compares [3, 4], [4, 5].
    assert [c.time for c in d.loudness_candidates] == [5.0]
    assert d.loudness.direction == "decrease"
    # Last 3 s start at 17.4: t = 17 counts, t = 18 does not.
    assert [c.time for c in d.pitch_candidates] == [17.0]
    assert d.pitch.direction == "rise"
    # With no edge exclusion both changes count.
    d0 = detect_cues(t, loud, pitch, duration_s=20.4, edge_s=0.0)
    assert [c.time for c in d0.loudness_candidates] == [4.0, 5.0]
    assert [c.time for c in d0.pitch_candidates] == [17.0, 18.0]
    # duration_s=None takes the last t (20): the same for whole-second edges.
    assert detect_cues(t, loud, pitch) == d


def test_strict_threshold_earliest_tie_and_unvoiced_seconds():
    t = np.arange(1.0, 16.0)
    loud = np.array([0.1] * 5 + [0.15, 0.1, 0.15, 0.1] + [0.1] * 6)
    d = detect_cues(t, loud, np.full(15, np.nan), loudness_threshold=0.05)
    assert d.loudness is None  # |0.05| is not > 0.05
    d = detect_cues(t, loud, np.full(15, np.nan), loudness_threshold=0.04)
    assert [c.time for c in d.loudness_candidates] == [6.0, 7.0, 8.0, 9.0]
    assert d.loudness.time == 6.0  # equal deltas: the earliest
    pitch = [150.0] * 6 + [None, 700.0, None] + [150.0] * 6
    d = detect_cues(t, loud, pitch)
    assert d.pitch is None  # a pause between makes no consecutive-second change
    with pytest.raises(ValueError, match="loudness_threshold"):
        detect_cues(t, loud, pitch, loudness_threshold=-1)
    with pytest.raises(ValueError, match="consecutive"):
        detect_cues(np.array([1.0, 3.0]), [0.1, 0.2], [None, None])


def test_from_a_frames_table_at_any_threshold():
    x1 = voiced(14.0, f0=140.0, f0_spans=((7.0, 9.0, 480.0),), gain_spans=((7.0, 14.0, 0.3),))
    x2 = voiced(12.0, f0=200.0, seed=1)
    series = {"A": measure(x1, SR), "B": measure(x2, SR)}
    rows = [r for cid, s in series.items() for r in series_rows(cid, s)]
    table = table_from_rows("frames", rows)
    durations = {cid: s.duration_s for cid, s in series.items()}
    for lt, pt in [(0.03, 300.0), (0.05, 300.0), (0.03, 500.0), (0.05, 500.0)]:
        got = detect_from_frames(
            table, durations=durations, loudness_threshold=lt, pitch_threshold_hz=pt
        )
        assert list(got) == ["A", "B"]
        for cid, s in series.items():
            direct = detect_cues(
                s.t,
                s.loudness,
                s.pitch_hz,
                duration_s=s.duration_s,
                loudness_threshold=lt,
                pitch_threshold_hz=pt,
            )
            assert got[cid] == direct
    got = detect_from_frames(rows)  # rows as dicts, durations from the last t
    assert got["A"].loudness.time == 8.0 and got["A"].pitch.time == 8.0
    assert got["B"].pitch is None
