"""The vocal cue kinds: one table, from which every list of kinds derives.

A cue kind carries itself, as ``datasets.features.Audio`` carries its Arrow
type and its own encode/decode: its row of :data:`KINDS` holds

* its name (as mode names list it, ``cues[NAME]``), the prefix every one of
  its cue-block lines starts with, its position in the block and its heading
  in report tables;
* its columns: those of the ``frames`` table (the per-second measurement),
  those of the ``cues`` table (what its detector found) and its parameter
  columns there (its threshold); :mod:`dnia.schema` builds the two tables'
  schemas from them (:func:`frame_columns`, :func:`cue_columns`);
* its renderer, the function writing its lines of the cue block from a
  ``cues`` row and the clip's sub-instructions (:func:`dnia.cues.text.render_cue_text`
  loops over the kinds), and its detector hook, the function giving its
  ``cues`` columns from the clip's per-second series
  (:func:`dnia.cues.clip.clip_cues` loops over the kinds).  Both are
  ``"module:attr"`` names resolved when first called (or callables), so this
  table, at the bottom layer, imports nothing of what they need.

To add a cue kind:

1. add a :class:`CueKind` row to :data:`KINDS`, with its columns;
2. write its renderer (``lines(row, segments, wording) -> list[str]``) and,
   where its ``cues`` columns come from the per-second series, its detector
   (``detect(series, settings) -> dict``), and name them in the row.  A
   detector reading a new per-second measurement also needs that
   measurement in :func:`dnia.cues.features.measure` (the ``frames`` columns
   are declared by the row, measured there).

Nothing else lists kinds: mode parsing (:mod:`dnia.prompting.modes`), line
selection and replacement (:func:`dnia.cues.text.filter_cue_text`,
:func:`dnia.cues.text.replace_cue_lines`), the ablation subsets
(:func:`ablation_subsets`), the prompts and the report's ablation tables
(their columns and headings, :func:`paper_headings`) read this table when
called.
"""

from __future__ import annotations

import itertools
from collections.abc import Callable, Collection
from dataclasses import dataclass
from typing import Any

from dnia.lazy import load_target


@dataclass(frozen=True)
class Column:
    """One column a cue kind adds to a table.

    Attributes
    ----------
    name:
        The column name (``"pitch_hz"``).
    type:
        Its Arrow type as the name of a ``pyarrow`` factory (``"float64"``,
        ``"string"``), so this table does not import pyarrow.
    description, unit:
        The field metadata every schema field carries.
    nullable:
        False where every row has a value.
    """

    name: str
    type: str
    description: str
    unit: str = ""
    nullable: bool = True


#: A renderer or detector: a callable, or the ``"module:attr"`` naming one.
Hook = str | Callable[..., Any] | None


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
    frame_columns:
        Its columns of the ``frames`` table (per-second values).
    cue_columns:
        Its columns of the ``cues`` table: what its detector found.
    parameter_columns:
        Its parameters in the ``cues`` table (its threshold), never null.
    renderer:
        ``lines(row, segments, wording) -> list[str]``: its lines of the
        cue block from a ``cues`` row (a mapping holding at least its
        ``cue_columns``), the clip's sub-instructions and the cue wording;
        ``None``: the kind renders no line.
    detector:
        ``detect(series, settings) -> dict``: its ``cue_columns`` and
        ``parameter_columns`` from a :class:`dnia.cues.features.SecondSeries`
        and a :class:`dnia.cues.clip.CueSettings`; ``None``: nothing to detect
        (durations come from the ``segments`` table).
    """

    name: str
    prefix: str
    position: int
    label: str = ""
    frame_columns: tuple[Column, ...] = ()
    cue_columns: tuple[Column, ...] = ()
    parameter_columns: tuple[Column, ...] = ()
    renderer: Hook = None
    detector: Hook = None

    @property
    def heading(self) -> str:
        """The kind's column heading in tables (``"Pitch"``)."""
        return self.label or self.name.capitalize()

    def render(self, row: Any, segments: Any, wording: str) -> list[str]:
        """The kind's lines of a cue block (none without a renderer)."""
        return list(_resolve(self.renderer)(row, segments, wording)) if self.renderer else []

    def detect(self, series: Any, settings: Any) -> dict[str, Any]:
        """The kind's ``cues`` columns for one clip (none without a detector)."""
        return dict(_resolve(self.detector)(series, settings)) if self.detector else {}


def _resolve(hook: Hook) -> Callable[..., Any]:
    return load_target(hook) if isinstance(hook, str) else hook  # type: ignore[return-value]


_LINEAR = "linear RMS amplitude"
_CHANGE = "Time t of the largest {what} change (between seconds [t-2, t-1] and [t-1, t]); "

#: The cue kinds in the paper's order (its Table "Ablation Study": pitch, loudness,
#: duration); the cue block writes them by ``position`` (loudness, pitch, duration).
KINDS: tuple[CueKind, ...] = (
    CueKind(
        "pitch",
        "Large pitch",
        position=1,
        frame_columns=(
            Column(
                "pitch_hz",
                "float64",
                "Mean F0 over the second by the frames' pitch tracker (provenance pitch_tracker): "
                "for Praat, the default, the mean of its voiced frames; for a tracker without a "
                "voicing decision (piptrack, yin, pyin-filled) the mean of every frame's estimate, "
                "pauses included.  Null where the second has less than 50 ms (min_voiced_s) of "
                "frames with an estimate.",
                unit="Hz",
            ),
        ),
        cue_columns=(
            Column(
                "pitch_time",
                "float64",
                _CHANGE.format(what="pitch") + "null: no change above pitch_threshold_hz.",
                unit="s",
            ),
            Column(
                "pitch_delta",
                "float64",
                "Absolute pitch difference of that change; null with pitch_time.",
                unit="Hz",
            ),
            Column("pitch_direction", "string", "'rise' or 'fall'; null with pitch_time."),
        ),
        parameter_columns=(
            Column(
                "pitch_threshold_hz",
                "float64",
                "theta_p: a pitch change counts when its delta is above it (paper: 300).",
                unit="Hz",
                nullable=False,
            ),
        ),
        renderer="dnia.cues.text:pitch_lines",
        detector="dnia.cues.detect:pitch_cue",
    ),
    CueKind(
        "loudness",
        "Large loudness",
        position=0,
        frame_columns=(
            Column(
                "loudness",
                "float64",
                "Mean frame RMS over the second, linear amplitude of samples in [-1, 1) "
                "(Algorithm 1's loudness; theta_l = 0.03 is on this scale).",
                unit=_LINEAR,
            ),
        ),
        cue_columns=(
            Column(
                "loudness_time",
                "float64",
                _CHANGE.format(what="loudness") + "null: no change above loudness_threshold.",
                unit="s",
            ),
            Column(
                "loudness_delta",
                "float64",
                "Absolute loudness difference of that change; null with loudness_time.",
                unit=_LINEAR,
            ),
            Column(
                "loudness_direction", "string", "'decrease' or 'increase'; null with loudness_time."
            ),
        ),
        parameter_columns=(
            Column(
                "loudness_threshold",
                "float64",
                "theta_l: a loudness change counts when its delta is above it (paper: 0.03).",
                unit=_LINEAR,
                nullable=False,
            ),
        ),
        renderer="dnia.cues.text:loudness_lines",
        detector="dnia.cues.detect:loudness_cue",
    ),
    CueKind("duration", "Duration:", position=2, renderer="dnia.cues.text:duration_lines"),
)


def paper_order() -> tuple[str, ...]:
    """The kinds' names in the paper's order (mode names, ablation tables)."""
    return tuple(k.name for k in KINDS)


def paper_headings() -> tuple[str, ...]:
    """The kinds' table headings in the paper's order (``("Pitch", "Loudness", "Duration")``)."""
    return tuple(k.heading for k in KINDS)


def _in_block_order() -> list[CueKind]:
    return sorted(KINDS, key=lambda k: k.position)


def in_block_order() -> list[CueKind]:
    """The kinds' rows in the order their lines appear in the cue block."""
    return _in_block_order()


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


def frame_columns() -> tuple[Column, ...]:
    """Every kind's ``frames`` columns, in cue-block order (loudness, pitch_hz)."""
    return tuple(c for k in _in_block_order() for c in k.frame_columns)


def cue_columns() -> tuple[Column, ...]:
    """Every kind's ``cues`` columns, then every kind's parameter columns, in cue-block order.

    For the paper's kinds: ``loudness_time``, ``loudness_delta``,
    ``loudness_direction``, ``pitch_time``, ``pitch_delta``, ``pitch_direction``,
    ``loudness_threshold``, ``pitch_threshold_hz``.
    """
    kinds = _in_block_order()
    return tuple(c for k in kinds for c in k.cue_columns) + tuple(
        c for k in kinds for c in k.parameter_columns
    )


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
