"""Calibration and agreement of the model's distribution rho, beside winning rate and C.

Per model, mode and group, each with a percentile bootstrap interval
(:func:`dnia.eval.metrics.bootstrap_ci`, the same resamples and seed as the
winning rate):

``nll``
    Negative log-likelihood of the human label under rho, in nats, averaged
    over clips.  rho is the softmax of the five letters' log-probabilities;
    before the log it is clipped to ``[eps, 1 - eps]`` with ``eps`` the
    float64 machine epsilon (:data:`NLL_EPS`, 2.2e-16), as scikit-learn's
    ``log_loss`` does, so a label the model gave probability 0 costs
    ``-log(eps)`` = 36.04 nats, not infinity.
``brier``
    The multi-class Brier score: the squared distance between rho and the
    one-hot human label, summed over the five options and averaged over
    clips (0 best, 2 worst; scikit-learn's ``brier_score_loss`` for several
    classes).
``ece``
    Expected calibration error of the top pick: the clips binned by the
    pick's probability max(rho) into :data:`ECE_BINS` equal-width bins of
    [0, 1] (the last bin closed), and the clip-weighted mean of
    ``|accuracy - mean max(rho)|`` over the bins that hold clips.
``tv``, ``js``
    Only where rho* came from listeners' votes (``label_source`` starting
    ``votes``): the total variation distance ``0.5 * sum |rho - rho*|`` and the
    Jensen-Shannon *distance* (the square root of the divergence) in base 2,
    both in [0, 1], averaged over those clips; ``None`` where no clip has votes.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from dnia.eval.metrics import BOOTSTRAP_RESAMPLES, BOOTSTRAP_SEED, Interval, bootstrap_ci
from dnia.vocabulary import LETTERS

#: The clipping of rho before the log of the NLL (float64 machine epsilon).
NLL_EPS = float(np.finfo(np.float64).eps)

#: Equal-width confidence bins of the expected calibration error.
ECE_BINS = 10

#: The start of the ``label_source`` of a rho* made from listeners' votes.
VOTES_SOURCE = "votes"


def nll_values(rho: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Per clip ``-log rho[label]`` (nats), rho clipped to ``[eps, 1 - eps]`` first."""
    p = np.clip(rho[np.arange(labels.size), labels], NLL_EPS, 1.0 - NLL_EPS)
    return -np.log(p)


def brier_values(rho: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """Per clip ``sum_k (rho_k - [k == label])^2``."""
    onehot = np.zeros_like(rho)
    onehot[np.arange(labels.size), labels] = 1.0
    return ((rho - onehot) ** 2).sum(axis=1)


def ece(confidence: np.ndarray, hit: np.ndarray, bins: int = ECE_BINS) -> np.ndarray | float:
    """Expected calibration error of top-pick ``confidence`` (max rho) against ``hit`` (0/1).

    Row-wise for 2-D inputs (one ECE per row, as the bootstrap asks): a bin of
    ``n_b`` clips adds ``n_b * |accuracy - mean confidence|`` =
    ``|sum hit - sum confidence|`` over its clips, divided by all clips.
    """
    conf = np.atleast_2d(np.asarray(confidence, dtype=np.float64))
    h = np.atleast_2d(np.asarray(hit, dtype=np.float64))
    if conf.shape[-1] == 0:
        return math.nan
    which = np.minimum((conf * bins).astype(np.int64), bins - 1)
    total = np.zeros(conf.shape[0])
    for b in range(bins):
        members = which == b
        total += np.abs((h * members).sum(axis=1) - (conf * members).sum(axis=1))
    out = total / conf.shape[1]
    return float(out[0]) if np.ndim(confidence) == 1 else out


def tv_values(rho: np.ndarray, star: np.ndarray) -> np.ndarray:
    """Per clip total variation distance ``0.5 * sum |rho - rho*|``."""
    return 0.5 * np.abs(rho - star).sum(axis=1)


def js_values(rho: np.ndarray, star: np.ndarray) -> np.ndarray:
    """Per clip Jensen-Shannon distance in base 2 (0 * log 0 = 0)."""
    m = 0.5 * (rho + star)

    def kl2(p: np.ndarray) -> np.ndarray:
        with np.errstate(divide="ignore", invalid="ignore"):
            terms = np.where(p > 0, p * np.log2(p / m), 0.0)
        return terms.sum(axis=1)

    return np.sqrt(np.maximum(0.5 * kl2(rho) + 0.5 * kl2(star), 0.0))


@dataclass(frozen=True)
class Calibration:
    """The calibration and agreement figures of one group of clips (module docstring)."""

    n: int
    nll: Interval
    brier: Interval
    ece: Interval
    #: Clips whose rho* came from votes (``tv`` and ``js`` are over these).
    n_votes: int
    tv: Interval | None
    js: Interval | None


def _ece_interval(conf: np.ndarray, hit: np.ndarray, resamples: int, seed: int) -> Interval:
    """ECE with a bootstrap interval over clips (resampling clip indices)."""

    def stat(idx: np.ndarray) -> np.ndarray:
        rows = idx.astype(np.int64)
        return np.asarray(ece(conf[rows], hit[rows]))

    return bootstrap_ci(np.arange(conf.size), stat, resamples=resamples, seed=seed)


def calibrate(
    rows: Sequence[Mapping],
    *,
    seed: int = BOOTSTRAP_SEED,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> Calibration:
    """The figures of result rows (each with ``rho``, ``label``, ``label_distribution`` and
    ``label_source``)."""
    n = len(rows)
    rho = np.asarray([r["rho"] for r in rows], dtype=np.float64).reshape(n, len(LETTERS))
    labels = np.asarray([r["label"] for r in rows], dtype=np.int64)
    conf = rho.max(axis=1) if n else np.zeros(0)
    hit = (rho.argmax(axis=1) == labels).astype(np.float64) if n else np.zeros(0)
    voted = [
        i for i, r in enumerate(rows) if str(r.get("label_source", "")).startswith(VOTES_SOURCE)
    ]
    tv = js = None
    if voted:
        star = np.asarray([rows[i]["label_distribution"] for i in voted], dtype=np.float64)
        tv = bootstrap_ci(tv_values(rho[voted], star), resamples=resamples, seed=seed)
        js = bootstrap_ci(js_values(rho[voted], star), resamples=resamples, seed=seed)
    return Calibration(
        n=n,
        nll=bootstrap_ci(nll_values(rho, labels), resamples=resamples, seed=seed),
        brier=bootstrap_ci(brier_values(rho, labels), resamples=resamples, seed=seed),
        ece=_ece_interval(conf, hit, resamples, seed),
        n_votes=len(voted),
        tv=tv,
        js=js,
    )
