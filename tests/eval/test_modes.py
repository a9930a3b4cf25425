"""Mode names: parsing, canonical names, the ablation grid."""

from __future__ import annotations

import pytest

from dnia.cue_kinds import paper_order
from dnia.prompting.modes import (
    Mode,
    ModeError,
    ablation_modes,
    parse_mode,
    parse_modes,
    split_mode_list,
)

PAPER_ORDER = paper_order()


@pytest.mark.parametrize(
    ("name", "reasoning", "cues", "canonical"),
    [
        ("transcript", False, (), "transcript"),
        ("reasoning", True, (), "reasoning"),
        ("cues", True, PAPER_ORDER, "cues"),
        ("cues-noreason", False, PAPER_ORDER, "cues-noreason"),
        ("cues[loudness, pitch]", True, ("pitch", "loudness"), "cues[pitch,loudness]"),
        ("CUES-NOREASON[duration]", False, ("duration",), "cues-noreason[duration]"),
        ("cues[duration,loudness,pitch]", True, PAPER_ORDER, "cues"),
        ("cues[]", True, (), "reasoning"),
        ("cues-noreason[]", False, (), "transcript"),
    ],
)
def test_parse_mode(name, reasoning, cues, canonical):
    mode = parse_mode(name)
    assert (mode.reasoning, mode.cues) == (reasoning, cues)
    assert mode.name == canonical == str(mode)
    assert parse_mode(canonical) == mode


def test_thresholds_and_attack():
    mode = parse_mode("cues[pitch]{p=500, l=0.05}+attack=llm")
    assert mode.thresholds == (0.05, 500.0)
    assert mode.attack == "llm"
    assert mode.name == "cues[pitch]{l=0.05,p=500}+attack=llm"
    assert mode.clean().name == "cues[pitch]{l=0.05,p=500}"
    assert mode.needs_model_output
    assert parse_mode("transcript+attack=rule").needs_model_output is False
    assert parse_mode("transcript+attack=rule").with_attack(None) == parse_mode("transcript")


@pytest.mark.parametrize(
    ("bad", "message"),
    [
        ("transcripts", "unknown mode"),
        ("cues[pitch,tone]", "unknown cue"),
        ("cues[pitch,pitch]", "listed twice"),
        ("transcript[pitch]", "cue subset applies to cues and cues-noreason only"),
        ("reasoning{l=0.03,p=300}", "thresholds apply only"),
        ("cues{l=0.03}", "give both thresholds"),
        ("cues{l=x,p=300}", "not a number"),
        ("cues{l=-1,p=300}", "must be positive"),
        ("cues+attack=gpt", "unknown attack"),
        ("", "no mode given"),
    ],
)
def test_bad_modes_say_what_is_accepted(bad, message):
    with pytest.raises(ModeError, match=message):
        parse_modes(bad)


def test_mode_lists():
    assert split_mode_list("transcript, cues[pitch,loudness],cues{l=0.05,p=500}") == [
        "transcript",
        "cues[pitch,loudness]",
        "cues{l=0.05,p=500}",
    ]
    assert [m.name for m in parse_modes("cues,transcript,cues[pitch,loudness,duration]")] == [
        "cues",
        "transcript",
    ]
    assert parse_modes(["transcript,reasoning", Mode(True, ("pitch",))])[2].name == "cues[pitch]"


def test_ablation_grid_is_the_papers_8_by_2():
    modes = ablation_modes()
    assert len(modes) == 16 == len(set(modes))
    assert [m.name for m in modes[:8]] == [
        "transcript",
        "cues-noreason[pitch]",
        "cues-noreason[loudness]",
        "cues-noreason[duration]",
        "cues-noreason[pitch,loudness]",
        "cues-noreason[pitch,duration]",
        "cues-noreason[loudness,duration]",
        "cues-noreason",
    ]
    assert next(m.name for m in modes[8:]) == "reasoning" and modes[-1].name == "cues"
    assert all(m.reasoning for m in modes[8:]) and not any(m.reasoning for m in modes[:8])
