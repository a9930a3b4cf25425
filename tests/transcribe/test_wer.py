"""dnia's one WER definition, on cases computed by hand."""

from __future__ import annotations

import pytest

from dnia.transcribe.wer import (
    HESITATIONS,
    hesitations_in,
    jiwer_transform,
    normalise_words,
    pooled_from_counts,
    pooled_wer,
    word_edits,
)
from dnia.vocabulary import FILLERS, PAPER_PROMPT


def test_the_hesitation_tokens_are_the_one_filler_list_and_the_papers_prompt() -> None:
    expected = ["um", "uh", "umm", "uhh", "uhm", "hmm", "hm", "mm", "er", "err", "erm", "ah"]
    assert sorted(HESITATIONS) == sorted([*expected, "ahh", "eh"])
    assert frozenset(FILLERS) == HESITATIONS
    assert PAPER_PROMPT == "Umm, let me think like, hmm... Okay, here's what I'm, like, thinking."
    assert hesitations_in(PAPER_PROMPT) == ["umm", "hmm"]


@pytest.mark.parametrize(
    ("text", "words"),
    [
        ("Hello, World!", ["hello", "world"]),
        ("GO   straight\tthen\nLEFT.", ["go", "straight", "then", "left"]),
        # Hyphens, slashes and dots are punctuation: they split words.
        ("left-hand side/door e.g.", ["left", "hand", "side", "door", "e", "g"]),
        # Apostrophes inside a word stay; at its edges they go.
        ("'til you're at the lab's door'", ["til", "you're", "at", "the", "lab's", "door"]),
        ("the 2nd floor, room 101", ["the", "2nd", "floor", "room", "101"]),
        ("Café über", ["café", "über"]),
        # Hesitations go whatever their case and punctuation; words that merely start so stay.
        ("Um, UH... hmm? Mm. er, erm ah eh umm uhh uhm hm", []),
        ("umbrella, ahead, her, them", ["umbrella", "ahead", "her", "them"]),
        ("", []),
        ("... -- !!", []),
    ],
)
def test_normalise_words(text: str, words: list[str]) -> None:
    assert normalise_words(text) == words


@pytest.mark.parametrize(
    ("reference", "hypothesis", "expected"),
    [
        ("turn left at the lab", "turn left at the lab", (0, 5)),
        # Case and punctuation are not errors.
        ("Turn left, at the lab.", "turn LEFT at the lab!", (0, 5)),
        ("turn left", "turn right", (1, 2)),  # one substitution
        ("go to the lab", "go the lab", (1, 4)),  # one deletion
        ("go to lab", "go to the lab", (1, 3)),  # one insertion
        ("the cat sat", "cat sat down", (2, 3)),  # a deletion and an insertion
        ("a b", "", (2, 2)),  # every reference word deleted
        ("", "a b", (2, 0)),  # no reference word: 2 insertions, WER undefined
        # Hesitations on either side are not errors.
        ("um go left", "go uh left", (0, 2)),
        ("Umm, go LEFT.", "go left", (0, 2)),
        ("go left", "Hmm, go, uh, left... erm", (0, 2)),
        # A hyphenated word is two words on both sides.
        ("the left-hand door", "the left hand door", (0, 4)),
        ("the left-hand door", "the lefthand door", (2, 4)),
    ],
)
def test_word_edits(reference: str, hypothesis: str, expected: tuple[int, int]) -> None:
    assert word_edits(reference, hypothesis) == expected


def test_word_edits_is_the_levenshtein_distance_of_a_known_pair() -> None:
    # kitten -> sitting, as words: k/s substitution, e/i substitution, g insertion = 3.
    ref = "k i t t e n"
    hyp = "s i t t i n g"
    assert word_edits(ref, hyp) == (3, 6)
    assert word_edits(hyp, ref) == (3, 7)


def test_pooling_sums_edits_and_reference_words_rather_than_averaging_rates() -> None:
    pairs = [("turn left", "turn right"), ("go straight ahead now", "go straight ahead now")]
    # 1 edit over 2 + 4 words, not the mean of 1/2 and 0/4.
    assert pooled_wer(pairs) == pytest.approx(1 / 6)
    assert pooled_from_counts([(1, 2), (0, 4)]) == pytest.approx(1 / 6)
    # A reference with no word adds its insertions to the edits, no words to the total.
    assert pooled_wer([*pairs, ("um", "a b c")]) == pytest.approx(4 / 6)


def test_pooling_refuses_references_without_a_word() -> None:
    with pytest.raises(ValueError, match="no word"):
        pooled_wer([("", "a"), ("uh, um", "b")])
    with pytest.raises(ValueError, match="no word"):
        pooled_wer([])


def test_hesitations_in_keeps_order_and_repeats_and_lowercases() -> None:
    text = "Um, turn left, uh... Hmm, no, UMM right. umbrella, uh"
    assert hesitations_in(text) == ["um", "uh", "hmm", "umm", "uh"]
    assert hesitations_in("go left") == []


def _levenshtein_reference(a: list[str], b: list[str]) -> int:
    """dnia's hand-written word edit distance before jiwer: the reference the jiwer WER must equal."""
    if len(a) < len(b):
        a, b = b, a
    prev = list(range(len(b) + 1))
    for i, x in enumerate(a, 1):
        cur = [i]
        for j, y in enumerate(b, 1):
            cur.append(min(prev[j] + 1, cur[j - 1] + 1, prev[j - 1] + (x != y)))
        prev = cur
    return prev[-1]


#: Every pair of the WER tests above plus made-up ones: hesitations, hyphens, reordering,
#: repeats, unicode, empty sides, long transcripts with several kinds of error at once.
_MADE_UP = [
    ("turn left at the lab", "lab the at left turn"),
    ("go go go to the the door", "go to the door door door"),
    ("Café über straße", "cafe uber strasse"),
    ("um, uh, hmm", "er erm ah"),
    ("", ""),
    ("the left-hand door, then the second-floor lab", "the left hand door then second floor lab"),
    ("don't turn 'til the lab's door", "dont turn til the labs door"),
    (
        "Walk out of the elevator and turn right at the reception desk. Go down the hallway "
        "past the copy room, and then I think the mail room is maybe the second door.",
        "um walk out of elevator and uh turn left at reception desk go down hallway past "
        "copy room and then i think mail room is maybe second or third door",
    ),
    ("a b c d e f g", "g f e d c b a"),
    ("one two three", "one two three four five six seven"),
]


def _every_pair() -> list[tuple[str, str]]:
    pairs = [(r, h) for r, h, _ in test_word_edits.pytestmark[0].args[1]]  # type: ignore[attr-defined]
    pairs += [("k i t t e n", "s i t t i n g"), ("s i t t i n g", "k i t t e n")]
    pairs += [("turn left", "turn right"), ("um", "a b c")]
    return pairs + _MADE_UP + [(h, r) for r, h in _MADE_UP]


@pytest.mark.parametrize(("reference", "hypothesis"), _every_pair())
def test_jiwer_wer_equals_dnias_previous_wer(reference: str, hypothesis: str) -> None:
    import jiwer

    ref, hyp = normalise_words(reference), normalise_words(hypothesis)
    expected = (_levenshtein_reference(ref, hyp), len(ref))
    assert word_edits(reference, hypothesis) == expected
    if ref:  # jiwer's own WER through dnia's transform, where it is defined
        t = jiwer_transform()
        got = jiwer.wer(reference, hypothesis, reference_transform=t, hypothesis_transform=t)
        assert got == pytest.approx(expected[0] / expected[1])


def test_pooled_wer_through_jiwer_equals_jiwers_corpus_wer() -> None:
    import jiwer

    pairs = [(r, h) for r, h in _MADE_UP if normalise_words(r) and normalise_words(h)]
    t = jiwer_transform()
    refs, hyps = [r for r, _ in pairs], [h for _, h in pairs]
    corpus = jiwer.wer(refs, hyps, reference_transform=t, hypothesis_transform=t)
    assert pooled_wer(pairs) == pytest.approx(corpus)
