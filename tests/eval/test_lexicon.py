"""The lexicon of hedges, fillers and speech-repair markers."""

from __future__ import annotations

import pytest

from dnia.prompting.lexicon import (
    MARKER_KINDS,
    find_fillers,
    find_hedges,
    find_markers,
    find_repairs,
    is_hedged,
    marker_counts,
)
from dnia.sources import read_annotation


def terms(markers):
    return [(m.kind, m.term) for m in markers]


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("Go straight, maybe turn left at cafe shop", [("hedge", "maybe")]),
        (
            "I think you should probably turn left",
            [("hedge", "i think"), ("hedge", "should"), ("hedge", "probably")],
        ),
        ("I'm not sure, but go straight", [("hedge", "i'm not sure")]),
        (
            "I\u2019m not sure, but go straight",
            [("hedge", "i'm not sure")],
        ),  # typographic apostrophe
        ("Go straight and, err, take the second left", [("filler", "err")]),
        (
            "take the... maybe just take the first right",
            [("filler", "..."), ("hedge", "maybe"), ("discourse", "just")],
        ),
        ("Take a right, uhh, I mean take a left", [("filler", "uhh"), ("repair", "i mean")]),
        ("turn left. Oh no, turn right", [("repair", "oh no")]),
        ("when you see the station, no, when you see Lab A", [("repair", "no")]),
        ("turn left No, sorry And then go", [("repair", "no"), ("repair", "sorry")]),
        ("it's like, go straight", [("filler", "like,")]),
    ],
)
def test_markers(text, expected):
    assert terms(find_markers(text)) == expected


@pytest.mark.parametrize(
    "text",
    [
        "There is no door here, go straight.",  # determiner "no"
        "It looks like the lab is on your left.",  # "like" as a preposition
        "The umbrella stand is by the errand office.",  # no match inside words
        "No need to turn, the hallway goes on.",
    ],
)
def test_no_false_markers(text):
    assert [m for m in find_markers(text) if m.kind != "discourse"] == []


def test_offsets_point_at_the_text():
    text = "Go straight and, um, maybe turn left. Sorry, turn right."
    for m in find_markers(text):
        assert text[m.start : m.end] == m.text
    assert [m.start for m in find_markers(text)] == sorted(m.start for m in find_markers(text))


def test_weak_hedges_count_only_when_asked():
    text = "The cafeteria should be on your right."
    assert [m.term for m in find_hedges(text)] == ["should"]
    assert find_hedges(text, include_weak=False) == []
    assert not is_hedged(text)
    assert is_hedged(text, include_weak=True)


def test_kind_helpers_and_counts():
    text = "Um, I guess turn left, no, I mean right. So go."
    assert [m.term for m in find_fillers(text)] == ["um"]
    assert [m.term for m in find_repairs(text)] == ["no", "i mean"]
    assert marker_counts(text) == {"hedge": 1, "filler": 1, "repair": 2, "discourse": 1}
    with pytest.raises(ValueError, match="unknown marker kind"):
        find_markers(text, ["hedges"])
    assert set(MARKER_KINDS) == {"hedge", "filler", "repair", "discourse"}


def test_lexicon_separates_lu_from_vu_on_the_release(shared_dnia):
    records = read_annotation(shared_dnia / "annotation.csv")
    lu = [r for r in records if r.uncertainty == "LU"]
    vu = [r for r in records if r.uncertainty == "VU"]
    lu_rate = sum(is_hedged(r.transcription) for r in lu) / len(lu)
    vu_rate = sum(is_hedged(r.transcription) for r in vu) / len(vu)
    # LU clips carry language uncertainty by construction; VU clips are meant to be clean text.
    assert lu_rate > 0.7, lu_rate
    assert vu_rate < 0.2, vu_rate
