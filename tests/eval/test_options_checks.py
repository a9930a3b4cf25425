"""Stage 1's answer parser, mechanical checks and warnings (dnia.eval.options.checks), and
the answer schema (dnia.eval.options.schema): pure functions, no model."""

from __future__ import annotations

import json

import pytest

from dnia.errors import DniaError
from dnia.eval.options.checks import (
    EXAMPLE_OPTIONS,
    AnswerRejected,
    OptionSet,
    a_overlap,
    check_options,
    normalise_fallback,
    option_warnings,
    parse_answer,
)
from dnia.eval.options.schema import options_schema, schema_sha256, token_budget
from dnia.sources import FALLBACK_OPTION

TEXT = "Go down the hall, um, turn left at the printer, and the lab is the second door"
GOOD = {
    "Reasoning": "'um' shows hesitation about the turn.",
    "Answer": {
        "A": "Go down the hall, turn left at the printer, the lab is the second door",
        "B": "Go down the hall, turn right at the printer, the lab is the second door",
        "C": "Go down the hall, turn left at the printer, the lab is the first door",
        "D": "Go down the hall, ask other people for further instruction",
        "E": FALLBACK_OPTION,
    },
}


def _set(**answer: str) -> OptionSet:
    return parse_answer(json.dumps({**GOOD, "Answer": {**GOOD["Answer"], **answer}}))


def test_a_good_answer_passes_and_reads_as_five_options() -> None:
    checked = check_options(parse_answer(json.dumps(GOOD)))
    assert checked.choices == tuple(GOOD["Answer"].values())
    assert checked.reasoning == GOOD["Reasoning"]
    assert option_warnings(checked, TEXT) == []


def test_text_around_the_json_is_ignored_and_whitespace_collapsed() -> None:
    answer = "Agent Response\n" + json.dumps(GOOD, indent=4).replace("Go down", "Go   down") + "\n"
    assert parse_answer(answer).choices[0].startswith("Go down the hall")


@pytest.mark.parametrize(
    ("text", "reason"),
    [
        ("no json here", "no '{'"),
        ('{"Reasoning": "x", "Answer": {"A": "a"', "not valid JSON"),
        ("[1, 2]", "no '{'"),
        ('{"Answer": {}}', 'no "Reasoning"'),
        ('{"Reasoning": "x", "Answer": "A"}', 'no "Answer" object'),
        ('{"Reasoning": "x", "Answer": {"A": "a", "B": 2}}', "no string for B, C, D, E"),
    ],
)
def test_what_is_not_the_schema_is_refused_with_its_reason(text: str, reason: str) -> None:
    with pytest.raises(AnswerRejected, match=reason):
        parse_answer(text)


def test_e_must_be_the_fallback_exactly_but_one_final_period_is_dropped() -> None:
    checked = check_options(_set(E=FALLBACK_OPTION + "."))
    assert checked.choices[-1] == FALLBACK_OPTION
    assert normalise_fallback("  Ask another person near you for direction .  ") == FALLBACK_OPTION
    for wrong in (
        "Ask another person for direction",
        "ask another person near you for direction",
        FALLBACK_OPTION + "..",
        FALLBACK_OPTION + " to the lab",
    ):
        with pytest.raises(AnswerRejected, match="option E is"):
            check_options(_set(E=wrong))


def test_empty_and_repeated_options_are_refused_naming_the_letters() -> None:
    with pytest.raises(AnswerRejected, match="option C is empty"):
        check_options(_set(C="   "))
    with pytest.raises(AnswerRejected, match="options A and D are the same"):
        check_options(_set(D=GOOD["Answer"]["A"].upper() + "."))


def test_an_extra_check_refuses_a_set_the_mechanical_checks_pass() -> None:
    opts = parse_answer(json.dumps(GOOD))
    with pytest.raises(AnswerRejected, match="no zebra"):
        check_options(opts, [lambda o: None if "zebra" in o.choices[0] else "no zebra in A"])
    assert check_options(opts, [lambda o: None]).choices == opts.choices


def test_warnings_are_what_the_checks_do_not_enforce() -> None:
    far = check_options(_set(A="Take the lift to the roof garden"))
    assert a_overlap("Take the lift to the roof garden", TEXT) < 0.5
    assert any(w.startswith("A shares 0%") for w in option_warnings(far, TEXT))
    again = check_options(_set(D="Ask another person near you for direction to the lab"))
    assert "D is the fallback option again" in option_warnings(again, TEXT)
    copied = check_options(_set(B=EXAMPLE_OPTIONS[1], C=EXAMPLE_OPTIONS[2]))
    assert any(
        "B, C copy the prompt's in-context example" in w for w in option_warnings(copied, TEXT)
    )
    cut = check_options(_set(B="x" * 40))
    assert "B reached the schema's 40 characters: probably cut" in option_warnings(
        cut, TEXT, max_chars=(600, 40)
    )
    assert "the reasoning is empty" in option_warnings(
        check_options(OptionSet("", far.choices)), TEXT
    )


def test_the_example_options_are_the_papers_four() -> None:
    assert EXAMPLE_OPTIONS[0] == "Go straight, take the second left"
    assert len(EXAMPLE_OPTIONS) == 4


def test_the_schema_is_the_papers_answer_with_lengths() -> None:
    schema = options_schema(reasoning_max_chars=100, option_max_chars=50)
    assert schema["required"] == ["Reasoning", "Answer"]
    assert schema["additionalProperties"] is False
    answer = schema["properties"]["Answer"]
    assert answer["required"] == list("ABCDE") and answer["additionalProperties"] is False
    assert answer["properties"]["E"] == {"type": "string", "minLength": 1, "maxLength": 50}
    assert schema["properties"]["Reasoning"]["maxLength"] == 100
    assert token_budget(schema) == 2 * (100 + 5 * 50) + 256  # no answer of the schema is cut
    pinned = options_schema(pin_fallback=True)
    assert pinned["properties"]["Answer"]["properties"]["E"]["enum"] == [FALLBACK_OPTION]
    assert schema_sha256(schema) != schema_sha256(pinned)
    with pytest.raises(DniaError, match="option_max_chars must be a positive"):
        options_schema(option_max_chars=0)
