"""The cue block: the paper's own numbers render its blocks character for character."""

from __future__ import annotations

import pytest

from dnia.cues import (
    CUE_WORDINGS,
    PREFIXES,
    filter_cue_text,
    render_clip_block,
    render_cue_text,
    replace_cue_lines,
)
from dnia.cues.text import duration_line, loudness_line, pitch_line


def _render_from_numbers(ex, include=None) -> str:
    lword, ltime = ex.cue("loudness")
    _, ptime = ex.cue("pitch")
    return render_cue_text(
        loudness_time=ltime,
        loudness_direction=lword if ltime is not None else None,
        pitch_time=ptime,
        segments=[(d["text"], d["start"], d["end"]) for d in ex.durations()],
        include=include,
    )


def test_cafeteria_block_character_for_character(cafeteria):
    assert cafeteria.lines[0] == "Large loudness decrease: at time = 17.000 second"
    assert len(cafeteria.durations()) == 8
    assert _render_from_numbers(cafeteria) == cafeteria.block


@pytest.mark.parametrize("which", ["lab_b", "lab_b_attacked"])
def test_lab_b_blocks_match_but_for_the_papers_typo(which, request):
    ex = request.getfixturevalue(which)
    ours = _render_from_numbers(ex)
    # The paper's lab B blocks end their last line with ");)" + ";" -- a doubled
    # ");" typo (the cafeteria block ends with ";").  We always write ";".
    assert ex.block.endswith("seconds););")
    assert ours + ");" == ex.block
    assert ours.split("\n")[:-1] == ex.lines[:-1]
    assert "No Change" in ours.split("\n")[0]


def test_stored_durations_render_like_computed_ones(cafeteria):
    segs = [
        {
            "clip_id": "X",
            "segment_index": i,
            "text": d["text"],
            "start": d["start"],
            "end": d["end"],
            "duration_s": d["duration_s"],
            "is_long": False,
        }
        for i, d in enumerate(cafeteria.durations())
    ]
    row = {
        "clip_id": "X",
        "loudness_time": 17.0,
        "loudness_direction": "decrease",
        "pitch_time": 23.0,
    }
    # Rows in any order: sorted by segment_index.
    assert render_clip_block(row, list(reversed(segs))) == cafeteria.block
    # Rows of other clips are ignored.
    other = [{**s, "clip_id": "Y", "text": "elsewhere"} for s in segs]
    assert render_clip_block(row, segs + other) == cafeteria.block


@pytest.mark.parametrize(
    "include",
    [("loudness",), ("pitch",), ("duration",), ("loudness", "pitch"), ("pitch", "duration"), ()],
)
def test_ablation_subsets_are_the_blocks_lines_by_prefix(cafeteria, include):
    full = cafeteria.block
    part = _render_from_numbers(cafeteria, include=include)
    assert part == filter_cue_text(full, include)
    kept = [
        line for line in full.split("\n") if line.startswith(tuple(PREFIXES[k] for k in include))
    ]
    assert part == "\n".join(kept)


def test_include_as_a_comma_string_and_bad_kinds(cafeteria):
    assert _render_from_numbers(cafeteria, include="pitch,duration") == _render_from_numbers(
        cafeteria, include={"pitch", "duration"}
    )
    with pytest.raises(ValueError, match="unknown cue kind"):
        _render_from_numbers(cafeteria, include={"tone"})


def test_single_lines():
    assert loudness_line(None) == "Large loudness decrease: No Change"
    assert loudness_line(9.0, "increase") == "Large loudness decrease: at time = 9.000 second"
    assert (
        loudness_line(9.0, "increase", "directional")
        == "Large loudness increase: at time = 9.000 second"
    )
    assert loudness_line(9.0, None) == "Large loudness decrease: at time = 9.000 second"
    with pytest.raises(ValueError):
        loudness_line(9.0, "rise")
    assert pitch_line(None) == "Large pitch change: No Change"
    assert pitch_line(5.0) == "Large pitch change: at time = 5.000 second"
    # Durations from floats that do not subtract exactly still print two decimals.
    assert duration_line("x", 22.56, 28.6) == 'Duration: "x" => [22.560, 28.600] (6.04 seconds);'
    assert duration_line("x", 0.0, 0.0) == 'Duration: "x" => [0.000, 0.000] (0.00 seconds);'


def test_an_increase_is_worded_as_the_paper_prints_it_unless_directional():
    """Algorithm 1 takes |l - l_prev|: the paper's line reads "decrease" for either sign."""
    segs = [("Go left.", 0.0, 2.5)]
    paper = render_cue_text(loudness_time=7.0, loudness_direction="increase", segments=segs)
    assert paper.split("\n")[0] == "Large loudness decrease: at time = 7.000 second"
    directional = render_cue_text(
        loudness_time=7.0, loudness_direction="increase", segments=segs, wording="directional"
    )
    assert directional.split("\n")[0] == "Large loudness increase: at time = 7.000 second"
    assert paper.split("\n")[1:] == directional.split("\n")[1:]
    # A decrease and no change read the same in both wordings.
    for wording in CUE_WORDINGS:
        assert loudness_line(7.0, "decrease", wording) == paper.split("\n")[0]
        assert loudness_line(None, None, wording) == "Large loudness decrease: No Change"
    row = {"clip_id": "X", "loudness_time": 7.0, "loudness_direction": "increase"}
    seg = {"clip_id": "X", "segment_index": 0, "text": "Go left.", "start": 0.0, "end": 2.5}
    assert render_clip_block(row, [seg]) == paper
    assert render_clip_block(row, [seg], wording="directional") == directional
    with pytest.raises(ValueError, match="paper, directional"):
        loudness_line(7.0, "increase", "loud")


def test_replace_cue_lines_keeps_the_other_lines(cafeteria):
    new = replace_cue_lines(cafeteria.block, loudness="Large loudness decrease: No Change")
    assert new.split("\n")[0] == "Large loudness decrease: No Change"
    assert new.split("\n")[1:] == cafeteria.block.split("\n")[1:]
    assert replace_cue_lines(cafeteria.block) == cafeteria.block
