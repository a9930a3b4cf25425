"""The vocal cue kinds: one table, from which every list of kinds derives.

To add a cue kind:

1. add a :class:`CueKind` row to :data:`KINDS`: its name (as mode names list
   it, ``cues[NAME]``), the prefix every one of its cue-block lines starts
   with, and its position in the block;
2. write the feature that measures it and the line it renders
   (:mod:`dnia.cues.text`).

Nothing else lists kinds: mode parsing (:mod:`dnia.prompting.modes`), line
selection (:func:`dnia.cues.text.filter_cue_text`), the ablation subsets
(:func:`ablation_subsets`), the prompts and the report's ablation tables
(their columns and headings, :func:`paper_headings`) read this table when
called.
"""

from __future__ import annotations

import itertools
from collections.abc import Collection
from dataclasses import dataclass


@dataclass(frozen=True)
class CueKind:
    """One vocal cue kind.

    Attributes
    ----------
    name:
        The kind's name in mode names and ``include`` lists (``"pitch"``).
    prefix:
        The start of every cue-block line of this kind (``"Large pitch"``).
    position:
        Where its lines go in the cue block, 0 first.
    label:
        Its column heading in report tables (default: the name, capitalised).
    """

    name: str
    prefix: str
    position: int
    label: str = ""

    @property
    def heading(self) -> str:
        """The kind's column heading in tables (``"Pitch"``)."""
        return self.label or self.name.capitalize()


#: The cue kinds in the paper's order (its Table "Ablation Study": pitch, loudness,
#: duration); the cue block writes them by ``position`` (loudness, pitch, duration).
KINDS: tuple[CueKind, ...] = (
    CueKind("pitch", "Large pitch", position=1),
    CueKind("loudness", "Large loudness", position=0),
    CueKind("duration", "Duration:", position=2),
)


def paper_order() -> tuple[str, ...]:
    """The kinds' names in the paper's order (mode names, ablation tables)."""
    return tuple(k.name for k in KINDS)


def paper_headings() -> tuple[str, ...]:
    """The kinds' table headings in the paper's order (``("Pitch", "Loudness", "Duration")``)."""
    return tuple(k.heading for k in KINDS)


def _in_block_order() -> list[CueKind]:
    return sorted(KINDS, key=lambda k: k.position)


def block_order() -> tuple[str, ...]:
    """The kinds' names in the order their lines appear in the cue block."""
    return tuple(k.name for k in _in_block_order())


def line_prefixes() -> dict[str, str]:
    """``kind -> line prefix``, in cue-block order."""
    return {k.name: k.prefix for k in _in_block_order()}


def prefix(kind: str) -> str:
    """The line prefix of one kind (``"Duration:"`` for ``"duration"``)."""
    return line_prefixes()[kind]


def check_kinds(include: Collection[str] | None) -> frozenset[str]:
    """The kinds named by ``include``: ``None`` for all, a collection or a comma-separated string.

    Raises
    ------
    ValueError
        Naming the unknown kinds and the known ones.
    """
    known = block_order()
    if include is None:
        return frozenset(known)
    if isinstance(include, str):
        include = [p.strip() for p in include.split(",") if p.strip()]
    inc = frozenset(include)
    unknown = inc - set(known)
    if unknown:
        raise ValueError(
            f"unknown cue kind(s) {sorted(unknown)}; expected a subset of {list(known)}"
        )
    return inc


def ablation_subsets() -> list[tuple[str, ...]]:
    """Every subset of the kinds, by size, each in the paper's order (the ablation grid's rows).

    For the paper's three kinds: ``()``, ``(pitch,)``, ``(loudness,)``,
    ``(duration,)``, ``(pitch, loudness)``, ``(pitch, duration)``,
    ``(loudness, duration)``, ``(pitch, loudness, duration)``.
    """
    names = paper_order()
    return [s for n in range(len(names) + 1) for s in itertools.combinations(names, n)]


#: The names in cue-block order and ``kind -> line prefix``, as :data:`KINDS` stands
#: when this module is imported (the public ``dnia.cues.CUE_KINDS`` and
#: ``dnia.cues.PREFIXES``); code reads :func:`block_order` and :func:`line_prefixes`.
CUE_KINDS: tuple[str, ...] = block_order()
PREFIXES: dict[str, str] = line_prefixes()
