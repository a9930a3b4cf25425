"""Dawid-Skene through crowd-kit: posteriors in A..E order and a planted unreliable listener."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from dnia.annotate.dawid_skene import DawidSkene, dawid_skene
from dnia.errors import DniaError
from dnia.vocabulary import LETTERS


def _planted_votes(seed: int = 11) -> tuple[list[tuple[str, str, str]], dict[str, str]]:
    """150 clips, 8 listeners right 85-90% of the time, one ("random") uniform over A..E.

    The true letters are skewed away from A (D most common) and the first vote is
    a "D", so crowd-kit's first-seen column order (D, ...) differs from A..E.
    """
    rng = np.random.default_rng(seed)
    truth_idx = rng.choice(5, size=150, p=[0.10, 0.15, 0.20, 0.35, 0.20])
    truth_idx[0] = 3
    truth = {f"clip{c:03d}": LETTERS[int(t)] for c, t in enumerate(truth_idx)}
    accuracy = {f"good{i}": float(a) for i, a in enumerate(rng.uniform(0.85, 0.90, size=8))}
    votes = []
    for clip, true in truth.items():
        t = LETTERS.index(true)
        for name, acc in accuracy.items():
            if rng.random() < acc:
                k = t
            else:
                k = int(rng.choice([i for i in range(5) if i != t]))
            votes.append((clip, name, LETTERS[k]))
        votes.append((clip, "random", LETTERS[int(rng.integers(0, 5))]))
    order = rng.permutation(len(votes))
    votes = [votes[i] for i in order]
    first = next(i for i, v in enumerate(votes) if v[2] == "D")
    votes.insert(0, votes.pop(first))
    assert votes[0][2] == "D"
    return votes, truth


def test_recovers_a_planted_unreliable_annotator() -> None:
    votes, truth = _planted_votes()
    fit = dawid_skene(votes)
    assert isinstance(fit, DawidSkene)
    assert set(fit.posteriors) == set(truth)
    assert set(fit.reliability) == {f"good{i}" for i in range(8)} | {"random"}

    others = [r for name, r in fit.reliability.items() if name != "random"]
    assert fit.reliability["random"] < min(others) - 0.4
    assert fit.reliability["random"] == pytest.approx(0.2, abs=0.1)

    for row in fit.posteriors.values():
        assert len(row) == 5 and all(0.0 <= p <= 1.0 for p in row)
        assert sum(row) == pytest.approx(1.0, abs=1e-9)
    hits = sum(LETTERS[int(np.argmax(fit.posteriors[c]))] == t for c, t in truth.items())
    assert hits / len(truth) >= 0.95

    # Each listener's reliability is close to their observed accuracy against the truth.
    for name, r in fit.reliability.items():
        mine = [(c, k) for c, a, k in votes if a == name]
        observed = sum(truth[c] == k for c, k in mine) / len(mine)
        assert r == pytest.approx(observed, abs=0.06), name


def test_reliability_weights_the_diagonal_by_the_class_prior() -> None:
    # A listener who always answers "D" has e[D, D] = 1 and e[c, c] = 0 otherwise:
    # reliability = prior[D] (about 0.35 here), not the unweighted 1/5.
    votes, truth = _planted_votes(seed=5)
    votes += [(clip, "always_d", "D") for clip in truth]
    fit = dawid_skene(votes)
    share_d = sum(t == "D" for t in truth.values()) / len(truth)
    assert share_d > 0.28
    assert fit.reliability["always_d"] == pytest.approx(share_d, abs=0.04)
    assert fit.reliability["always_d"] < min(
        r for name, r in fit.reliability.items() if name.startswith("good")
    )


def test_a_letter_nobody_chose_gets_zero() -> None:
    votes = [
        ("c1", "a", "E"), ("c1", "b", "E"), ("c1", "c", "C"),
        ("c2", "a", "C"), ("c2", "b", "C"), ("c2", "c", "C"),
        ("c3", "a", "A"), ("c3", "b", "A"), ("c3", "c", "E"),
    ]  # fmt: skip
    fit = dawid_skene(votes)
    for clip, row in fit.posteriors.items():
        assert row[1] == 0.0 and row[3] == 0.0, clip
        assert sum(row) == pytest.approx(1.0)
    assert [LETTERS[int(np.argmax(fit.posteriors[c]))] for c in ("c1", "c2", "c3")] == [
        "E",
        "C",
        "A",
    ]


def test_bad_input_is_a_one_line_error() -> None:
    with pytest.raises(DniaError, match="no"):
        dawid_skene([])
    with pytest.raises(DniaError, match=r"clip 'c2', annotator 'bob': choice 'a'") as info:
        dawid_skene([("c1", "ann", "A"), ("c2", "bob", "a")])
    assert "\n" not in str(info.value)


def test_importing_the_statistics_modules_does_not_import_the_heavy_libraries() -> None:
    code = (
        "import sys, dnia.annotate.dawid_skene, dnia.annotate.stats; "
        "heavy = ('crowdkit', 'pandas', 'krippendorff', 'statsmodels', 'numpy'); "
        "print(sorted(m for m in heavy if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True
    ).stdout
    assert out.strip() == "[]"
