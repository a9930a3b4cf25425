"""Mapping backend tokens onto release words, and filling missing times."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dnia.align import (
    AlignedWord,
    Alignment,
    BackendWord,
    fill_missing_times,
    interpolate_missing,
    map_to_release,
    normalise_word,
    release_words,
)


def bw(text: str, start: float | None, end: float | None, score: float | None = 0.9):
    return BackendWord(text, start, end, score)


def spans(words: list[AlignedWord]) -> list[tuple[float | None, float | None, str]]:
    return [(w.start, w.end, w.status) for w in words]


def test_release_words_keep_punctuation():
    assert release_words("  see lab A, turn  left.\n") == ["see", "lab", "A,", "turn", "left."]


@pytest.mark.parametrize(
    ("word", "expected"),
    [("A,", "a"), ("left.", "left"), ("You're", "youre"), ("100", "100"), ("&", "&"), ("--", "--")],
)
def test_normalise_word(word, expected):
    assert normalise_word(word) == expected


def test_identical_words_map_one_to_one():
    release = ["When", "you", "see", "lab", "A,"]
    backend = [bw(w, i, i + 0.5, 0.1 * i) for i, w in enumerate(release)]
    out = map_to_release(release, backend)
    assert [w.word for w in out] == release
    assert spans(out) == [(i, i + 0.5, "aligned") for i in range(5)]
    assert [w.score for w in out] == [0.1 * i for i in range(5)]


def test_punctuation_stripped_by_the_backend_still_maps():
    # whisperx releases that drop punctuation, pocketsphinx's lower case.
    release = ["see", "lab", "A,", "turn", "left."]
    backend = [
        bw("see", 0, 1),
        bw("lab", 1, 2),
        bw("a", 2, 2.5),
        bw("turn", 3, 4),
        bw("left", 4, 5),
    ]
    out = map_to_release(release, backend)
    assert [w.word for w in out] == release
    assert spans(out) == [
        (0, 1, "aligned"),
        (1, 2, "aligned"),
        (2, 2.5, "aligned"),
        (3, 4, "aligned"),
        (4, 5, "aligned"),
    ]


def test_number_without_time_is_missing_not_dropped():
    # Several whisperx releases return the word "100" with no start/end.
    release = ["turn", "100", "metres", "later"]
    backend = [bw("turn", 0, 1), bw("100", None, None, None), bw("metres", 2, 3), bw("later", 3, 4)]
    out = map_to_release(release, backend)
    assert [w.word for w in out] == release
    assert out[1] == AlignedWord("100", None, None, None, "missing")
    assert spans(out)[2:] == [(2, 3, "aligned"), (3, 4, "aligned")]


def test_symbol_the_backend_omits_is_missing():
    release = ["left", "&", "right"]
    backend = [bw("left", 0, 1), bw("right", 1.5, 2)]
    out = map_to_release(release, backend)
    assert spans(out) == [(0, 1, "aligned"), (None, None, "missing"), (1.5, 2, "aligned")]


def test_backend_split_of_one_release_word_spans_both_parts():
    release = ["under", "schoolura.com", "now"]
    backend = [bw("under", 0, 1), bw("school", 1, 2), bw("ura.com", 2, 3), bw("now", 3, 4)]
    out = map_to_release(release, backend)
    assert spans(out) == [(0, 1, "aligned"), (1, 3, "aligned"), (3, 4, "aligned")]


def test_backend_merge_of_two_release_words_is_shared_in_order():
    release = ["lab", "B", "now"]
    backend = [bw("labb", 0.0, 1.0), bw("now", 1.0, 2.0)]
    out = map_to_release(release, backend)
    assert [w.status for w in out] == ["aligned"] * 3
    lab, b, now = out
    assert lab.start == 0.0 and lab.end == pytest.approx(0.75)
    assert b.start == pytest.approx(0.75) and b.end == pytest.approx(1.0)
    assert now.start == 1.0


def test_misrecognised_word_keeps_its_place_and_time():
    # A re-transcription heard "hall" for the release's "hole".
    release = ["down", "the", "hole", "and"]
    backend = [bw("down", 0, 1), bw("the", 1, 2), bw("hall", 2, 3), bw("and", 3, 4)]
    out = map_to_release(release, backend)
    assert spans(out) == [(i, i + 1, "aligned") for i in range(4)]


def test_words_missing_from_the_transcription_are_missing():
    release = ["you", "will", "see", "that", "B"]
    backend = [bw("you", 0, 1), bw("will", 1, 2), bw("see", 2, 3)]
    out = map_to_release(release, backend)
    assert [w.status for w in out] == ["aligned"] * 3 + ["missing"] * 2


def test_extra_backend_words_are_ignored():
    release = ["go", "straight"]
    backend = [bw("um", 0, 0.5), bw("go", 0.5, 1), bw("uh", 1, 1.2), bw("straight", 1.2, 2)]
    assert spans(map_to_release(release, backend)) == [(0.5, 1, "aligned"), (1.2, 2, "aligned")]


def test_a_word_split_over_backend_words_ends_exactly_where_the_last_one_ends():
    # Found by hypothesis: start + (end - start) * n / n overshot end by one rounding step.
    end = 18.678862677074523
    out = map_to_release(["1"], [bw("1", 0.0, 0.0), bw("1", 1.7092577211069209, end)])
    assert out[0].end <= end and out[0].start >= 0.0


def test_empty_inputs():
    assert map_to_release([], [bw("a", 0, 1)]) == []
    assert spans(map_to_release(["a", "b"], [])) == [(None, None, "missing")] * 2


words_st = st.lists(
    st.text(alphabet="abcdefgh,.&1", min_size=1, max_size=6).filter(lambda w: w.strip()),
    min_size=1,
    max_size=12,
)


@settings(max_examples=60, deadline=None)
@given(release=words_st, backend_text=words_st, data=st.data())
def test_mapping_invariants(release, backend_text, data):
    """Any backend output: one word per release word, in order, times inside the backend's."""
    bounds = sorted(
        data.draw(
            st.lists(
                st.floats(0, 30, allow_nan=False),
                min_size=2 * len(backend_text),
                max_size=2 * len(backend_text),
            )
        )
    )
    backend = [bw(t, bounds[2 * i], bounds[2 * i + 1]) for i, t in enumerate(backend_text)]
    out = map_to_release(release, backend)
    assert [w.word for w in out] == release
    last_end = bounds[0]
    for w in out:
        if w.status == "missing":
            assert w.start is None and w.end is None
            continue
        assert w.status == "aligned"
        assert bounds[0] <= w.start <= w.end <= bounds[-1]
        assert w.start >= last_end - 1e-9
        last_end = w.end


def test_identity_mapping_property_holds_for_real_looking_text():
    text = "When you see the library turn left and then go straight, and see lab A, ok"
    words = release_words(text)
    backend = [bw(w.strip(",."), i * 0.4, i * 0.4 + 0.3) for i, w in enumerate(words)]
    out = map_to_release(words, backend)
    assert [(w.start, w.end) for w in out] == [(b.start, b.end) for b in backend]


def test_fill_missing_between_neighbours_by_length():
    words = [
        AlignedWord("go", 0.0, 1.0, 0.9),
        AlignedWord("a", None, None, None, "missing"),
        AlignedWord("bbb", None, None, None, "missing"),
        AlignedWord("left", 3.0, 4.0, 0.8),
    ]
    out = fill_missing_times(words, 10.0)
    assert out[0] is words[0] and out[3] is words[3]
    assert spans(out)[1:3] == [
        (1.0, pytest.approx(1.5), "interpolated"),
        (pytest.approx(1.5), 3.0, "interpolated"),
    ]
    assert out[1].score is None
    assert words[1].status == "missing"  # the raw result is not modified


def test_fill_missing_at_the_edges_and_when_nothing_is_timed():
    words = [
        AlignedWord("x", None, None, None, "missing"),
        AlignedWord("go", 2.0, 3.0),
        AlignedWord("y", None, None, None, "missing"),
    ]
    out = fill_missing_times(words, 5.0)
    assert spans(out) == [
        (0.0, 2.0, "interpolated"),
        (2.0, 3.0, "aligned"),
        (3.0, 5.0, "interpolated"),
    ]
    none = [AlignedWord(w, None, None, None, "missing") for w in ("ab", "cd")]
    assert spans(fill_missing_times(none, 4.0)) == [
        (0.0, 2.0, "interpolated"),
        (2.0, 4.0, "interpolated"),
    ]
    with pytest.raises(ValueError, match="duration_s"):
        fill_missing_times(words, float("nan"))


def test_interpolate_missing_keeps_the_raw_alignment():
    raw = Alignment(
        words=[AlignedWord("a", 0.0, 1.0), AlignedWord("b", None, None, None, "missing")],
        backend="test",
        model="m",
        backend_version="0",
        duration_s=2.0,
    )
    filled = interpolate_missing(raw)
    assert spans(filled.words) == [(0.0, 1.0, "aligned"), (1.0, 2.0, "interpolated")]
    assert raw.words[1].status == "missing"
    with pytest.raises(ValueError, match="duration"):
        interpolate_missing(Alignment([], "t", "m", "0"))
