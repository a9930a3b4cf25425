"""Metrics on hand-computed cases: rho, KL, confidence, winning rate, bootstrap, McNemar."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.stats import chi2

from dnia.eval import metrics
from dnia.eval.metrics import agreeing_confidence, confidence_change
from dnia.labels import smoothed_one_hot


def test_rho_is_the_softmax_of_the_five_logprobs():
    lp = [math.log(0.1), math.log(0.2), math.log(0.3), math.log(0.15), math.log(0.05)]
    # The five letters hold 0.8 of the model's mass; rho renormalises it.
    assert metrics.rho(lp) == pytest.approx([0.125, 0.25, 0.375, 0.1875, 0.0625])
    batch = metrics.rho([lp, [0.0] * 5])
    assert batch.shape == (2, 5)
    assert batch[1] == pytest.approx([0.2] * 5)
    # Large negative values do not underflow to a division by zero.
    assert metrics.rho([-1000.0, -1001.0, -2000.0, -2000.0, -2000.0])[0] == pytest.approx(
        1 / (1 + math.exp(-1))
    )


def test_pick_ties_go_to_the_earlier_letter():
    assert metrics.pick([-1.0, -0.5, -0.5, -3.0, -4.0]) == 1
    assert list(metrics.pick([[-1, -2, -3, -4, -5], [-5, -4, -3, -2, -1]])) == [0, 4]
    with pytest.raises(ValueError, match="five log-probabilities"):
        metrics.pick([0.0, 1.0])
    with pytest.raises(ValueError, match="NaN"):
        metrics.rho([math.nan, 0, 0, 0, 0])


def test_kl_by_hand():
    p = [0.5, 0.25, 0.25, 0.0, 0.0]
    q = [0.25, 0.25, 0.25, 0.125, 0.125]
    # 0.5 log 2 + 0 + 0 (the zero terms contribute nothing)
    assert metrics.kl_divergence(p, q) == pytest.approx(0.5 * math.log(2))
    assert metrics.kl_divergence(q, q) == 0.0
    with pytest.raises(ValueError, match="strictly positive"):
        metrics.kl_divergence(q, p)
    with pytest.raises(ValueError, match="sum to 1"):
        metrics.kl_divergence([0.5] * 5, q)


def test_confidence_is_one_over_kl_not_the_papers_signed_expansion():
    rho = np.array([0.7, 0.1, 0.1, 0.05, 0.05])
    star = np.array(smoothed_one_hot(0))  # 0.95 on A, 0.0125 elsewhere
    kl = float(np.sum(rho * np.log(rho / star)))
    assert metrics.confidence(rho, star) == pytest.approx(1 / kl)
    # The paper's expansion with H(rho) := sum rho log rho equals the KL ...
    neg_entropy = float(np.sum(rho * np.log(rho)))
    assert neg_entropy - float(np.sum(rho * np.log(star))) == pytest.approx(kl)
    # ... but with the usual entropy (-sum rho log rho) it would not.
    entropy = -neg_entropy
    assert entropy - float(np.sum(rho * np.log(star))) != pytest.approx(kl)
    assert metrics.confidence(star, star) == math.inf


def test_winning_rate_choice_distribution_decrease():
    picks = [0, 1, 1, 4, 2]
    labels = [0, 1, 2, 4, 3]
    assert metrics.winning_rate(picks, labels) == 0.6
    assert math.isnan(metrics.winning_rate([], []))
    assert metrics.choice_distribution(picks) == {"A": 1, "B": 2, "C": 1, "D": 0, "E": 1}
    # The paper's attack table: (22.16 - 9.78) / 22.16 = 55.87 %
    assert metrics.decrease_ratio(0.2216, 0.0978) == pytest.approx(0.5587, abs=5e-5)
    assert math.isnan(metrics.decrease_ratio(0.0, 0.0))


def test_bootstrap_interval():
    hits = np.array([1.0] * 30 + [0.0] * 70)
    a = metrics.bootstrap_ci(hits, seed=3, resamples=4000)
    b = metrics.bootstrap_ci(hits, seed=3, resamples=4000)
    assert a == b  # seeded
    assert a.estimate == pytest.approx(0.3)
    # Normal approximation of the mean of 100 Bernoulli(0.3): 0.3 +- 1.96 * 0.0458
    assert a.low == pytest.approx(0.3 - 1.96 * math.sqrt(0.21 / 100), abs=0.02)
    assert a.high == pytest.approx(0.3 + 1.96 * math.sqrt(0.21 / 100), abs=0.02)
    assert a.low < 0.3 < a.high
    constant = metrics.bootstrap_ci(np.ones(20), resamples=500)
    assert (constant.low, constant.estimate, constant.high) == (1.0, 1.0, 1.0)
    empty = metrics.bootstrap_ci([])
    assert math.isnan(empty.estimate)
    with pytest.raises(ValueError, match="level"):
        metrics.bootstrap_ci(hits, level=1.5)


def test_bootstrap_resamples_with_replacement_like_a_plain_loop():
    rng_values = np.array([0.0, 1.0, 1.0, 0.0, 1.0, 1.0, 1.0])
    got = metrics.bootstrap_ci(rng_values, seed=11, resamples=300)
    rng = np.random.default_rng(11)
    idx = rng.integers(0, rng_values.size, size=(300, rng_values.size))
    means = rng_values[idx].mean(axis=1)
    assert got.low == pytest.approx(float(np.quantile(means, 0.025)))
    assert got.high == pytest.approx(float(np.quantile(means, 0.975)))


def test_mcnemar_exact_small_counts():
    # A right and B wrong on 1 clip, the reverse on 5: exact two-sided binomial.
    a = [True] * 1 + [False] * 5 + [True] * 10 + [False] * 4
    b = [False] * 1 + [True] * 5 + [True] * 10 + [False] * 4
    t = metrics.mcnemar(a, b)
    assert (t.only_a, t.only_b, t.method, t.n) == (1, 5, "exact", 20)
    assert t.p_value == pytest.approx(2 * (1 + 6) / 64)  # 2 * P(X <= 1), X ~ Bin(6, 1/2)
    same = metrics.mcnemar([True, False], [True, False])
    assert (same.p_value, same.only_a, same.only_b) == (1.0, 0, 0)
    with pytest.raises(ValueError, match="paired"):
        metrics.mcnemar([True], [True, False])


def test_mcnemar_chi_square_large_counts():
    a = [True] * 10 + [False] * 25
    b = [False] * 10 + [True] * 25
    t = metrics.mcnemar(a, b)
    assert t.method == "chi2"
    assert t.statistic == pytest.approx((abs(10 - 25) - 1) ** 2 / 35)
    assert t.p_value == pytest.approx(float(chi2.sf(14**2 / 35, 1)))


def test_summaries_by_group():
    rows = [
        {"pick": 0, "label": 0, "confidence": 2.0, "uncertainty": "LU"},
        {"pick": 1, "label": 0, "confidence": 4.0, "uncertainty": "LU"},
        {"pick": 2, "label": 2, "confidence": math.inf, "uncertainty": "VU"},
    ]
    s = metrics.summarise_by_group(rows, resamples=200)
    assert (s["All"].n, s["All"].correct) == (3, 2)
    assert s["LU"].winning_rate.estimate == 0.5
    assert s["LU"].confidence_mean == 3.0
    assert s["LU"].confidence_std == pytest.approx(math.sqrt(2.0))  # sample std of 2 and 4
    assert (s["VU"].n_infinite, math.isnan(s["VU"].confidence_mean)) == (1, True)
    assert s["All"].choices == {"A": 1, "B": 1, "C": 1, "D": 0, "E": 0}


def test_confidence_change_is_paired_and_leaves_out_infinite_pairs():
    c = confidence_change([1.0, 2.0, math.inf, 4.0], [3.0, 1.0, 5.0, 8.0], resamples=500)
    assert (c.n, c.n_infinite, c.n_increase) == (3, 1, 2)
    assert c.change.estimate == pytest.approx((2 - 1 + 4) / 3)
    assert (c.text_mean, c.vocal_mean) == (pytest.approx(7 / 3), pytest.approx(4.0))
    assert c.change.low <= c.change.estimate <= c.change.high
    # the pairing is kept: a constant shift has a zero-width interval
    same = confidence_change([1.0, 5.0, 9.0], [2.0, 6.0, 10.0], resamples=500)
    assert (same.change.low, same.change.high) == (1.0, 1.0)
    with pytest.raises(ValueError, match="paired"):
        confidence_change([1.0], [1.0, 2.0])


def test_agreeing_confidence_averages_the_clips_picked_as_the_humans_did():
    a = agreeing_confidence([0, 1, 2, 3], [0, 1, 0, 3], [2.0, 4.0, 100.0, math.inf])
    assert (a.n, a.n_agree, a.n_infinite) == (4, 3, 1)
    assert a.mean.estimate == pytest.approx(3.0) and a.std == pytest.approx(math.sqrt(2))
    none = agreeing_confidence([1], [0], [3.0])
    assert none.n_agree == 0 and math.isnan(none.mean.estimate)
    with pytest.raises(ValueError):
        agreeing_confidence([0, 1], [0], [1.0, 2.0])
