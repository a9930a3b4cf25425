"""The paper's metrics and two beyond it: bootstrap intervals and McNemar's test.

From the five next-token log-probabilities of " A".." E" of one prompt:

* rho, the model's distribution over the options: the log-probabilities
  normalised over the five letters (a softmax of the five values; the mass the
  model puts on other tokens is dropped, as the paper's logit bias does);
* the pick: the argmax of rho (a tie goes to the earlier letter);
* the winning rate: picks equal to the human label / clips, overall and per
  LU/VU (section "Winning Rate");
* the confidence C(rho) = 1 / KL(rho || rho*), with rho* the clip's human
  label distribution (``label_distribution`` of the clips table, strictly
  positive: :mod:`dnia.labels`), per clip, then its mean and standard
  deviation by LU/VU (section "Evaluation Metric: Confidence measure").

**The paper's sign slip.**  The paper writes KL(rho, rho*) = H(rho) - sum_j
rho_j log rho*_j with H(rho) := sum_j rho_j log rho_j.  That H is the
*negative* entropy, so the expansion is right only with that unusual
definition; read with the usual entropy H(rho) = -sum rho log rho it would
give the cross-entropy plus the entropy, which is not the KL divergence.
This module computes the KL divergence itself, KL(rho || rho*) = sum_j rho_j
(log rho_j - log rho*_j) >= 0, with 0 log 0 = 0.  C is infinite only when rho
equals rho* exactly; summaries report such clips apart (``n_infinite``) and
average the finite values.

* the choice distribution: how many clips got each letter as their pick
  (the paper's figure "Distribution of top log-probability choices");
* the decrease ratio under attack: (WR - WR_attack) / WR (section
  "Robustness to Adversarial LLM Attacks");
* the confidence over the clips the model picked as the humans did (the
  paper's Figure 3a: :func:`agreeing_confidence`), and the confidence change
  dC = C(rho_vocal) - C(rho_text) of the same clip in a mode with the vocal
  cues and one without (section "Scoring Choices by Polling LLMs":
  :func:`confidence_change`);
* a percentile bootstrap 95 % interval for every winning rate, mean
  agreeing confidence and mean confidence change, seeded;
* McNemar's test between two modes on the same clips: the exact two-sided
  binomial test on the discordant pairs when there are fewer than
  :data:`MCNEMAR_EXACT_BELOW`, else the chi-square statistic with continuity
  correction.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from dnia.vocabulary import LETTERS

#: McNemar uses the exact binomial test when the discordant pairs are fewer than this.
MCNEMAR_EXACT_BELOW = 25

#: Bootstrap resamples per interval, and the default seed.
BOOTSTRAP_RESAMPLES = 10_000
BOOTSTRAP_SEED = 0


def _as_logprobs(logprobs: Sequence[float] | np.ndarray) -> np.ndarray:
    lp = np.asarray(logprobs, dtype=np.float64)
    if lp.shape[-1:] != (5,):
        raise ValueError(f"expected five log-probabilities (A..E), got shape {lp.shape}")
    if np.isnan(lp).any() or np.isposinf(lp).any():
        raise ValueError("log-probabilities must not be NaN or +inf")
    if np.isneginf(lp).all(axis=-1).any():
        raise ValueError("all five log-probabilities are -inf: no distribution")
    return lp


def rho(logprobs: Sequence[float] | np.ndarray) -> np.ndarray:
    """The normalised distribution of five log-probabilities (softmax over A..E).

    Parameters
    ----------
    logprobs:
        Shape ``(5,)`` or ``(n, 5)``: natural-log probabilities of A..E.

    Returns
    -------
    numpy.ndarray
        Same shape, non-negative, each row summing to 1.
    """
    lp = _as_logprobs(logprobs)
    shifted = lp - lp.max(axis=-1, keepdims=True)
    p = np.exp(shifted)
    return p / p.sum(axis=-1, keepdims=True)


def pick(logprobs: Sequence[float] | np.ndarray) -> int | np.ndarray:
    """The index (0 = A) of the highest log-probability; ties go to the earlier letter."""
    lp = _as_logprobs(logprobs)
    out = np.argmax(lp, axis=-1)
    return int(out) if out.ndim == 0 else out


def kl_divergence(p: Sequence[float] | np.ndarray, q: Sequence[float] | np.ndarray) -> float:
    """KL(p || q) = sum_j p_j (log p_j - log q_j) in nats, with 0 log 0 = 0.

    Raises
    ------
    ValueError
        When the shapes differ, ``q`` is not strictly positive, or either is
        not a distribution (sums to 1 within 1e-6).
    """
    p = np.asarray(p, dtype=np.float64)
    q = np.asarray(q, dtype=np.float64)
    if p.shape != q.shape or p.ndim != 1:
        raise ValueError(f"p and q must be vectors of one length, got {p.shape} and {q.shape}")
    if (q <= 0).any():
        raise ValueError("q (rho*) must be strictly positive (the paper's condition)")
    if (p < 0).any():
        raise ValueError("p must be non-negative")
    for name, v in (("p", p), ("q", q)):
        if abs(v.sum() - 1.0) > 1e-6:
            raise ValueError(f"{name} must sum to 1, sums to {v.sum():.6g}")
    nz = p > 0
    value = float(np.sum(p[nz] * (np.log(p[nz]) - np.log(q[nz]))))
    return max(value, 0.0)


def confidence(p: Sequence[float] | np.ndarray, rho_star: Sequence[float] | np.ndarray) -> float:
    """C(rho) = 1 / KL(rho || rho*) (``math.inf`` when the KL divergence is 0)."""
    kl = kl_divergence(p, rho_star)
    return math.inf if kl == 0.0 else 1.0 / kl


def winning_rate(picks: Sequence[int], labels: Sequence[int]) -> float:
    """Matches of pick and label / clips (NaN for no clips)."""
    picks = np.asarray(picks)
    labels = np.asarray(labels)
    if picks.shape != labels.shape:
        raise ValueError(f"{picks.shape[0]} picks but {labels.shape[0]} labels")
    return float(np.mean(picks == labels)) if picks.size else math.nan


def choice_distribution(picks: Sequence[int]) -> dict[str, int]:
    """How many picks went to each letter, A..E (all five keys present)."""
    counts = np.bincount(np.asarray(picks, dtype=np.int64), minlength=5)
    if counts.size > 5:
        raise ValueError("picks must be indices 0..4")
    return {letter: int(c) for letter, c in zip(LETTERS, counts)}


def decrease_ratio(wr: float, wr_attack: float) -> float:
    """(WR - WR_attack) / WR, the paper's relative drop under attack (NaN when WR is 0)."""
    if wr == 0 or math.isnan(wr):
        return math.nan
    return (wr - wr_attack) / wr


@dataclass(frozen=True)
class Interval:
    """A point estimate with a two-sided interval."""

    estimate: float
    low: float
    high: float
    level: float = 0.95


def bootstrap_ci(
    values: Sequence[float] | np.ndarray,
    statistic: Callable[[np.ndarray], np.ndarray] | None = None,
    *,
    level: float = 0.95,
    resamples: int = BOOTSTRAP_RESAMPLES,
    seed: int = BOOTSTRAP_SEED,
) -> Interval:
    """A percentile bootstrap interval of a statistic of ``values``.

    Parameters
    ----------
    values:
        One value per clip (for a winning rate: 1.0 where the pick matched the
        label, else 0.0).
    statistic:
        A function of a ``(resamples, n)`` array returning ``(resamples,)``
        values, row-wise; default the mean.
    level:
        The interval's coverage, in (0, 1).
    resamples:
        Number of bootstrap resamples (drawn with replacement, ``n`` each).
    seed:
        Seed of ``numpy.random.default_rng``: the same inputs and seed give
        the same interval.

    Returns
    -------
    Interval
        The statistic on ``values`` and the ``(1 - level) / 2`` and
        ``(1 + level) / 2`` quantiles of its bootstrap distribution.  For no
        values all three are NaN.

    Notes
    -----
    The interval is ``scipy.stats.bootstrap(method="percentile")``'s within
    Monte Carlo error (``tests/eval/test_bootstrap_scipy.py``); this one is
    kept for its seeded chunked draws and row-wise statistics of index
    resamples (the paired and calibration intervals).
    """
    if not 0 < level < 1:
        raise ValueError(f"level must be in (0, 1), got {level}")
    if resamples < 1:
        raise ValueError(f"resamples must be positive, got {resamples}")
    x = np.asarray(values, dtype=np.float64)
    stat = statistic or (lambda a: a.mean(axis=-1))
    if x.size == 0:
        return Interval(math.nan, math.nan, math.nan, level)
    estimate = float(stat(x[None, :])[0])
    rng = np.random.default_rng(seed)
    out = np.empty(resamples)
    chunk = max(1, 2_000_000 // x.size)
    for start in range(0, resamples, chunk):
        k = min(chunk, resamples - start)
        idx = rng.integers(0, x.size, size=(k, x.size))
        out[start : start + k] = stat(x[idx])
    low, high = np.quantile(out, [(1 - level) / 2, (1 + level) / 2])
    return Interval(estimate, float(low), float(high), level)


@dataclass(frozen=True)
class McNemar:
    """McNemar's test of two modes on the same clips.

    ``only_a`` clips were right in mode A and wrong in B, ``only_b`` the
    reverse; ``method`` is ``"exact"`` (two-sided binomial, p = 0.5) or
    ``"chi2"`` (with continuity correction, 1 degree of freedom).
    """

    n: int
    only_a: int
    only_b: int
    statistic: float
    p_value: float
    method: str


def mcnemar(correct_a: Sequence[bool], correct_b: Sequence[bool]) -> McNemar:
    """McNemar's test on paired right/wrong outcomes of two modes.

    Raises
    ------
    ValueError
        When the two sequences differ in length.
    """
    a = np.asarray(correct_a, dtype=bool)
    b = np.asarray(correct_b, dtype=bool)
    if a.shape != b.shape:
        raise ValueError(f"paired outcomes needed: {a.size} and {b.size} clips")
    only_a = int(np.sum(a & ~b))
    only_b = int(np.sum(~a & b))
    d = only_a + only_b
    if d == 0:
        return McNemar(int(a.size), 0, 0, 0.0, 1.0, "exact")
    if d < MCNEMAR_EXACT_BELOW:
        from scipy.stats import binom  # deferred: scipy

        k = min(only_a, only_b)
        p = min(1.0, 2.0 * float(binom.cdf(k, d, 0.5)))
        return McNemar(int(a.size), only_a, only_b, float(k), p, "exact")
    from scipy.stats import chi2  # deferred: scipy

    stat = (abs(only_a - only_b) - 1.0) ** 2 / d
    return McNemar(int(a.size), only_a, only_b, float(stat), float(chi2.sf(stat, 1)), "chi2")


@dataclass(frozen=True)
class Summary:
    """The metrics of one group of clips (all, LU or VU) in one mode."""

    n: int
    correct: int
    winning_rate: Interval
    confidence_mean: float
    confidence_std: float
    n_infinite: int
    choices: dict[str, int]


def _mean_std(values: np.ndarray) -> tuple[float, float]:
    if values.size == 0:
        return math.nan, math.nan
    std = float(values.std(ddof=1)) if values.size > 1 else 0.0
    return float(values.mean()), std


def summarise(
    picks: Sequence[int],
    labels: Sequence[int],
    confidences: Sequence[float],
    *,
    seed: int = BOOTSTRAP_SEED,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> Summary:
    """Winning rate with its bootstrap interval, confidence mean and sample std, choice counts."""
    picks = np.asarray(picks, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    conf = np.asarray(confidences, dtype=np.float64)
    hits = (picks == labels).astype(np.float64)
    finite = conf[np.isfinite(conf)]
    mean, std = _mean_std(finite)
    return Summary(
        n=int(picks.size),
        correct=int(hits.sum()),
        winning_rate=bootstrap_ci(hits, seed=seed, resamples=resamples),
        confidence_mean=mean,
        confidence_std=std,
        n_infinite=int(conf.size - finite.size),
        choices=choice_distribution(picks),
    )


def summarise_by_group(
    rows: Sequence[Mapping],
    *,
    seed: int = BOOTSTRAP_SEED,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> dict[str, Summary]:
    """Summaries for ``All``, ``LU`` and ``VU`` of result rows (with pick, label, confidence, uncertainty)."""
    groups: dict[str, list[Mapping]] = {"All": list(rows), "LU": [], "VU": []}
    for r in rows:
        if r["uncertainty"] in groups:
            groups[r["uncertainty"]].append(r)
    return {
        name: summarise(
            [r["pick"] for r in members],
            [r["label"] for r in members],
            [r["confidence"] for r in members],
            seed=seed,
            resamples=resamples,
        )
        for name, members in groups.items()
    }


@dataclass(frozen=True)
class AgreeingConfidence:
    """The confidence over the clips whose pick equals the human label (the paper's Figure 3a).

    ``n`` clips in the group, ``n_agree`` of them picked as the humans did;
    ``mean`` is the mean C(rho) over the agreeing clips with a finite C
    (``n_infinite`` left out) with its bootstrap interval, ``std`` their
    sample standard deviation (the figure's error bar).
    """

    n: int
    n_agree: int
    n_infinite: int
    mean: Interval
    std: float


def agreeing_confidence(
    picks: Sequence[int],
    labels: Sequence[int],
    confidences: Sequence[float],
    *,
    seed: int = BOOTSTRAP_SEED,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> AgreeingConfidence:
    """Mean C(rho), with its bootstrap interval, over the clips where the pick is the label.

    Raises
    ------
    ValueError
        When the three sequences differ in length.
    """
    picks = np.asarray(picks, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    conf = np.asarray(confidences, dtype=np.float64)
    if not picks.shape == labels.shape == conf.shape:
        raise ValueError(f"{picks.size} picks, {labels.size} labels, {conf.size} confidences")
    agree = conf[picks == labels]
    finite = agree[np.isfinite(agree)]
    _, std = _mean_std(finite)
    return AgreeingConfidence(
        n=int(picks.size),
        n_agree=int(agree.size),
        n_infinite=int(agree.size - finite.size),
        mean=bootstrap_ci(finite, seed=seed, resamples=resamples),
        std=std,
    )


@dataclass(frozen=True)
class ConfidenceChange:
    """The paper's confidence change dC = C(rho_vocal) - C(rho_text), paired by clip.

    ``n`` clips in both modes with a finite C in each (``n_infinite`` pairs
    left out); ``text_mean`` and ``vocal_mean`` the mean C of those clips in
    each mode; ``change`` the mean of the per-clip differences with its
    bootstrap interval (clips resampled, so the pairing is kept);
    ``n_increase`` the clips whose C rose.
    """

    n: int
    n_infinite: int
    text_mean: float
    vocal_mean: float
    change: Interval
    n_increase: int


def confidence_change(
    text: Sequence[float],
    vocal: Sequence[float],
    *,
    seed: int = BOOTSTRAP_SEED,
    resamples: int = BOOTSTRAP_RESAMPLES,
) -> ConfidenceChange:
    """dC = C(vocal) - C(text) per clip, ``text[i]`` and ``vocal[i]`` of the same clip.

    Raises
    ------
    ValueError
        When the two sequences differ in length.
    """
    t = np.asarray(text, dtype=np.float64)
    v = np.asarray(vocal, dtype=np.float64)
    if t.shape != v.shape:
        raise ValueError(f"paired confidences needed: {t.size} and {v.size} clips")
    keep = np.isfinite(t) & np.isfinite(v)
    diff = v[keep] - t[keep]
    return ConfidenceChange(
        n=int(keep.sum()),
        n_infinite=int(keep.size - keep.sum()),
        text_mean=float(t[keep].mean()) if keep.any() else math.nan,
        vocal_mean=float(v[keep].mean()) if keep.any() else math.nan,
        change=bootstrap_ci(diff, seed=seed, resamples=resamples),
        n_increase=int((diff > 0).sum()),
    )
