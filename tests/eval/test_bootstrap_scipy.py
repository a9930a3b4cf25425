"""dnia's percentile bootstrap equals ``scipy.stats.bootstrap(method="percentile")``.

:func:`dnia.eval.metrics.bootstrap_ci` is kept (it is seeded and vectorised
in chunks, takes a row-wise statistic of index resamples for the paired and
calibration intervals, and every pinned number of the report comes from
it); these tests show that its intervals are scipy's within Monte Carlo
error: over several seeds of each, the two means of each endpoint differ
by less than four standard errors of their difference (plus half a grid
step of the statistic, for the discrete winning rates).  Cases: winning
rates of 10 to 400 clips at several rates, skewed continuous values (a
confidence), and a statistic of resampled indices (a paired difference).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy import stats

from dnia.eval.metrics import bootstrap_ci

SEEDS = range(6)
RESAMPLES = 4000


def _scipy(values: np.ndarray, statistic, seed: int) -> tuple[float, float]:
    res = stats.bootstrap(
        (values,),
        statistic,
        n_resamples=RESAMPLES,
        method="percentile",
        confidence_level=0.95,
        vectorized=True,
        rng=np.random.default_rng(1000 + seed),
    )
    return float(res.confidence_interval.low), float(res.confidence_interval.high)


def _agree(values: np.ndarray, ours, theirs, step: float) -> None:
    """The endpoints of both bootstraps over :data:`SEEDS` agree within Monte Carlo error."""
    a = np.array(
        [
            (iv.low, iv.high)
            for iv in (bootstrap_ci(values, ours, resamples=RESAMPLES, seed=s) for s in SEEDS)
        ]
    )
    b = np.array([_scipy(values, theirs, s) for s in SEEDS])
    se = np.sqrt(a.var(axis=0, ddof=1) / len(SEEDS) + b.var(axis=0, ddof=1) / len(SEEDS))
    gap = np.abs(a.mean(axis=0) - b.mean(axis=0))
    assert np.all(gap <= 4 * se + step / 2 + 1e-12), (a.mean(axis=0), b.mean(axis=0), se)


@pytest.mark.parametrize(("n", "rate"), [(10, 0.5), (40, 0.2), (100, 0.63), (400, 0.9)])
def test_winning_rate_intervals_are_scipys(n: int, rate: float) -> None:
    rng = np.random.default_rng(n)
    hits = (rng.random(n) < rate).astype(np.float64)
    _agree(hits, None, lambda x, axis: x.mean(axis=axis), step=1 / n)


def test_a_skewed_mean_interval_is_scipys() -> None:
    conf = np.random.default_rng(7).lognormal(mean=0.0, sigma=1.2, size=150)
    _agree(conf, None, lambda x, axis: x.mean(axis=axis), step=0.0)


def test_a_statistic_of_resampled_indices_is_scipys() -> None:
    rng = np.random.default_rng(3)
    a, b = rng.random(80), rng.random(80) + 0.1
    idx = np.arange(80, dtype=np.float64)

    def paired(resampled: np.ndarray) -> np.ndarray:
        i = resampled.astype(np.int64)
        return (b[i] - a[i]).mean(axis=-1)

    _agree(idx, paired, lambda x, axis: paired(np.moveaxis(x, axis, -1)), step=0.0)
