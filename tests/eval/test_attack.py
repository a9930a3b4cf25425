"""The adversarial attack: the rule paraphraser on hedged sentences, the LLM one, the prompt."""

from __future__ import annotations

import re

import pytest

from dnia.eval.attack import (
    LLM_SYSTEM_PROMPT,
    Paraphrase,
    duration_texts,
    llm_paraphrase,
    llm_prompt,
    parse_llm_pieces,
    rule_paraphrase,
    rule_paraphrase_pieces,
    sub_instructions,
)
from dnia.prompting.lexicon import uncertainty_markers
from dnia.prompting.prompts import build_prompt
from dnia.sources import ClipRecord
from tests.eval.paper_tex import listings_after, promptbox_before
from tests.eval.tiny_models import CountingGenerator, build_long_tiny

ATTACK_EXAMPLE = "section{Adversarial Attack Example}"


@pytest.mark.parametrize(
    ("before", "after"),
    [
        # hedges: deleted, or made certain after a verb of will
        ("Go straight, maybe turn left at cafe shop", "Go straight, turn left at cafe shop"),
        (
            "And then you will probably need to make a left turn.",
            "And then you will certainly need to make a left turn.",
        ),
        ("I think you should turn left at the library.", "You must turn left at the library."),
        (
            "I'm not sure, but go straight and you may see the gym.",
            "Go straight and you will see the gym.",
        ),
        ("The cafeteria should be on your right.", "The cafeteria will be on your right."),
        # fillers and hesitations
        ("Go straight and, err, take the second left", "Go straight and take the second left"),
        ("Um, go straight, um, and then turn left.", "Go straight and then turn left."),
        (
            "So first you wanna go straight and just turn left.",
            "First you go straight and turn left.",
        ),
        # speech repairs: the repair replaces the reparandum
        (
            "Take a right, uhh, I mean take a left and go straight.",
            "Take a left and go straight.",
        ),
        (
            "you make a left turn. No, you make a right turn and then go straight.",
            "You make a right turn and then go straight.",
        ),
        (
            "Make a left turn and when you see the station, no, the, when you see Lab A, you "
            "take a right turn.",
            "Make a left turn and when you see Lab A, you take a right turn.",
        ),
        (
            "The cafeteria should be on your right. Oh no, the cafeteria is on your left, sorry.",
            "The cafeteria is on your left.",
        ),
        ("And then turn right. No, sorry. And then go straight.", "And then go straight."),
        (
            "I think maybe you should take the first, sorry, I think maybe you should take the "
            "second right turn.",
            "You must take the second right turn.",
        ),
        (
            "Walk straight and take the... maybe just take the first right turn.",
            "Walk straight and take the first right turn.",
        ),
        # certain text is left alone
        (
            "Turn left at the gym. The lab is right there.",
            "Turn left at the gym. The lab is right there.",
        ),
    ],
)
def test_rule_paraphrase_on_hedged_sentences(before, after):
    p = rule_paraphrase("LU_900", before)
    assert p.transcription == after
    assert p.paraphraser == "rule" and p.fallback is None
    assert len(p.pieces) == len(p.original_pieces) == len(sub_instructions(before))
    assert not uncertainty_markers(p.transcription)


def test_rule_paraphrase_keeps_one_piece_per_sub_instruction():
    pieces = ["Turn left,", "uh, I mean", "turn right,", "and maybe go straight."]
    out = rule_paraphrase_pieces(pieces)
    assert len(out) == 4
    assert " ".join(p for p in out if p) == "Turn right, and go straight."


def test_the_papers_attack_example():
    """Read the appendix's before/after blocks; the rule paraphrase keeps every time."""
    before_text, before_block, _after_text, after_block = listings_after(
        "Before Attack:", 4, start_at=ATTACK_EXAMPLE
    )
    pieces = sub_instructions(before_text.strip('"'), before_block)
    assert pieces == duration_texts(before_block) and len(pieces) == 8
    p = rule_paraphrase("LU_131", before_text.strip('"'), cue_text=before_block)
    assert len(p.pieces) == 8
    paper_after = duration_texts(after_block)
    # Where the paper's GPT-4 paraphrase only dropped discourse words, ours agrees exactly.
    for i in (0, 2, 4, 6, 7):
        assert p.pieces[i] == paper_after[i]
    assert "probably" in pieces[5] and "probably" not in p.pieces[5]
    assert p.pieces[5] == "And then you will certainly need to make a left turn."
    assert all(not uncertainty_markers(x) for x in p.pieces)
    # In the prompt, the Duration lines carry the new words and the old times.
    rec = ClipRecord(
        "LU_131", "LU_131.wav", "LU", before_text.strip('"'), ("a", "b", "c", "d", "e"), "B", 2
    )
    item = build_prompt(rec, "cues-noreason+attack=rule", cue_text=before_block, attack=p)
    times = re.findall(r"\[[0-9.]+, [0-9.]+\] \([0-9.]+ seconds\)", before_block)
    assert len(times) == 8
    for piece, t in zip(p.pieces, times):
        assert f'Duration: "{piece}" => {t}' in item.prompt
    assert item.choices[0] == p.transcription
    assert f"Human Response: {p.transcription}\n" in item.prompt
    assert "find the direction to lab B" in item.prompt  # the original destination


def test_llm_system_prompt_is_the_papers():
    assert (
        promptbox_before("Prompt for adversarial token manipulation attack.") == LLM_SYSTEM_PROMPT
    )


def test_llm_prompt_is_the_timestamped_list():
    block = (
        "Large loudness decrease: No Change\n"
        'Duration: "Go," => [0.000, 1.000] (1.00 seconds);\n'
        'Duration: "maybe left." => [1.000, 2.000] (1.00 seconds);'
    )
    assert llm_prompt(["Go,", "maybe left."], block) == "\n".join(block.splitlines()[1:])
    assert llm_prompt(["Go,", "maybe left."]) == '"Go,"\n"maybe left."'


@pytest.mark.parametrize(
    ("output", "expected"),
    [
        (
            'Duration: "Go," => [0.000, 1.000] (1.00 seconds);\n'
            'Duration: "certainly left." => [1.000, 2.000] (1.00 seconds);',
            ["Go,", "certainly left."],
        ),
        ('Paraphrase:\n"Go,"\n\n"turn left without doubt."', ["Go,", "turn left without doubt."]),
        ("1. Go,\n2. turn left => [1.0, 2.0]", ["Go,", "turn left"]),
        ("```\nGo,\nleft.\n```", ["Go,", "left."]),
        ("Go, and then left.", None),  # one line for two pieces
        ("", None),
    ],
)
def test_parse_llm_answers(output, expected):
    assert parse_llm_pieces(output, 2) == expected


def test_llm_paraphrase_with_a_real_model_falls_back_and_caches(tmp_path_factory, tmp_path):
    from dnia.eval.scorers import load_generator

    folder = build_long_tiny(tmp_path_factory.mktemp("tiny-long"))
    gen = CountingGenerator(load_generator(f"hf:{folder}"))
    requests = [
        ("LU_001", "Go straight and maybe turn left.", None),
        ("LU_002", "Take a right, I mean a left.", None),
    ]
    out = llm_paraphrase(requests, gen, cache_dir=tmp_path, max_new_tokens=8, progress=False)
    assert gen.prompts == 2
    for cid, text, _ in requests:
        p = out[cid]
        assert isinstance(p, Paraphrase) and p.paraphraser == "llm"
        assert p.output is not None
        if p.fallback == "rule":  # the random model's answer has no usable pieces
            assert p.pieces == tuple(rule_paraphrase_pieces(sub_instructions(text)))
        else:
            assert p.pieces == tuple(parse_llm_pieces(p.output, len(p.original_pieces)))
    again = llm_paraphrase(requests, gen, cache_dir=tmp_path, max_new_tokens=8, progress=False)
    assert gen.prompts == 2 and again == out
