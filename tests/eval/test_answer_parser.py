"""The strict answer parser of --scoring sample:K on a table of real and made-up answers."""

from __future__ import annotations

import pytest

from dnia.eval.answer_parser import normalise, parse_answer
from dnia.paths import sample_root
from dnia.root import open_root

#: The sample's first clip's five options (the prompts' "A: ..." lines).
CHOICES = tuple(open_root(sample_root()).records()[0].choices)

A, B, C, D, E = range(5)

TABLE: list[tuple[str, int | None]] = [
    # letters alone, as a one-token answer or a chat reply gives them
    (" A", A),
    ("A", A),
    ("B.", B),
    ("C:", C),
    ("D)", D),
    ("(E)", E),
    ("  (B)  ", B),
    ("Answer: A", A),
    ("answer: (C)", C),
    ("ANSWER:D.", D),
    # the echo the prompt's "B: text" layout invites, whole and cut short by the token cap
    (f"B: {CHOICES[B]}", B),
    (f" A: {CHOICES[A]}", A),
    ("E: Ask another person near you", E),
    ("B: Walk out of the elevator and turn", B),
    ("(D) walk OUT of the elevator,", D),
    (f"Answer: C. {CHOICES[C]}", C),
    # the option's text alone (normalised: case, whitespace, punctuation)
    (CHOICES[E], E),
    ("ask another person near you for direction.", E),
    (f"  {CHOICES[B].upper()}!", B),
    # the answer line is read; what follows it is not
    ("A\n\nThe speaker hesitates.", A),
    ("\n\nC: Walk out", C),
    # a letter and an echo that disagree
    (f"A: {CHOICES[E]}", None),
    ("E: Walk out of the elevator", None),
    ("B: Walk out of the elevator and turn right", None),  # B turns left
    # a cut option text alone: several options start so, and it is not exact
    ("Walk out of the elevator and turn right", None),
    ("Ask another person", None),
    # anything else
    ("", None),
    ("   \n ", None),
    ("a", None),
    ("F", None),
    ("AB", None),
    ("A or B", None),
    ("I'd go with A", None),
    ("A is wrong", None),
    ("The answer is B.", None),
    ("Answer:", None),
    ("B: ...", None),
    ("B: Walk out of the elevat", None),  # cut inside a word
    ("Choices:", None),
    ("<|im_end|>", None),
]


@pytest.mark.parametrize(("text", "expected"), TABLE)
def test_the_table(text: str, expected: int | None) -> None:
    assert parse_answer(text, CHOICES) == expected


def test_letters_are_read_against_the_options_as_shown() -> None:
    shown = CHOICES[1:4] + CHOICES[:1] + CHOICES[4:]  # rotation BCDAE
    assert parse_answer(f"D: {CHOICES[A]}", shown) == D
    assert parse_answer(f"A: {CHOICES[A]}", shown) is None
    assert parse_answer(CHOICES[B], shown) == A


def test_two_options_with_one_text_leave_that_text_unparsed() -> None:
    twins = ("Go left", "go left.", "Go right", "Stop", "Ask")
    assert parse_answer("Go left", twins) is None
    assert parse_answer("B: Go left", twins) == B


def test_normalise() -> None:
    assert normalise("  Turn right,   then LEFT.  ") == "turn right then left"
