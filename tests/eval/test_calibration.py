"""NLL, Brier, ECE, TV and JS of rho, each against an independent implementation."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.distance import jensenshannon
from sklearn.metrics import brier_score_loss, log_loss

from dnia.eval.calibration import (
    NLL_EPS,
    brier_values,
    calibrate,
    ece,
    js_values,
    nll_values,
    tv_values,
)
from dnia.eval.metrics import rho as softmax_rho
from dnia.eval.report import write_report
from tests.eval.test_report import CLIPS, write_rows

RNG = np.random.default_rng(20261225)


def _random_rho(n: int) -> np.ndarray:
    return np.asarray([softmax_rho(RNG.normal(0, 3, 5)) for _ in range(n)])


def test_nll_and_brier_equal_scikit_learns() -> None:
    rho = _random_rho(200)
    labels = RNG.integers(0, 5, 200)
    assert nll_values(rho, labels).mean() == pytest.approx(
        log_loss(labels, rho, labels=list(range(5))), rel=1e-12
    )
    onehot_loss = brier_score_loss(labels, rho, labels=list(range(5)))
    assert brier_values(rho, labels).mean() == pytest.approx(onehot_loss, rel=1e-12)


def test_a_label_given_probability_zero_costs_minus_log_eps_not_infinity() -> None:
    rho = np.asarray([[1.0, 0.0, 0.0, 0.0, 0.0]])
    assert nll_values(rho, np.asarray([1]))[0] == pytest.approx(-math.log(NLL_EPS))
    assert nll_values(rho, np.asarray([1]))[0] == pytest.approx(
        log_loss([1], rho, labels=list(range(5)))
    )


def test_ece_by_hand() -> None:
    # Bins of 0.1: 0.95 and 0.91 in the last bin (1 hit of 2: |0.5 - 0.93| = 0.43),
    # 0.55 in bin 5 (a hit: |1 - 0.55| = 0.45), 0.25 in bin 2 (a miss: 0.25).
    conf = np.asarray([0.95, 0.91, 0.55, 0.25])
    hit = np.asarray([1.0, 0.0, 1.0, 0.0])
    by_hand = (2 * 0.43 + 1 * 0.45 + 1 * 0.25) / 4
    assert ece(conf, hit) == pytest.approx(by_hand)
    assert ece(np.asarray([1.0]), np.asarray([1.0])) == 0.0  # 1.0 falls in the last bin
    rows = ece(np.stack([conf, conf]), np.stack([hit, 1 - hit]))
    assert rows[0] == pytest.approx(by_hand) and rows.shape == (2,)


def test_tv_and_js_equal_scipys() -> None:
    rho = _random_rho(50)
    star = _random_rho(50)
    star[0] = [0.0, 0.5, 0.5, 0.0, 0.0]  # zeros in the votes: 0 log 0 = 0
    for i in range(50):
        assert js_values(rho[i : i + 1], star[i : i + 1])[0] == pytest.approx(
            jensenshannon(rho[i], star[i], base=2), abs=1e-12
        )
        assert tv_values(rho[i : i + 1], star[i : i + 1])[0] == pytest.approx(
            0.5 * np.abs(rho[i] - star[i]).sum()
        )


def test_tv_and_js_only_over_clips_whose_rho_star_came_from_votes() -> None:
    base = {"rho": [0.6, 0.1, 0.1, 0.1, 0.1], "label": 0}
    rows = [
        {**base, "label_distribution": [0.96, 0.01, 0.01, 0.01, 0.01], "label_source": "majority"},
        {**base, "label_distribution": [0.5, 0.5, 0, 0, 0], "label_source": "votes, smoothed"},
    ]
    cal = calibrate(rows, resamples=50)
    assert cal.n == 2 and cal.n_votes == 1
    assert cal.tv.estimate == pytest.approx(0.5 * (0.1 + 0.4 + 0.3))
    assert calibrate(rows[:1], resamples=50).tv is None


def test_the_report_has_every_figure_with_its_interval(tmp_path) -> None:
    out = tmp_path / "out"
    rows = write_rows(
        out, {"backend": "baseline", "model": "m1"}, {"transcript": [1, 2, 0, 0]}, "baseline:m1"
    )
    summary = json.loads(
        (write_report(out, plots=False, resamples=200).folder / "summary.json").read_text()
    )
    entry = next(
        e for e in summary["calibration"] if e["mode"] == "transcript" and e["group"] == "All"
    )
    assert set(entry) >= {"nll", "brier", "ece", "tv", "js"}
    rho = np.asarray([r["rho"] for r in rows])
    labels = np.asarray([label for _, _, label in CLIPS])
    assert entry["nll"]["estimate"] == pytest.approx(log_loss(labels, rho, labels=list(range(5))))
    assert entry["nll"]["low"] <= entry["nll"]["estimate"] <= entry["nll"]["high"]
    assert entry["tv"] is None and entry["n_votes"] == 0  # rho* of these rows is smoothed labels
    md = (out / "report" / "report.md").read_text(encoding="utf-8")
    assert "### Calibration and agreement with the listeners" in md
    assert (
        (out / "report" / "calibration.csv")
        .read_text()
        .startswith("model,mode,group,n,n_votes,nll,")
    )
