"""Sub-instruction times from word times, and the is_long rule on the paper's numbers."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dnia.cues import CueSettings, SecondSeries, build_segments, clip_cues, mark_long
from dnia.cues.segments import word_end_estimates
from dnia.errors import DniaError


def words_for(transcript: str, spans: list[tuple[float, float]]) -> list[dict]:
    """Word times that end each piece exactly at its span's end (speech from 0.1 s in)."""
    from dnia.cues import sub_instruction_spans

    out: list[dict] = []
    for (a, b), (start, end) in zip(sub_instruction_spans(transcript), spans):
        n = b - a
        edges = np.linspace(start + 0.1, end, n + 1)
        out += [{"start": float(edges[k]), "end": float(edges[k + 1])} for k in range(n)]
    return out


def test_is_long_on_the_papers_durations(cafeteria, lab_b):
    caf = [d["duration_s"] for d in cafeteria.durations()]
    lab = [d["duration_s"] for d in lab_b.durations()]
    # Cafeteria: 6.88, 6.04 and 6.04 s against a median of the others of 3.80 s.
    assert mark_long(caf) == [False] * 5 + [True, True, True]
    # Lab B: 7.40 s and 5.36 s against 2.64 s.
    assert mark_long(lab) == [False] * 5 + [True, False, True]
    # The in-context example: 3.12 s against 0.36 s.
    assert mark_long([0.36, 3.12]) == [False, True]
    assert mark_long([4.0]) == [False] and mark_long([]) == []
    # The ratio is settable: at 2.0 only lab B's 7.40 s (2.8x) and 5.36 s (2.03x) stay.
    assert mark_long(lab, ratio=2.0) == [False] * 5 + [True, False, True]
    assert mark_long(caf, ratio=2.0) == [False] * 8


def test_papers_spans_and_block_from_word_times(cafeteria):
    """Word times placed at the paper's boundaries give its spans and, with a series
    that has its cues, its whole block."""
    durs = cafeteria.durations()
    spans = [(d["start"], d["end"]) for d in durs]
    duration = spans[-1][1]
    words = words_for(cafeteria.transcript, spans)
    segs = build_segments(cafeteria.transcript, words, duration)
    assert [(s.start, s.end) for s in segs] == spans
    assert [s.text for s in segs] == [d["text"] for d in durs]

    t = np.arange(1.0, np.floor(duration) + 1)
    loud = np.where(t < 17, 0.05, np.where(t == 17, 0.01, 0.03))  # drop at 17, partial return
    pitch = np.where(t == 23, 500.0, 150.0)  # a jump at 23 and back at 24 (the earliest wins)
    series = SecondSeries(t=t, loudness=loud, pitch_hz=pitch, duration_s=duration)
    cc = clip_cues("X", cafeteria.transcript, words, series, CueSettings())
    assert cc.cue_text == cafeteria.block
    assert cc.detection.pitch.direction == "rise"
    assert [s.is_long for s in cc.segments] == [False] * 5 + [True, True, True]
    rows = cc.segments_rows()
    assert [r["segment_index"] for r in rows] == list(range(8))
    assert rows[0]["start"] == 0.0 and rows[-1]["end"] == duration
    assert all(r["duration_s"] == round(r["end"] - r["start"], 3) for r in rows)
    # Every word carries its piece's index.
    counts = [s.stop_word - s.first_word for s in segs]
    assert cc.word_segments == [i for i, n in enumerate(counts) for _ in range(n)]


def test_missing_word_times_are_interpolated():
    text = "go left, and then right. and stop here"
    words = [
        {"start": 0.5, "end": 0.8},
        {"start": 0.9, "end": 1.2},  # "left," ends piece 0 at 1.2
        {"start": None, "end": None},  # "and" .. "right." all missing
        {"start": None, "end": None},
        {"start": None, "end": None},
        {"start": 4.0, "end": 4.3},
        {"start": 4.4, "end": None},  # only a start
        {"start": 4.9, "end": 5.2},
    ]
    segs = build_segments(text, words, 6.0)
    assert [s.text for s in segs] == ["go left,", "and then right.", "and stop here"]
    assert segs[0].end == 1.2
    # The untimed piece ends where the next timed word ("and", 4.0) starts, and its
    # words share the gap from "left," (1.2) evenly.
    assert segs[1].end == 4.0
    assert word_end_estimates(words, 6.0)[2:5] == pytest.approx([1.2 + 2.8 / 3, 1.2 + 5.6 / 3, 4.0])
    assert segs[2].end == 6.0
    assert word_end_estimates(words, 6.0)[6] == 4.4


def test_no_times_at_all_spread_over_the_clip():
    segs = build_segments("a b, c d", [{"start": None, "end": None}] * 4, 8.0)
    assert [(s.start, s.end) for s in segs] == [(0.0, 4.0), (4.0, 8.0)]
    assert [s.timing for s in segs] == ["spread", "spread"]


def _word(start, end, status="aligned"):
    return {"start": start, "end": end, "status": status}


def test_timing_says_which_ends_were_aligned():
    text = "go left, and then right. and stop here"
    missing = _word(None, None, "missing")
    words = [
        _word(0.5, 0.8),
        _word(0.9, 1.2),  # "left," aligned: piece 0 ends on an aligned word
        missing,
        missing,
        _word(3.0, 3.5, "interpolated"),  # "right." got a time from its neighbours
        _word(4.0, 4.3),
        _word(4.4, 4.6),
        _word(4.9, 5.2),
    ]
    segs = build_segments(text, words, 6.0)
    # Piece 0: clip start and "left,"; piece 1 ends on an estimated time; piece 2
    # starts there and ends at the clip's end.
    assert [s.timing for s in segs] == ["aligned", "interpolated", "interpolated"]
    rows = clip_cues(
        "X", text, words, SecondSeries(np.arange(1.0, 7.0), np.full(6, 0.1), np.full(6, 150.0), 6.0)
    ).segments_rows()
    assert [r["timing"] for r in rows] == ["aligned", "interpolated", "interpolated"]
    # Every word interpolated, none aligned: spread.
    spread = [_word(i, i + 0.5, "interpolated") for i in range(8)]
    assert {s.timing for s in build_segments(text, spread, 9.0)} == {"spread"}
    # A single piece spans the clip: aligned while any word is.
    assert build_segments("go left", [_word(0.2, 0.5), missing], 2.0)[0].timing == "aligned"


def _flat_series(duration: float) -> SecondSeries:
    t = np.arange(1.0, np.floor(duration) + 1)
    return SecondSeries(t, np.full(t.size, 0.1), np.full(t.size, 150.0), duration)


def test_a_clip_with_no_aligned_word_has_no_duration_lines_unless_allowed():
    text = "go left, and then right."
    words = [_word(None, None, "missing")] * 5
    cc = clip_cues("X", text, words, _flat_series(10.0))
    assert not cc.aligned
    assert cc.cue_text == "Large loudness decrease: No Change\nLarge pitch change: No Change"
    assert [r["timing"] for r in cc.segments_rows()] == ["spread", "spread"]
    allowed = clip_cues(
        "X", text, words, _flat_series(10.0), CueSettings(allow_estimated_durations=True)
    )
    assert allowed.cue_text.split("\n")[2:] == [
        'Duration: "go left," => [0.000, 4.000] (4.00 seconds);',
        'Duration: "and then right." => [4.000, 10.000] (6.00 seconds);',
    ]
    # One aligned word is enough for the block to keep its durations.
    some = [_word(0.3, 0.6), *words[1:]]
    assert clip_cues("X", text, some, _flat_series(10.0)).cue_text.count("Duration:") == 2


def test_the_cue_wording_is_a_setting():
    t = np.arange(1.0, 13.0)
    series = SecondSeries(t, np.where(t <= 6, 0.10, 0.14), np.full(12, 150.0), 12.0)
    words = [_word(0.5, 1.0), _word(1.2, 2.0)]
    paper = clip_cues("X", "go left.", words, series)
    assert paper.cues_row()["loudness_direction"] == "increase"
    assert paper.cue_text.startswith("Large loudness decrease: at time = 7.000 second\n")
    directional = clip_cues("X", "go left.", words, series, CueSettings(cue_wording="directional"))
    assert directional.cue_text.startswith("Large loudness increase: at time = 7.000 second\n")
    with pytest.raises(ValueError, match="cue_wording must be one of paper, directional"):
        CueSettings(cue_wording="loud")


def test_word_count_must_match():
    with pytest.raises(DniaError, match="3 words but the transcription has 2"):
        build_segments("go left", [{"start": 0, "end": 1}] * 3, 5.0)
    assert build_segments("", [], 5.0) == []


times = st.one_of(st.none(), st.floats(-2.0, 40.0, allow_nan=False))


@settings(deadline=None)  # a shared CI machine can stall any one example
@given(
    st.lists(
        st.sampled_from(["go", "left,", "and", "then.", "right", "or", "um,"]),
        min_size=1,
        max_size=25,
    ),
    st.data(),
    st.floats(0.0, 35.0),
)
def test_segments_always_partition_the_clip(tokens, data, duration):
    text = " ".join(tokens)
    words = [{"start": data.draw(times), "end": data.draw(times)} for _ in tokens]
    segs = build_segments(text, words, duration)
    assert segs[0].start == 0.0
    assert segs[-1].end == round(duration, 3)
    for a, b in itertools.pairwise(segs):
        assert a.end == b.start
    assert all(0.0 <= s.start <= s.end <= round(duration, 3) for s in segs)
    assert " ".join(s.text for s in segs) == text
