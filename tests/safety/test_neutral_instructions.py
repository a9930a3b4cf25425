"""The listening study's default instructions are neutral, and say how an answer is given.

The paper's instructions "emphasized careful listening and unbiased
selection, with a constraint of a maximum of one minute per clip", and its
listeners chose "the most accurate and efficient answer".  dnia's earlier
default added "judging by what you hear: the words and also how they are
said" and '"ask another person" is a fine answer', which push votes toward
E and toward tone: the very quantity the study measures.  That text is now
the example ``docs/instructions-cue-aware.txt``.  The "Keys" line follows
the ``confirm`` setting, which every vote stores with its other settings.
"""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from dnia.annotate.study import DEFAULT_INSTRUCTIONS, StudySettings
from dnia.labels import text_sha256
from tests.synth import REPO

CUE_AWARE = REPO / "docs" / "instructions-cue-aware.txt"

#: Phrases that point a listener at one option or at one kind of evidence (lower case).
NUDGES = (
    "how they are said",
    "how it is said",
    "the words and",
    "ask another",
    "another person",
    "fine answer",
    "sound sure",
    "not sound",
    "tone",
    "pitch",
    "hesitat",
    "confident",
    "uncertain",
    "trust",
)


def shown(settings: StudySettings) -> str:
    """The instructions as a listener reads them, lower case, one space between words."""
    return " ".join(settings.instruction_paragraphs()).lower()


@pytest.mark.parametrize("confirm", [True, False])
@pytest.mark.parametrize("limit", [60.0, 45.0, None])
def test_the_default_text_nudges_toward_no_option_and_no_cue(
    confirm: bool, limit: float | None
) -> None:
    text = shown(StudySettings(confirm=confirm, time_limit_s=limit))
    found = [n for n in NUDGES if n in text]
    assert found == [], f"the default instructions nudge the listener: {found}"
    assert "option e" not in text and '"e"' not in text  # no option singled out


@pytest.mark.parametrize("confirm", [True, False])
def test_the_default_text_says_the_papers_points(confirm: bool) -> None:
    text = shown(StudySettings(confirm=confirm))
    for point in (
        "listen carefully",
        "the whole instruction",
        "most accurate and efficient next step",
        "without bias",
        "order of the options means nothing",
        "60 seconds per clip",
    ):
        assert point in text, point
    assert "there is no time limit" in shown(StudySettings(time_limit_s=None))
    assert "{" not in text and "}" not in text  # every placeholder filled


def test_the_keys_line_follows_the_confirm_setting() -> None:
    with_confirm = StudySettings(confirm=True).instruction_paragraphs()
    without = StudySettings(confirm=False).instruction_paragraphs()
    keys_on = next(p for p in with_confirm if p.startswith("Click an option"))
    keys_off = next(p for p in without if p.startswith("Click an option"))
    assert "1 to 5 select an option, Enter confirms it" in keys_on and "Confirm" in keys_on
    assert "Enter" not in keys_off and "Confirm" not in keys_off
    assert "saved at once" in keys_off
    # The served text differs, so its sha256 (stored with every vote) tells the two apart too.
    assert text_sha256("\n\n".join(with_confirm)) != text_sha256("\n\n".join(without))


def test_stored_settings_keep_confirm_and_drop_the_text() -> None:
    on, off = StudySettings().stored(), StudySettings(confirm=False).stored()
    assert on["confirm"] is True and off["confirm"] is False
    assert "instructions" not in on
    assert {k: v for k, v in on.items() if k != "confirm"} == {
        k: v for k, v in off.items() if k != "confirm"
    }
    json.dumps(on)  # stored as JSON with the vote


def test_the_cue_aware_example_is_the_earlier_text_with_its_keys_filled() -> None:
    text = CUE_AWARE.read_text(encoding="utf-8")
    assert "how they are said" in text and '"ask another person" is a fine answer' in text
    assert "how they are said" not in DEFAULT_INSTRUCTIONS
    paragraphs = StudySettings(instructions=text, confirm=True).instruction_paragraphs()
    joined = " ".join(paragraphs)
    assert "Enter confirms it" in joined and "60 seconds per clip" in joined
    assert "{" not in joined
    assert len(paragraphs) == 5


def test_serve_help_names_the_confirm_option_and_the_example() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "dnia.cli", "annotate", "serve", "--help"],
        capture_output=True,
        text=True,
        cwd=REPO,
        check=True,
    ).stdout
    flat = " ".join(out.split())
    assert "--confirm / --no-confirm" in flat and "[default: confirm]" in flat
    assert "docs/instructions-cue-aware.txt" in flat
    assert "neutral" in flat and "close to the paper's]" not in flat
