"""Rotations of the option order, for the position-bias control (``--permute``).

A model that prefers a letter (SmolLM2 picks A on most prompts) cannot be
told apart from one that judges, with the options always in the paper's
order.  ``--permute`` scores each prompt under several orders of its five
options and averages what the model said about each option over them
(permutation averaging: Zheng et al., "Large Language Models Are Not Robust
Multiple Choice Selectors", ICLR 2024):

``none``
    The paper's protocol: the options in the annotation's order (one prompt).
``cyclic``
    The 4 rotations of A-D, E (the fallback, "ask another person") kept
    last, as the paper keeps it.
``all``
    The 5 rotations of all five options (E moved too); not the 120
    permutations.

A rotation is written as the letters of the original options in the order
they are shown: ``"BCDAE"`` shows option B at position A, C at B, D at C,
A at D and E at E.  :data:`IDENTITY` (``"ABCDE"``) is the paper's order; its
prompt is the plain prompt, so ``--permute none`` and the identity rotation
of ``cyclic`` or ``all`` are the same item.

Mapping back (:func:`to_options`): a scorer's five values are per letter
shown; value ``j`` belongs to original option ``rotation[j]``.

Standard library only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TypeVar

from dnia.errors import DniaError
from dnia.vocabulary import LETTERS

T = TypeVar("T")

#: The paper's order.
IDENTITY = "".join(LETTERS)

#: ``--permute``'s choices, the paper's protocol first.
PERMUTE_CHOICES: tuple[str, ...] = ("none", "cyclic", "all")

#: ``--permute``'s help text (eval, eval grid, decide).
PERMUTE_HELP = (
    "Position-bias control: score each prompt under several orders of its options, map each "
    "order's A-E distribution back to the options and average.  none: the paper's order "
    "only; cyclic: the 4 rotations of A-D with E (ask another person) kept last; all: the "
    "5 rotations of all five options (not the 120 permutations)."
)


def _rotate(letters: str, shift: int) -> str:
    return letters[shift:] + letters[:shift]


def rotations(permute: str) -> tuple[str, ...]:
    """The rotations of ``permute`` (:data:`PERMUTE_CHOICES`), the identity first.

    Raises
    ------
    DniaError
        For another name.
    """
    check_permute(permute)
    if permute == "none":
        return (IDENTITY,)
    if permute == "cyclic":
        head = IDENTITY[:-1]
        return tuple(_rotate(head, k) + IDENTITY[-1] for k in range(len(head)))
    return tuple(_rotate(IDENTITY, k) for k in range(len(IDENTITY)))


def check_permute(permute: str) -> str:
    """``permute`` when it is one of :data:`PERMUTE_CHOICES`, else :class:`DniaError`."""
    if permute not in PERMUTE_CHOICES:
        raise DniaError(f"permute {permute!r}: expected one of {', '.join(PERMUTE_CHOICES)}")
    return permute


def check_rotation(rotation: str) -> str:
    """``rotation`` when it is an order of the five letters, else :class:`DniaError`."""
    if sorted(rotation) != list(LETTERS):
        raise DniaError(f"rotation {rotation!r}: expected the letters {IDENTITY} in some order")
    return rotation


def shown(options: Sequence[T], rotation: str) -> tuple[T, ...]:
    """The five ``options`` (original order) in the order ``rotation`` shows them."""
    check_rotation(rotation)
    if len(options) != len(LETTERS):
        raise DniaError(f"expected five options A-E, got {len(options)}")
    return tuple(options[LETTERS.index(letter)] for letter in rotation)


def to_options(values: Sequence[T], rotation: str) -> list[T]:
    """Values per letter shown (a scorer's A-E) mapped back to the original options."""
    check_rotation(rotation)
    if len(values) != len(LETTERS):
        raise DniaError(f"expected five values A-E, got {len(values)}")
    out: list[T] = list(values)
    for position, letter in enumerate(rotation):
        out[LETTERS.index(letter)] = values[position]
    return out


def position_of(option: int, rotation: str) -> int:
    """The position (0 = A) at which ``rotation`` shows original option ``option`` (0 = A)."""
    return check_rotation(rotation).index(LETTERS[option])
