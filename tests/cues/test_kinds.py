"""The cue kinds: one table, both orders, and a new kind added by one row."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from dnia.cues import CUE_KINDS, PREFIXES, kinds
from dnia.cues.text import filter_cue_text, render_cue_text
from dnia.prompting.modes import ablation_modes, parse_mode
from dnia.prompting.prompts import build_prompt

BLOCK = (
    "Large loudness decrease: at time = 17.000 second\n"
    "Large pitch change: at time = 23.000 second\n"
    'Duration: "So go," => [0.000, 4.880] (4.88 seconds);\n'
    'Duration: "turn left." => [4.880, 8.680] (3.80 seconds);'
)
TEMPO_LINE = "Speaking rate: 3.1 words per second"

RECORD = {
    "clip_id": "LU_001",
    "transcription": "So go, turn left.",
    "choices": ("Turn left", "Ask", "Turn right", "Go back", "Ask another person"),
    "uncertainty": "LU",
}


def test_both_orders_come_from_the_table():
    assert kinds.paper_order() == ("pitch", "loudness", "duration")
    assert kinds.block_order() == CUE_KINDS == ("loudness", "pitch", "duration")
    assert kinds.line_prefixes() == PREFIXES
    assert PREFIXES == {
        "loudness": "Large loudness",
        "pitch": "Large pitch",
        "duration": "Duration:",
    }
    assert kinds.ablation_subsets()[0] == () and kinds.ablation_subsets()[-1] == kinds.paper_order()
    assert [m.cues for m in ablation_modes()[:8]] == kinds.ablation_subsets()


def test_unknown_kinds_are_named():
    with pytest.raises(ValueError, match=r"unknown cue kind\(s\) \['tone'\]"):
        kinds.check_kinds(["tone", "pitch"])
    assert kinds.check_kinds("pitch, duration") == {"pitch", "duration"}
    assert kinds.check_kinds(None) == set(CUE_KINDS)


@pytest.fixture
def tempo(monkeypatch):
    """A fourth kind, registered for the test only: one row of the table."""
    row = kinds.CueKind("tempo", "Speaking rate", position=3)
    monkeypatch.setattr(kinds, "KINDS", (*kinds.KINDS, row))
    return row


def test_a_new_kind_is_one_row_of_the_table(tempo):
    block = BLOCK + "\n" + TEMPO_LINE
    # Mode parsing accepts it, in the paper order the table gives.
    mode = parse_mode("cues-noreason[tempo, pitch]")
    assert mode.cues == ("pitch", "tempo") and mode.name == "cues-noreason[pitch,tempo]"
    assert parse_mode("cues").cues == ("pitch", "loudness", "duration", "tempo")
    assert parse_mode("cues[pitch,loudness,duration,tempo]").name == "cues"
    # Line selection keeps its lines; the renderer accepts it.
    assert filter_cue_text(block, ["tempo"]) == TEMPO_LINE
    assert filter_cue_text(block, mode.cues) == BLOCK.splitlines()[1] + "\n" + TEMPO_LINE
    assert filter_cue_text(block, ["loudness", "pitch", "duration"]) == BLOCK
    assert render_cue_text(pitch_time=23.0, include=["pitch", "tempo"]) == BLOCK.splitlines()[1]
    # A prompt built for a mode with it holds its line.
    item = build_prompt(RECORD, mode, cue_text=block)
    assert "Human Affective Cue:\n" + BLOCK.splitlines()[1] + "\n" + TEMPO_LINE in item.prompt
    assert "Large loudness" not in item.prompt
    # The ablation grid grows with it: every subset of four kinds, without and with reasoning.
    assert len(ablation_modes()) == 2 * 16


def test_the_table_loads_no_numpy_and_the_package_names_load_lazily():
    code = (
        "import sys, dnia.cues.kinds, dnia.prompting.prompts\n"
        "assert 'numpy' not in sys.modules, 'numpy'\n"
        "import dnia.cues\n"
        "assert 'dnia.cues.clip' not in sys.modules\n"
        "from dnia.cues import render_cue_text, ClipCues\n"
        "assert 'dnia.cues.clip' in sys.modules\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, cwd=Path(__file__).parents[2])


def test_the_type_checking_imports_are_the_lazy_table():
    """The names type checkers see are the names the package imports on use, and ``__all__``."""
    import dnia.cues

    tree = ast.parse(Path(dnia.cues.__file__).read_text())
    guarded = next(n for n in tree.body if isinstance(n, ast.If))
    seen = {
        node.module: tuple(a.name for a in node.names)
        for node in guarded.body
        if isinstance(node, ast.ImportFrom)
    }
    assert seen == dnia.cues._NAMES
    assert sorted(dnia.cues.__all__) == sorted(n for names in seen.values() for n in names)
    for name in dnia.cues.__all__:
        assert getattr(dnia.cues, name) is getattr(
            sys.modules[dnia.cues._EXPORTS.module_of[name]], name
        )
    with pytest.raises(AttributeError, match="no attribute 'nothing'"):
        dnia.cues.nothing  # noqa: B018
