"""Agreement statistics against published worked examples and independent implementations."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from crowdkit.metrics.data import alpha_krippendorff
from nltk.metrics.distance import binary_distance
from scipy.stats import entropy
from statsmodels.stats.inter_rater import fleiss_kappa

from dnia.annotate.stats import (
    agreement_stats,
    entropy_bits,
    fleiss_kappa_equal,
    krippendorff_alpha,
    vote_counts,
)
from dnia.errors import DniaError
from dnia.vocabulary import LETTERS

NAN = math.nan

#: Krippendorff (2011), "Computing Krippendorff's Alpha-Reliability", the nominal
#: example: 4 observers (rows) x 12 units (columns), values 1..5, NaN = not coded.
#: Nominal alpha = 0.743.
KRIPPENDORFF_2011 = [
    [1, 2, 3, 3, 2, 1, 4, 1, 2, NAN, NAN, NAN],
    [1, 2, 3, 3, 2, 2, 4, 1, 2, 5, NAN, 3],
    [NAN, 3, 3, 3, 2, 3, 4, 2, 2, 5, 1, NAN],
    [1, 2, 3, 3, 2, 4, 4, 1, 2, 5, 1, NAN],
]

#: Fleiss (1971) as in Wikipedia's "Fleiss' kappa" worked example: 10 subjects x 5
#: categories, 14 raters per subject; kappa = 0.210.
FLEISS_WIKIPEDIA = [
    [0, 0, 0, 0, 14],
    [0, 2, 6, 4, 2],
    [0, 0, 3, 5, 6],
    [0, 3, 9, 2, 0],
    [2, 2, 8, 1, 1],
    [7, 7, 0, 0, 0],
    [3, 2, 6, 3, 0],
    [2, 5, 3, 2, 2],
    [6, 5, 2, 1, 0],
    [0, 2, 2, 3, 7],
]


def _votes_from_matrix(matrix: list[list[float]]) -> list[tuple[str, str, str]]:
    """Vote rows from a reliability matrix (observers x units, values 1..5, NaN missing)."""
    return [
        (f"u{unit:02d}", f"obs{obs}", LETTERS[int(value) - 1])
        for obs, row in enumerate(matrix)
        for unit, value in enumerate(row)
        if not math.isnan(value)
    ]


def _votes_from_table(table: list[list[int]], prefix: str = "s") -> list[tuple[str, str, str]]:
    """Vote rows from a subjects x categories count table (rater names are r0, r1, ...)."""
    out = []
    for subject, row in enumerate(table):
        rater = 0
        for letter, n in zip(LETTERS, row):
            for _ in range(n):
                out.append((f"{prefix}{subject:02d}", f"r{rater}", letter))
                rater += 1
    return out


def test_alpha_on_krippendorff_2011_worked_example() -> None:
    votes = _votes_from_matrix(KRIPPENDORFF_2011)
    assert len(votes) == 41
    assert round(krippendorff_alpha(votes), 3) == 0.743


def test_alpha_equals_crowdkit_on_random_vote_sets() -> None:
    # crowd-kit's alpha goes through nltk's AnnotationTask; its default distance,
    # nltk's binary_distance (0 for equal labels, 1 otherwise), is the nominal one.
    rng = np.random.default_rng(20240611)
    for trial in range(6):
        n_clips, n_annotators = int(rng.integers(8, 40)), int(rng.integers(3, 9))
        # Each annotator votes on a random subset of clips, once per clip, with a
        # bias towards a per-clip favourite so alpha is neither 0 nor 1.
        favourite = rng.integers(0, 5, size=n_clips)
        votes = []
        for a in range(n_annotators):
            for c in range(n_clips):
                if rng.random() < 0.6:
                    k = favourite[c] if rng.random() < 0.5 else rng.integers(0, 5)
                    votes.append((f"clip{c}", f"ann{a}", LETTERS[int(k)]))
        frame = pd.DataFrame(
            [(w, t, lab) for t, w, lab in votes], columns=["worker", "task", "label"]
        )
        expected = alpha_krippendorff(frame, distance=binary_distance)
        ours = krippendorff_alpha(votes)
        assert ours is not None
        assert ours == pytest.approx(expected, abs=1e-9), f"trial {trial}"


def test_alpha_is_none_when_undefined() -> None:
    assert krippendorff_alpha([]) is None
    # one vote per clip: nothing is pairable
    assert krippendorff_alpha([("c1", "a", "A"), ("c2", "b", "B")]) is None
    # every vote the same option: no disagreement is expected, alpha is 0/0
    assert krippendorff_alpha([("c1", "a", "C"), ("c1", "b", "C"), ("c2", "a", "C")]) is None
    # a clip with one vote does not change alpha
    base = [("c1", "a", "A"), ("c1", "b", "A"), ("c2", "a", "B"), ("c2", "b", "C")]
    assert krippendorff_alpha([*base, ("c3", "a", "E")]) == pytest.approx(krippendorff_alpha(base))


def test_fleiss_kappa_on_wikipedia_example() -> None:
    kappa, clips, n = fleiss_kappa_equal(_votes_from_table(FLEISS_WIKIPEDIA))
    assert (round(kappa, 3), clips, n) == (0.210, 10, 14)


def test_fleiss_kappa_uses_only_the_clips_with_the_most_common_count() -> None:
    extra = [[3, 1, 0, 0, 0], [0, 0, 2, 2, 0], [1, 1, 1, 1, 1], [0, 1, 0, 0, 0]]
    votes = _votes_from_table(FLEISS_WIKIPEDIA) + _votes_from_table(extra, prefix="x")
    kappa, clips, n = fleiss_kappa_equal(votes)
    assert (round(kappa, 3), clips, n) == (0.210, 10, 14)


def test_fleiss_kappa_tie_takes_the_larger_count() -> None:
    table = [[2, 0, 0, 0, 0], [1, 1, 0, 0, 0], [3, 0, 0, 0, 0], [0, 1, 2, 0, 0], [0, 0, 0, 0, 1]]
    kappa, clips, n = fleiss_kappa_equal(_votes_from_table(table))
    assert (clips, n) == (2, 3)
    assert kappa == pytest.approx(fleiss_kappa(np.array(table[2:4]), method="fleiss"))
    assert fleiss_kappa_equal([("c1", "a", "A")]) == (None, 0, None)
    # every vote the same option: kappa is 0/0, reported as None
    assert fleiss_kappa_equal(_votes_from_table([[2, 0, 0, 0, 0], [2, 0, 0, 0, 0]])) == (
        None,
        2,
        2,
    )


def test_entropy_bits() -> None:
    assert entropy_bits([5, 0, 0, 0, 0]) == 0.0
    assert entropy_bits([1, 1, 1, 1, 1]) == pytest.approx(math.log2(5))
    assert entropy_bits([2, 2, 0, 0, 0]) == pytest.approx(1.0)
    assert entropy_bits([3, 1, 0, 0, 0]) == pytest.approx(0.8112781244591328)
    rng = np.random.default_rng(7)
    for _ in range(20):
        counts = rng.integers(0, 6, size=5)
        counts[0] += 1
        assert entropy_bits(list(counts)) == pytest.approx(entropy(counts, base=2))
    with pytest.raises(DniaError):
        entropy_bits([0, 0, 0, 0, 0])


def test_vote_counts_and_bad_choice() -> None:
    counts = vote_counts([("c1", "a", "E"), ("c1", "b", "A"), ("c2", "a", "E"), ("c1", "c", "E")])
    assert counts == {"c1": [1, 0, 0, 0, 2], "c2": [0, 0, 0, 0, 1]}
    with pytest.raises(DniaError, match=r"clip 'c9', annotator 'zoe': choice 'F'"):
        vote_counts([("c1", "a", "A"), ("c9", "zoe", "F")])


def _stats(votes, **kwargs):
    kwargs.setdefault("uncertainty", {})
    kwargs.setdefault("release", {})
    return agreement_stats(votes, **kwargs)


def test_majority_agreement_counts_ties_and_skips_unlabelled() -> None:
    votes = [
        ("c1", "a", "A"), ("c1", "b", "A"), ("c1", "c", "B"),  # majority A, release A: agree
        ("c2", "a", "B"), ("c2", "b", "B"), ("c2", "c", "C"),  # majority B, release A: disagree
        ("c3", "a", "A"), ("c3", "b", "B"),                    # tie, labelled
        ("c4", "a", "D"), ("c4", "b", "D"),                    # release None: not compared
        ("c5", "a", "C"),                                      # not in release: not compared
        ("c6", "a", "C"), ("c6", "b", "E"),                    # tie, unlabelled: not counted
    ]  # fmt: skip
    release = {"c1": "A", "c2": "A", "c3": "A", "c4": None, "c6": None}
    s = _stats(votes, release=release, with_reliability=False)
    assert s.majority == {"agree": 1, "compared": 2, "ties": 1, "rate": 0.5}
    assert _stats(votes, release={}).majority["rate"] is None
    with pytest.raises(DniaError, match="clip 'c1'"):
        _stats(votes, release={"c1": "Z"})


def test_alpha_split_by_uncertainty_type() -> None:
    lu = [  # perfect agreement on each clip, two options used: alpha 1
        ("l1", "a", "A"), ("l1", "b", "A"), ("l2", "a", "C"), ("l2", "b", "C"), ("l2", "c", "C"),
    ]  # fmt: skip
    vu = [
        ("v1", "a", "B"), ("v1", "b", "D"), ("v2", "a", "D"), ("v2", "b", "D"),
        ("v3", "a", "E"), ("v3", "c", "B"), ("v3", "b", "E"),
    ]  # fmt: skip
    untagged = [("n1", "a", "A"), ("n1", "b", "E")]
    uncertainty = {"l1": "LU", "l2": "LU", "v1": "VU", "v2": "VU", "v3": "VU", "n1": None}
    s = _stats(lu + vu + untagged, uncertainty=uncertainty, with_reliability=False)
    assert s.alpha["LU"] == pytest.approx(1.0)
    assert s.alpha["VU"] == pytest.approx(krippendorff_alpha(vu))
    assert s.alpha["all"] == pytest.approx(krippendorff_alpha(lu + vu + untagged))
    assert len({round(v, 6) for v in s.alpha.values()}) == 3
    only_lu = _stats(lu, uncertainty=uncertainty, with_reliability=False)
    assert only_lu.alpha["VU"] is None
    with pytest.raises(DniaError, match="clip 'l1'"):
        _stats(lu, uncertainty={"l1": "XU"})


def test_agreement_stats_fields_to_dict_and_lines() -> None:
    votes = _votes_from_matrix(KRIPPENDORFF_2011)
    uncertainty = {f"u{i:02d}": ("LU" if i < 6 else "VU") for i in range(12)}
    release = {f"u{i:02d}": "B" for i in range(12)}
    s = _stats(votes, uncertainty=uncertainty, release=release, timeouts={"u03": 2, "u04": 0})
    assert (s.n_votes, s.n_clips, s.n_annotators) == (41, 12, 4)
    assert s.votes_per_clip["u00"] == 3 and s.votes_per_clip["u11"] == 1
    assert round(s.alpha["all"], 3) == 0.743
    assert s.fleiss["votes_per_clip"] == 4 and s.fleiss["clips"] == 8
    assert s.entropy_bits["u02"] == 0.0 and s.entropy_bits["u05"] == pytest.approx(2.0)
    assert s.mean_entropy_bits == pytest.approx(np.mean(list(s.entropy_bits.values())))
    assert s.timeouts == {"u03": 2}
    assert sorted(a["votes"] for a in s.annotators.values()) == [9, 10, 11, 11]
    assert all(0.0 <= a["reliability"] <= 1.0 for a in s.annotators.values())
    text = json.dumps(s.to_dict(), allow_nan=False)
    assert json.loads(text)["alpha"]["all"] == pytest.approx(s.alpha["all"])
    lines = s.lines()
    assert 5 <= len(lines) <= 10 and all(isinstance(x, str) and "\n" not in x for x in lines)
    assert any("0.743" in x for x in lines)
    assert any("u05 2.00" in x for x in lines)  # the highest-entropy clip is named


def test_reliability_needs_two_annotators_and_can_be_switched_off() -> None:
    votes = [("c1", "a", "A"), ("c2", "a", "B"), ("c3", "a", "B")]
    s = _stats(votes)
    assert s.annotators == {"a": {"votes": 3, "reliability": None}}
    assert s.alpha == {"all": None, "LU": None, "VU": None}
    json.dumps(s.to_dict(), allow_nan=False)
    two = _stats([*votes, ("c1", "b", "A")], with_reliability=False)
    assert all(a["reliability"] is None for a in two.annotators.values())


def test_no_votes_gives_empty_figures() -> None:
    s = _stats([])
    assert (s.n_votes, s.n_clips, s.mean_entropy_bits) == (0, 0, None)
    assert s.fleiss == {"kappa": None, "clips": 0, "votes_per_clip": None}
    assert json.loads(json.dumps(s.to_dict(), allow_nan=False))["majority"]["rate"] is None
    assert s.lines() == ["votes: none"]
