"""The paper's choice-selection prompts: verbatim shapes, the goal sentence, cue subsets."""

from __future__ import annotations

import pytest

from dnia.cues.text import filter_cue_text
from dnia.errors import DniaError
from dnia.prompting.destination import FALLBACK, destination
from dnia.prompting.modes import parse_mode
from dnia.prompting.prompts import (
    JOIN,
    PREFIX,
    SCORING_SHAPES,
    SCORING_SYSTEM_PROMPT,
    build_prompt,
    build_prompts,
    paper_form,
    prompt_sha256,
    render_choices,
    replace_duration_texts,
)
from dnia.sources import ClipRecord, read_annotation
from tests.eval.paper_tex import listings_after, promptbox_before

CAFETERIA_AT = "Transcription, Reasoning, and Affective Cue}"


def record(transcription: str = "Go straight and maybe you will see the library.", **kw):
    fields = dict(
        clip_id="LU_001",
        audio_name="LU_001.wav",
        uncertainty="LU",
        transcription=transcription,
        choices=(
            "Go straight and turn left at the library",
            "Go straight and ask other people for further instruction",
            "Go straight and turn right at the library",
            "Go straight, at the library ask another person for detailed guidance",
            "Ask another person near you for direction",
        ),
        answer="B",
        row=2,
    )
    fields.update(kw)
    return ClipRecord(**fields)


# --- verbatim against the paper ----------------------------------------------------------


@pytest.mark.parametrize(
    ("base", "caption"),
    [
        ("transcript", "Prompt for selecting an answer from choices with transcription only."),
        (
            "reasoning",
            "Prompt for selecting answers from choices with transcription and reasoning.",
        ),
        (
            "cues",
            "Prompt for selecting an answer from choices with transcription, reasoning, and "
            "affective cue.",
        ),
    ],
)
def test_shapes_are_the_papers_boxes(base, caption):
    assert paper_form(base) == promptbox_before(caption)


def test_system_prompt_is_the_papers():
    assert (
        promptbox_before("System Prompt for selecting an answer from choices.")
        == SCORING_SYSTEM_PROMPT
    )


def test_cues_noreason_is_the_cue_shape_without_its_reasoning_paragraph():
    cues = list(SCORING_SHAPES["cues"])
    i = cues.index("Reasoning is: {reasoning}")
    del cues[i : i + 2]
    assert tuple(cues) == SCORING_SHAPES["cues-noreason"]


def test_cafeteria_example_renders_like_the_appendix():
    """The appendix's third example, read from the .tex, rendered in full."""
    transcript, cue_block, reasoning, choices_block = listings_after(
        "Example Output", 4, start_at=CAFETERIA_AT
    )
    transcript = transcript.strip('"')
    choices = tuple(line.split(": ", 1)[1] for line in choices_block.splitlines())
    rec = record(transcript, choices=choices, uncertainty="VU", clip_id="VU_000")
    item = build_prompt(rec, "cues", cue_text=cue_block, reasoning=reasoning)
    expected = (
        SCORING_SYSTEM_PROMPT
        + "\n\n"
        + f"Human Response: {transcript}\n\n"
        + f"Human Affective Cue:\n{cue_block}\n\n"
        + "Your goal is to find the direction to the cafeteria\n\n"
        + f"Reasoning is: {reasoning}\n\n"
        + "Question: where should you go next?\n\n"
        + f"Choices:\n{choices_block}\n"
        + "Answer:"
    )
    assert item.prompt == expected
    assert item.prompt.endswith("Answer:")  # the next token is " A" .. " E"
    assert item.prefix == PREFIX and item.prompt.startswith(item.prefix)
    assert item.mode == "cues" and item.uncertainty == "VU"


def test_transcript_prompt_layout():
    item = build_prompt(record(), "transcript")
    assert item.prompt == (
        SCORING_SYSTEM_PROMPT
        + JOIN
        + "Human Response: Go straight and maybe you will see the library.\n"
        + "\n"
        + "Your goal is to find the direction to the library\n"
        + "Question: where should you go next?\n"
        + "\n"
        + "Choices:\n"
        + render_choices(record().choices)
        + "\nAnswer:"
    )
    assert item.prompt[len(PREFIX)] == " "  # the prefix ends at a token boundary
    assert item.transcription == record().transcription
    assert item.choices == record().choices


def test_choices_block():
    assert render_choices(["a", "b  c", "d", "e", "f"]) == "A: a\nB: b c\nC: d\nD: e\nE: f"
    with pytest.raises(DniaError, match="five choices"):
        render_choices(["a", "b"])


# --- the goal sentence -----------------------------------------------------------------


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("Go straight and turn left, and then you will see the cafeteria.", "the cafeteria"),
        (
            "When you see the washroom, turn right. You will see the lab is on your right.",
            "the lab",
        ),
        ("Take the second left and Lab B should be on your left.", "Lab B"),
        ("To get to the mail room, turn left at the gym and go straight.", "the mail room"),
        ("Go past the gym and you'll reach the piano room", "the piano room"),
        ("Turn left. The art studio is on your right.", "the art studio"),
        ("Go down the hall and you will reach the end of the hall.", FALLBACK),  # a route feature
        ("Turn left, then right, then left again.", FALLBACK),
        ("Go straight and the destination will be on your left.", FALLBACK),
        ("Walk on and then turn right to the library.", "the library"),
        ("maybe turn right and the left B should be on your left", "the left B"),  # ASR kept
    ],
)
def test_destination_rule(text, expected):
    assert destination(text) == expected


def test_destination_fallback_is_configurable():
    assert destination("Turn left.", fallback="your goal") == "your goal"


def test_destination_found_in_most_release_rows(shared_dnia):
    records = read_annotation(shared_dnia / "annotation.csv")
    found = [destination(r.transcription) for r in records]
    named = sum(d != FALLBACK for d in found)
    cafeteria = sum(d.lower() == "the cafeteria" for d in found)
    assert named >= 350, named
    assert cafeteria >= 150, cafeteria


def test_attack_keeps_the_original_destination():
    rec = record("Go straight and maybe you will see the library.")

    class P:
        paraphraser = "rule"
        transcription = "Go straight and you will certainly see the hall."
        pieces = (transcription,)

    item = build_prompt(rec, "transcript+attack=rule", attack=P())
    assert "find the direction to the library" in item.prompt
    assert "Human Response: Go straight and you will certainly see the hall." in item.prompt
    assert item.choices[0] == P.transcription and item.choices[1:] == rec.choices[1:]
    assert f"A: {P.transcription}\nB: " in item.prompt


# --- cue blocks and ablation subsets --------------------------------------------------------

BLOCK = (
    "Large loudness decrease: at time = 17.000 second\n"
    "Large pitch change: at time = 23.000 second\n"
    'Duration: "So go," => [0.000, 4.880] (4.88 seconds);\n'
    'Duration: "turn left." => [4.880, 8.680] (3.80 seconds);'
)


@pytest.mark.parametrize(
    ("cues", "kept"),
    [
        (("pitch",), [1]),
        (("loudness",), [0]),
        (("duration",), [2, 3]),
        (("pitch", "loudness"), [0, 1]),
        (("pitch", "duration"), [1, 2, 3]),
        (("loudness", "duration"), [0, 2, 3]),
        (("pitch", "loudness", "duration"), [0, 1, 2, 3]),
    ],
)
def test_cue_subsets_keep_their_lines(cues, kept):
    lines = BLOCK.splitlines()
    assert filter_cue_text(BLOCK, cues) == "\n".join(lines[i] for i in kept)
    item = build_prompt(record(), parse_mode(f"cues-noreason[{','.join(cues)}]"), cue_text=BLOCK)
    assert "Human Affective Cue:\n" + "\n".join(lines[i] for i in kept) + "\n\n" in item.prompt
    for i in set(range(4)) - set(kept):
        assert lines[i] not in item.prompt
    assert "Reasoning is:" not in item.prompt


def test_duration_texts_replaced_in_order():
    out = replace_duration_texts(BLOCK, ["Go,", "turn left."])
    assert 'Duration: "Go," => [0.000, 4.880] (4.88 seconds);' in out
    assert out.splitlines()[:2] == BLOCK.splitlines()[:2]
    with pytest.raises(ValueError, match="2 Duration lines but the paraphrase 1"):
        replace_duration_texts(BLOCK, ["one"])


def test_missing_inputs_name_the_clip_and_the_fix():
    with pytest.raises(DniaError, match=r"LU_001.*dnia precompute-cues ROOT"):
        build_prompts([record()], "cues-noreason")
    with pytest.raises(DniaError, match=r"LU_001.*needs a reasoning"):
        build_prompts([record()], "reasoning")
    with pytest.raises(DniaError, match=r"LU_001.*rule paraphrase"):
        build_prompts([record()], "transcript+attack=rule")
    with pytest.raises(DniaError, match="unknown mode"):
        build_prompts([record()], "transcript,bogus")


def test_build_prompts_order_keys_and_rows(shared_dnia):
    records = read_annotation(shared_dnia / "annotation.csv")[:3]
    rows = [
        {
            "clip_id": r.clip_id,
            "transcription": r.transcription,
            "choices": list(r.choices),
            "uncertainty": r.uncertainty,
        }
        for r in records
    ]
    reasonings = {r.clip_id: f"why {r.clip_id}" for r in records}
    reasonings[(records[0].clip_id, "cues")] = "cue-specific"
    cue_texts = {r.clip_id: BLOCK for r in records}
    items = build_prompts(rows, "transcript,cues", cue_texts=cue_texts, reasonings=reasonings)
    assert [(i.mode, i.clip_id) for i in items] == [
        (m, r.clip_id) for m in ("transcript", "cues") for r in records
    ]
    assert "Reasoning is: cue-specific" in items[3].prompt
    assert f"Reasoning is: why {records[1].clip_id}" in items[4].prompt
    # records and clips-table rows give the same prompts
    again = build_prompts(records, "transcript")
    assert [i.prompt for i in again] == [i.prompt for i in items[:3]]
    assert len({prompt_sha256(i.prompt) for i in items}) == len(items)


def test_all_release_rows_render_in_transcript_mode(shared_dnia):
    records = read_annotation(shared_dnia / "annotation.csv")
    items = build_prompts(records, "transcript")
    assert len(items) == 500
    for item, rec in zip(items, records):
        assert item.prompt.startswith(PREFIX)
        assert item.prompt.endswith("\nE: " + rec.choices[4] + "\nAnswer:")
        assert f"Human Response: {rec.transcription}\n" in item.prompt
