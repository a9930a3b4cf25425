"""``dnia.eval.scorers.hf.json_decoder.JsonConstraint``: lm-format-enforcer as dnia configures it.

With SmolLM2-135M-Instruct's real tokenizer (its ``clean_up_tokenization_spaces``
is on), token by token, the way ``model.generate`` calls ``prefix_allowed_tokens_fn``.
Each test is a bug of lm-format-enforcer 0.11 that let answers out as invalid
JSON until dnia worked around it.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dnia.eval.options.schema import options_schema
from dnia.eval.scorers.hf.json_decoder import (
    MAX_CONSECUTIVE_WHITESPACES,
    decode_as_generated,
    json_string_alphabet,
    whole_token,
)

pytest.importorskip(
    "lmformatenforcer", reason="constrained decoding needs pip install 'dnia[eval]'"
)

SCHEMA = options_schema(reasoning_max_chars=300, option_max_chars=120)


@pytest.fixture(scope="module")
def tokenizer(smollm2_folder: Path):
    from transformers import AutoTokenizer

    return AutoTokenizer.from_pretrained(smollm2_folder)


@pytest.fixture(scope="module")
def constraint(tokenizer):
    from dnia.eval.scorers.hf.json_decoder import JsonConstraint

    return JsonConstraint(tokenizer)


def _walk(constraint, tokenizer, text: str):
    """Feed ``text``'s tokens one at a time; the allowed ids after the last (None if refused)."""
    import torch

    fn = constraint.prefix_fn(SCHEMA)
    seq = torch.tensor(tokenizer("Answer in JSON.", add_special_tokens=False)["input_ids"])
    allowed = fn(0, seq)
    for token in tokenizer(text, add_special_tokens=False)["input_ids"]:
        if token not in allowed:
            return None
        seq = torch.cat([seq, torch.tensor([token])])
        allowed = fn(0, seq)
    return set(allowed)


def _texts(tokenizer, ids) -> set[str]:
    return {tokenizer.decode([i]) for i in ids}


def test_a_space_before_a_comma_keeps_the_document_open(constraint, tokenizer) -> None:
    # With the tokenizer's clean-up of spaces, '"The" ,"' was read as '"The","': the
    # enforcer lost its place and allowed only the end of the answer after the comma.
    assert tokenizer.clean_up_tokenization_spaces
    allowed = _walk(constraint, tokenizer, '{"Reasoning": "The" ,"')
    assert allowed is not None
    assert tokenizer.eos_token_id not in allowed
    assert "A" in _texts(tokenizer, allowed) and "Answer" in _texts(tokenizer, allowed)


def test_a_whole_answer_with_odd_spacing_is_accepted_and_ends(constraint, tokenizer) -> None:
    doc = (
        '{"Reasoning": "He is not sure , so ask ." , "Answer": {"A": "Go left ." , '
        '"B": "Go right !", "C": "Wait ?", "D": "Don \'t go", '
        '"E": "Ask another person near you for direction"} }'
    )
    allowed = _walk(constraint, tokenizer, doc)
    assert allowed is not None and tokenizer.eos_token_id in allowed
    ids = tokenizer(doc, add_special_tokens=False)["input_ids"]
    assert decode_as_generated(tokenizer, ids) == doc  # what the decoder checked is the text
    json.loads(decode_as_generated(tokenizer, ids))


def test_keys_come_in_order_and_whitespace_runs_are_capped(constraint, tokenizer) -> None:
    texts = _texts(tokenizer, _walk(constraint, tokenizer, '{"'))
    assert "Reason" in texts and "Answer" not in texts and "A" not in texts
    run = "{" + " " * MAX_CONSECUTIVE_WHITESPACES
    assert all(t.strip() for t in _texts(tokenizer, _walk(constraint, tokenizer, run)))


def test_no_raw_control_character_or_partial_character_enters_a_string(
    constraint, tokenizer
) -> None:
    allowed = _walk(constraint, tokenizer, '{"Reasoning": "Go')
    texts = _texts(tokenizer, allowed - {tokenizer.eos_token_id})
    assert texts and all(whole_token(t) for t in texts)
    assert not any("\t" in t or "\ufffd" in t for t in texts)


def test_whole_token_and_the_string_alphabet() -> None:
    assert whole_token(" left") and whole_token("\n") and whole_token("\r\n")
    assert not whole_token("\t") and not whole_token("a\x07") and not whole_token("\ufffd")
    assert json_string_alphabet("ab\tc\nb") == "abc"
