"""Permutation averaging: the debiased distribution of a prompt scored under several option orders.

Each rotation's five log-probabilities are per letter shown; mapped back to
the original options (:func:`dnia.prompting.rotations.to_options`) and
normalised, each is a distribution over the options, and the debiased rho is
their mean (Zheng et al., ICLR 2024, "permutation averaging").  A model that
always picks the letter at position A under the 4 rotations of ``cyclic``
thus gets about 1/4 on each of A-D: its preference for a position is spread
over the options, and what it prefers beyond that stays.

The debiased pick is the argmax of the debiased rho (the first option on a
tie, as :func:`numpy.argmax`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from dnia.errors import DniaError
from dnia.eval.metrics import rho
from dnia.prompting.rotations import IDENTITY, to_options


def by_option(logprobs: Sequence[float], rotation: str = IDENTITY) -> np.ndarray:
    """rho over the original options of one rotation's five log-probabilities (per letter shown)."""
    return rho(to_options(list(logprobs), rotation))


def average(distributions: Sequence[Sequence[float]]) -> np.ndarray:
    """The mean of distributions over the options (each of five probabilities).

    Raises
    ------
    DniaError
        For none, or one that is not five numbers.
    """
    if not distributions:
        raise DniaError("permutation averaging needs at least one rotation's distribution")
    arr = np.asarray(distributions, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != len(IDENTITY):
        raise DniaError(f"expected distributions of five options, got shape {arr.shape}")
    return arr.mean(axis=0)


def debiased(logprobs_by_rotation: Mapping[str, Sequence[float]]) -> np.ndarray:
    """The debiased rho: each rotation's log-probabilities (per letter shown) mapped back,
    normalised and averaged."""
    return average([by_option(lp, rot) for rot, lp in logprobs_by_rotation.items()])
