"""The cue kinds: one table, both orders, and a new kind added by one row."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

from dnia import cue_kinds as kinds
from dnia.cues import CUE_KINDS, PREFIXES
from dnia.cues.text import filter_cue_text, render_cue_text
from dnia.prompting.modes import ablation_modes, parse_mode
from dnia.prompting.prompts import build_prompt
from dnia.schema import CUES, schema_of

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
        "import sys, dnia.cue_kinds, dnia.prompting.prompts\n"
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


QUIET = 0.01


def pause_cue(series, settings):
    """A made-up detector: the first whole second quieter than ``QUIET`` (linear RMS)."""
    quiet = [float(t) for t, v in zip(series.t, series.loudness) if v < QUIET]
    return {"pause_time": quiet[0] if quiet else None}


def pause_lines(row, segments, wording):
    """A made-up renderer: one line, the paper's "No Change" where nothing was found."""
    t = row.get("pause_time")
    return [f"Long pause: at time = {t:.3f} second" if t is not None else "Long pause: No Change"]


@pytest.fixture
def pause(monkeypatch):
    """A fourth kind carrying its column, renderer and detector, between pitch and duration."""
    from dataclasses import replace

    from dnia.cue_kinds import Column

    row = kinds.CueKind(
        "pause",
        "Long pause",
        position=2,
        cue_columns=(Column("pause_time", "float64", "First quiet second.", unit="s"),),
        renderer=pause_lines,
        detector=f"{__name__}:pause_cue",
    )
    table = tuple(replace(k, position=3) if k.name == "duration" else k for k in kinds.KINDS)
    monkeypatch.setattr(kinds, "KINDS", (*table, row))
    return row


def _series():
    import numpy as np

    from dnia.cues.features import SecondSeries

    loud = np.array([0.2, 0.2, 0.2, 0.2, 0.2, 0.05, 0.005, 0.2, 0.2, 0.2, 0.2, 0.2])
    pitch = np.full(loud.shape, 150.0)
    pitch[7] = 500.0
    t = np.arange(1.0, loud.size + 1)
    return SecondSeries(t=t, loudness=loud, pitch_hz=pitch, duration_s=float(loud.size))


WORDS = [
    {"start": 0.0, "end": 1.0},
    {"start": 1.0, "end": 4.0},
    {"start": 6.0, "end": 9.0},
    {"start": 9.0, "end": 12.0},
]


def test_a_kind_carries_its_columns_renderer_and_detector(pause):
    """The kind's detector fills its column, its renderer writes its line in the block's
    order, and the tables' schemas gain its column: nothing else was told about it."""
    from dnia.cues.clip import clip_cues
    from dnia.cues.text import render_clip_block, replace_cue_lines
    from dnia.tables import table_from_rows

    cc = clip_cues("LU_001", "So go, turn left.", WORDS, _series())
    lines = cc.cue_text.split("\n")
    assert lines[:3] == [
        "Large loudness decrease: at time = 8.000 second",
        "Large pitch change: at time = 8.000 second",
        "Long pause: at time = 7.000 second",
    ]
    assert lines[3].startswith('Duration: "So go,"') and len(lines) == 5
    row = cc.cues_row()
    assert row["pause_time"] == 7.0 and row["pitch_time"] == 8.0
    # The cues table's schema has its column after the paper's, before the parameters.
    names = schema_of("cues").names
    assert (
        names.index("pitch_direction")
        < names.index("pause_time")
        < names.index("loudness_threshold")
    )
    table = table_from_rows("cues", [row])
    assert table.column("pause_time").to_pylist() == [7.0]
    assert table.schema.field("pause_time").metadata[b"unit"] == b"s"
    # The block is rendered again from the stored row, and its line replaced and selected.
    segs = [{**r, "clip_id": "LU_001"} for r in cc.segments_rows()]
    assert render_clip_block(table.to_pylist()[0], segs) == cc.cue_text
    swapped = replace_cue_lines(cc.cue_text, pause="Long pause: No Change")
    assert (
        swapped.split("\n")[2] == "Long pause: No Change" and swapped.split("\n")[:2] == lines[:2]
    )
    assert filter_cue_text(cc.cue_text, ["pause"]) == lines[2]
    with pytest.raises(ValueError, match=r"unknown cue kind\(s\) \['tone'\]"):
        replace_cue_lines(cc.cue_text, tone="x")


def test_the_paper_kinds_render_exactly_the_paper_block():
    """Built from the kinds' renderers, the paper's three-kind block is byte-identical."""
    from dnia.cues.clip import clip_cues

    cc = clip_cues("LU_001", "So go, turn left.", WORDS, _series())
    assert cc.cue_text == (
        "Large loudness decrease: at time = 8.000 second\n"
        "Large pitch change: at time = 8.000 second\n"
        'Duration: "So go," => [0.000, 4.000] (4.00 seconds);\n'
        'Duration: "turn left." => [4.000, 12.000] (8.00 seconds);'
    )
    assert list(cc.cues_row()) == CUES.names == schema_of("cues").names
