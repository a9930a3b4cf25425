"""Baselines: exact label-table counts on the full release, seeded randomness, finite log-probs."""

from __future__ import annotations

import math
from collections import Counter
from pathlib import Path

import pytest

from dnia.errors import DniaError
from dnia.eval.scorers import load_generator, load_scorer, parse_spec
from dnia.eval.scorers.baseline import FLOOR, help_seeking_index, log_distribution
from dnia.prompting.item import PromptItem
from dnia.sources import read_annotation
from dnia.vocabulary import LETTERS
from tests.synth import choices_text


def _items(records, mode="transcript"):
    return [
        PromptItem(
            clip_id=r.clip_id,
            mode=mode,
            prompt=r.transcription,
            transcription=r.transcription,
            choices=tuple(r.choices),
            uncertainty=r.uncertainty,
        )
        for r in records
    ]


def _wins(records, logprobs):
    """Matches of pick (argmax) with the human label, overall and per LU/VU."""
    wins: Counter[str] = Counter()
    for record, lp in zip(records, logprobs):
        pick = max(range(5), key=lambda i: lp[i])
        if pick == record.label:
            wins["all"] += 1
            wins[record.uncertainty] += 1
    return wins


@pytest.fixture(scope="module")
def release_records(shared_dnia: Path):
    return read_annotation(shared_dnia / "annotation.csv")


# The paper's Table "Human Choices Distribution" (Total, LU, VU per letter).
PAPER_TABLE = {
    "A": (66, 40, 26),
    "B": (154, 90, 64),
    "C": (95, 52, 43),
    "D": (96, 53, 43),
    "E": (89, 50, 39),
}


@pytest.mark.parametrize("letter", LETTERS)
def test_always_letter_wins_exactly_the_paper_label_counts(release_records, letter):
    scorer = load_scorer(f"baseline:always-{letter}")
    logprobs = scorer.score(_items(release_records))
    assert len(logprobs) == len(release_records) == 500
    wins = _wins(release_records, logprobs)
    total, lu, vu = PAPER_TABLE[letter]
    assert (wins["all"], wins["LU"], wins["VU"]) == (total, lu, vu)


def test_prior_uses_the_labels_and_picks_the_majority(release_records):
    scorer = load_scorer("baseline:prior", records=release_records)
    ident = scorer.identity()
    assert ident["uses_labels"] is True
    assert ident["prior_counts"] == {k: v[0] for k, v in PAPER_TABLE.items()}
    logprobs = scorer.score(_items(release_records))
    probs = [math.exp(x) for x in logprobs[0]]
    assert probs == pytest.approx([v[0] / 500 for v in PAPER_TABLE.values()], abs=1e-9)
    assert _wins(release_records, logprobs)["all"] == 154  # B, the most frequent label


def test_prior_without_records_is_a_clear_error():
    with pytest.raises(DniaError, match="records"):
        load_scorer("baseline:prior")


def test_every_baseline_returns_finite_normalised_logprobs(release_records):
    items = _items(release_records[:40])
    for name in ("always-C", "random", "prior"):
        scorer = load_scorer(f"baseline:{name}", records=release_records)
        for lp in scorer.score(items):
            assert len(lp) == 5
            assert all(math.isfinite(x) for x in lp)
            assert sum(math.exp(x) for x in lp) == pytest.approx(1.0, abs=1e-12)
            assert min(math.exp(x) for x in lp) >= FLOOR * (1 - 1e-9)


def test_random_is_seeded_and_independent_of_order_and_batching(release_records):
    items = _items(release_records)
    a = load_scorer("baseline:random", seed=7).score(items)
    again = load_scorer("baseline:random", seed=7)
    b = again.score(items[250:]) + again.score(items[:250])
    assert a == b[250:] + b[:250]
    other = load_scorer("baseline:random", seed=8).score(items)
    assert a != other
    picks = Counter(max(range(5), key=lambda i: lp[i]) for lp in a)
    # 500 uniform draws: every letter appears, none dominates.
    assert set(picks) == set(range(5)) and max(picks.values()) < 150
    # The mode is part of the draw: another mode draws independently.
    c = load_scorer("baseline:random", seed=7).score(_items(release_records, mode="cues"))
    assert a != c


def test_help_seeking_option_rule():
    asks = ["go left", "go left and ask other people", "go right", "ask someone", "Ask another"]
    assert help_seeking_index(asks) == 1
    assert help_seeking_index(["a", "b", "c", "d", "Ask another person near you"]) == 4
    opts = choices_text().split("\n")
    assert help_seeking_index([o.split(": ", 1)[1] for o in opts]) == 1


def test_log_distribution_floors_zero_mass():
    lp = log_distribution([0, 3, 1, 0, 0], floor=1e-4)
    p = [math.exp(x) for x in lp]
    assert p[0] == pytest.approx(1e-4) and p[3] == pytest.approx(1e-4)
    assert p[1] / p[2] == pytest.approx(3.0)
    assert sum(p) == pytest.approx(1.0)


@pytest.mark.parametrize(
    ("spec", "message"),
    [
        ("always-A", "BACKEND:NAME"),
        ("gpt:foo", "unknown backend"),
        ("baseline:", "names no model"),
        ("baseline:always-F", "unknown baseline"),
    ],
)
def test_bad_specs_are_one_line_errors(spec, message):
    with pytest.raises(DniaError, match=message) as info:
        load_scorer(spec)
    assert "\n" not in str(info.value)


def test_options_are_checked_per_backend():
    with pytest.raises(DniaError, match="dtype"):
        load_scorer("baseline:always-A", dtype="bfloat16")
    # None means "not set" and records is accepted by every backend.
    assert load_scorer("baseline:always-A", dtype=None, records=[]).spec == "baseline:always-A"
    with pytest.raises(DniaError, match="do not generate"):
        load_generator("baseline:always-A")
    assert parse_spec(" HF : smollm2 ") == ("hf", "smollm2")


def test_keyword_picks_the_help_seeking_option_when_the_transcript_hedges():
    scorer = load_scorer("baseline:keyword")
    opts = tuple(o.split(": ", 1)[1] for o in choices_text().split("\n"))
    hedged = PromptItem("LU_001", "t", "p", transcription="Um, maybe turn left.", choices=opts)
    sure = PromptItem("VU_001", "t", "p", transcription="Turn left at the library.", choices=opts)
    weak = PromptItem("VU_002", "t", "p", transcription="It should be on your left.", choices=opts)
    picks = [max(range(5), key=lambda i: lp[i]) for lp in scorer.score([hedged, sure, weak])]
    assert picks == [1, 0, 0]  # B asks other people; weak modal hedges do not count
    assert len(scorer.identity()["lexicon_sha256"]) == 64
    with pytest.raises(DniaError, match="no transcription"):
        scorer.score([PromptItem("LU_002", "t", "p", choices=opts)])


def test_keyword_reads_the_language_uncertainty_of_the_release(release_records):
    scorer = load_scorer("baseline:keyword")
    picks = [max(range(5), key=lambda i: lp[i]) for lp in scorer.score(_items(release_records))]
    asks = Counter(r.uncertainty for r, p in zip(release_records, picks) if p != 0)
    n = Counter(r.uncertainty for r in release_records)
    # LU clips hedge in their words, VU clips in their voice: the rule sees the former.
    assert asks["LU"] / n["LU"] > 0.5 > 0.25 > asks["VU"] / n["VU"]
    wins = _wins(release_records, scorer.score(_items(release_records)))
    assert wins["all"] > PAPER_TABLE["B"][0]  # better than the best constant answer
