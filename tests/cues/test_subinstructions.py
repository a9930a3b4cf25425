"""The sub-instruction cut: the paper's three examples exactly, and its invariants."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dnia.cues import split_sub_instructions, sub_instruction_spans

# The paper's in-context example (a prompt template, not a release row).
TOILET = "Go straight, and err, take the second left"


@pytest.mark.parametrize("which", ["cafeteria", "lab_b", "lab_b_attacked"])
def test_paper_examples_cut_exactly(which, request):
    ex = request.getfixturevalue(which)
    expected = [d["text"] for d in ex.durations()]
    assert len(expected) == 8
    assert split_sub_instructions(ex.transcript) == expected


def test_in_context_example_keeps_the_filler_with_its_instruction():
    # The paper's block shows "Go straight." and "and err, take the second left".
    assert split_sub_instructions(TOILET) == ["Go straight,", "and err, take the second left"]


def test_conjunctions_and_clause_marks():
    assert split_sub_instructions("turn left or the second right but not the third") == [
        "turn left",
        "or the second right",
        "but not the third",
    ]
    # A mark before a closing quote or bracket still ends a piece; "and" after a comma
    # starts the next piece without an empty one between.
    assert split_sub_instructions('he said "go left." then, and stop') == [
        'he said "go left."',
        "then, and stop",
    ]
    assert split_sub_instructions("Go straight.   And   then stop") == [
        "Go straight.",
        "And then stop",
    ]


def test_filler_only_pieces_join_their_neighbour():
    assert split_sub_instructions("um, uh, go left") == ["um, uh, go left"]
    assert split_sub_instructions("go left and, um,") == ["go left and, um,"]
    assert split_sub_instructions("uh um") == ["uh um"]


def test_empty_and_bad_input():
    assert split_sub_instructions("") == []
    assert split_sub_instructions("   \n ") == []
    with pytest.raises(TypeError):
        split_sub_instructions(None)  # type: ignore[arg-type]


words = st.lists(
    st.one_of(
        st.sampled_from(
            ["and", "And", "or", "but", "um,", "err", "so", "left.", "A,", "B?", '"x."']
        ),
        st.text(
            alphabet=st.characters(blacklist_categories=["Zs", "Cc", "Zl", "Zp"]),
            min_size=1,
            max_size=6,
        ),
    ),
    max_size=40,
)


@settings(deadline=None)  # a shared CI machine can stall any one example
@given(words, st.sampled_from([" ", "  ", "\n", "\t "]))
def test_pieces_join_back_to_the_normalised_text(ws, sep):
    text = sep.join(ws)
    pieces = split_sub_instructions(text)
    assert " ".join(pieces) == " ".join(text.split())
    assert all(p.strip() == p and p for p in pieces)
    spans = sub_instruction_spans(text)
    assert [b for _, b in spans[:-1]] == [a for a, _ in spans[1:]]
    if spans:
        assert spans[0][0] == 0 and spans[-1][1] == len(text.split())
