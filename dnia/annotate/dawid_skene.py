"""Dawid-Skene: each clip's posterior over A..E and each listener's reliability.

The Dawid-Skene model (Dawid and Skene, 1979) gives every annotator a 5 x 5
confusion matrix ``e[observed, true]`` and every clip a latent true option,
and fits both by expectation-maximisation.  The fit here is crowd-kit's
(:class:`crowdkit.aggregation.DawidSkene`); this module turns its pandas
output into plain Python in the release's option order:

* ``posteriors``: clip -> 5 probabilities in A..E order summing to 1 (crowd-kit
  orders its columns by first-seen label, and a letter nobody chose has no
  column; both are put right here);
* ``reliability``: annotator -> the probability that their vote is the clip's
  true option, ``sum_c prior[c] * e[c, c]`` (the class-prior-weighted diagonal
  of their confusion matrix).

crowd-kit and pandas are imported when :func:`dawid_skene` runs, so importing
this module (and :mod:`dnia.annotate.stats`) stays fast.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from dnia.errors import DniaError
from dnia.labels import Vote
from dnia.vocabulary import LETTERS


@dataclass(frozen=True)
class DawidSkene:
    """The Dawid-Skene fit of a set of votes.

    Attributes
    ----------
    posteriors:
        clip_id -> 5 probabilities (unitless, 0..1) of the clip's true option
        being A, B, C, D, E, in that order; each list sums to 1.
    reliability:
        annotator -> estimated probability (0..1) that their vote is the
        clip's true option: the class-prior-weighted diagonal of their
        confusion matrix.
    """

    posteriors: dict[str, list[float]]
    reliability: dict[str, float]


def check_votes(votes: Sequence[Vote]) -> list[Vote]:
    """The votes as a list of ``(clip_id, annotator, choice)`` string triples, checked.

    Parameters
    ----------
    votes:
        Vote rows; ``choice`` must be one of ``"A"`` .. ``"E"``.

    Returns
    -------
    list of Vote
        The same rows, in the same order.

    Raises
    ------
    DniaError
        A row is not a triple, or a choice is not a letter A-E (the message
        names the clip and the annotator).
    """
    out: list[Vote] = []
    for i, row in enumerate(votes):
        if not isinstance(row, tuple | list) or len(row) != 3:
            raise DniaError(f"vote {i}: expected (clip_id, annotator, choice), got {row!r}")
        clip, annotator, choice = row
        if choice not in LETTERS:
            raise DniaError(
                f"clip {clip!r}, annotator {annotator!r}: choice {choice!r} is not one of "
                f"{', '.join(LETTERS)}"
            )
        out.append((str(clip), str(annotator), str(choice)))
    return out


def _posteriors(probas: Any) -> dict[str, list[float]]:
    """crowd-kit's ``probas_`` frame as clip -> A..E probabilities summing to 1."""
    frame = probas.reindex(columns=list(LETTERS), fill_value=0.0).fillna(0.0)
    out: dict[str, list[float]] = {}
    for clip, row in zip(frame.index, frame.to_numpy(dtype=float)):
        total = float(row.sum())
        if total <= 0:
            raise DniaError(f"clip {clip!r}: Dawid-Skene gave no probability to any option")
        out[str(clip)] = [float(p) / total for p in row]
    return out


def _reliability(errors: Any, priors: Any, annotators: Sequence[str]) -> dict[str, float]:
    """Each annotator's ``sum_c prior[c] * errors[(annotator, c), c]``.

    ``errors`` is crowd-kit's ``errors_``: rows indexed by ``(worker, observed
    label)``, one column per true label, each worker's columns summing to 1
    over their rows.  A label a worker never gave has no row: probability 0.
    """
    prior = {str(label): float(p) for label, p in priors.items()}
    total = sum(prior.values())
    table = {
        (str(worker), str(observed)): row
        for (worker, observed), row in zip(errors.index, errors.to_dict("records"))
    }
    out: dict[str, float] = {}
    for annotator in annotators:
        hit = 0.0
        for label, p in prior.items():
            row = table.get((annotator, label))
            if row is not None:
                hit += p * float(row.get(label, 0.0))
        out[annotator] = hit / total if total > 0 else 0.0
    return out


def dawid_skene(votes: Sequence[Vote], *, n_iter: int = 100, tol: float = 1e-5) -> DawidSkene:
    """Fit Dawid-Skene to the votes with crowd-kit.

    Parameters
    ----------
    votes:
        ``(clip_id, annotator, choice)`` rows, choice a letter A-E.
    n_iter:
        Most EM iterations.
    tol:
        Stop once the log-likelihood improves by less than this (nats).

    Returns
    -------
    DawidSkene
        Posteriors per clip in A..E order and reliability per annotator.

    Raises
    ------
    DniaError
        No votes, or a choice that is not a letter A-E.
    """
    rows = check_votes(votes)
    if not rows:
        raise DniaError("Dawid-Skene needs at least one vote, got none")
    if n_iter < 1:
        raise DniaError(f"n_iter must be at least 1, got {n_iter}")
    import pandas as pd  # deferred: pandas is slow to import, only the fit needs it
    from crowdkit.aggregation import DawidSkene as CrowdKitDS  # deferred: crowd-kit is heavy

    frame = pd.DataFrame(rows, columns=["task", "worker", "label"])
    model = CrowdKitDS(n_iter=n_iter, tol=tol)
    with warnings.catch_warnings():
        # crowd-kit 1.4 calls pandas APIs that pandas 3 deprecates (inplace=, copy=);
        # the user can do nothing about them.
        warnings.filterwarnings("ignore", category=DeprecationWarning, module=r"crowdkit(\.|$)")
        model.fit(frame)
    annotators = list(dict.fromkeys(frame["worker"]))
    return DawidSkene(
        posteriors=_posteriors(model.probas_),
        reliability=_reliability(model.errors_, model.priors_, annotators),
    )
