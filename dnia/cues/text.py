"""The cue block the prompts embed, in the paper's exact format.

The paper's appendix "Example Prompts and LLM Outputs" shows the block as::

    Large loudness decrease: at time = 17.000 second
    Large pitch change: at time = 23.000 second
    Duration: "So start from the mail office," => [0.000, 4.880] (4.88 seconds);
    ... one Duration line per sub-instruction ...

Lines are joined with ``\\n`` and the block has no trailing newline.  Times
have three decimals, durations two, each Duration line ends with ``;``.

* Loudness: ``Large loudness decrease: at time = T second``, the line the
  paper prints for the largest absolute change of loudness (Algorithm 1
  takes ``|l - l_prev|``), whichever way it went: the *paper* wording
  (:data:`DEFAULT_CUE_WORDING`).  The *directional* wording writes
  ``Large loudness increase: at time = T second`` where the audio got
  louder (the line keeps the prefix ``Large loudness``).  Either way the
  ``cues`` table keeps the direction in ``loudness_direction``.  With no
  change above the threshold the paper's line ``Large loudness decrease:
  No Change`` is kept as it is.
* Pitch: ``Large pitch change: at time = T second`` (the paper gives no
  direction; the ``cues`` table keeps it in ``pitch_direction``), or
  ``Large pitch change: No Change``.
* The lines of a cue kind start with a fixed prefix, and the kinds' lines
  come in a fixed order (the table of :mod:`dnia.cue_kinds`), so an
  ablation can also keep lines by prefix (:func:`filter_cue_text`).

The paper's lab B block ends its last line with a doubled ``););``, a typo
(its cafeteria block ends with ``;``): the toolkit always writes ``;``.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import Any

from dnia.cue_kinds import check_kinds, in_block_order, line_prefixes, prefix

NO_CHANGE = "No Change"

#: How the loudness line names its change: ``paper`` always writes "decrease"
#: (as every line of the paper does), ``directional`` the way the audio went.
CUE_WORDINGS: tuple[str, ...] = ("paper", "directional")

#: The paper's wording.
DEFAULT_CUE_WORDING = "paper"


def check_wording(wording: str) -> str:
    """``wording`` if it is one of :data:`CUE_WORDINGS`, else a ValueError naming them."""
    if wording not in CUE_WORDINGS:
        raise ValueError(f"cue wording must be one of {', '.join(CUE_WORDINGS)}, not {wording!r}")
    return wording


def format_time(t: float) -> str:
    """A time as the paper writes it: three decimals (``17.000``)."""
    return f"{float(t) + 0.0:.3f}"


def loudness_line(
    time: float | None,
    direction: str | None = "decrease",
    wording: str = DEFAULT_CUE_WORDING,
) -> str:
    """``Large loudness decrease: at time = 17.000 second`` (or ``... No Change``).

    Parameters
    ----------
    time:
        The change's time in seconds, or ``None`` for no change.
    direction:
        ``"decrease"`` or ``"increase"`` (``None`` reads as a decrease).
    wording:
        ``"paper"`` writes "decrease" whatever ``direction`` is; ``"directional"``
        writes ``direction`` (:data:`CUE_WORDINGS`).
    """
    check_wording(wording)
    if time is None:
        return f"{prefix('loudness')} decrease: {NO_CHANGE}"
    word = direction or "decrease"
    if word not in ("decrease", "increase"):
        raise ValueError(f"loudness direction must be 'decrease' or 'increase', not {word!r}")
    if wording == "paper":
        word = "decrease"
    return f"{prefix('loudness')} {word}: at time = {format_time(time)} second"


def pitch_line(time: float | None) -> str:
    """``Large pitch change: at time = 23.000 second`` (or ``... No Change``)."""
    if time is None:
        return f"{prefix('pitch')} change: {NO_CHANGE}"
    return f"{prefix('pitch')} change: at time = {format_time(time)} second"


def duration_line(text: str, start: float, end: float, duration_s: float | None = None) -> str:
    """``Duration: "TEXT" => [START, END] (D seconds);``.

    ``duration_s`` defaults to ``end - start``.
    """
    d = float(end) - float(start) if duration_s is None else float(duration_s)
    return (
        f'{prefix("duration")} "{text}" => '
        f"[{format_time(start)}, {format_time(end)}] ({d + 0.0:.2f} seconds);"
    )


def _seg_fields(seg: Any) -> tuple[str, float, float, float | None]:
    if isinstance(seg, Mapping):
        return seg["text"], seg["start"], seg["end"], seg.get("duration_s")
    if isinstance(seg, (tuple, list)):
        return (seg[0], seg[1], seg[2], seg[3] if len(seg) > 3 else None)
    return seg.text, seg.start, seg.end, getattr(seg, "duration_s", None)


def loudness_lines(row: Mapping[str, Any], segments: Any, wording: str) -> list[str]:
    """The loudness kind's renderer: its one line from a ``cues`` row (:func:`loudness_line`)."""
    return [loudness_line(row.get("loudness_time"), row.get("loudness_direction"), wording)]


def pitch_lines(row: Mapping[str, Any], segments: Any, wording: str) -> list[str]:
    """The pitch kind's renderer: its one line from a ``cues`` row (:func:`pitch_line`)."""
    return [pitch_line(row.get("pitch_time"))]


def duration_lines(row: Mapping[str, Any], segments: Iterable[Any], wording: str) -> list[str]:
    """The duration kind's renderer: one :func:`duration_line` per sub-instruction."""
    return [duration_line(*_seg_fields(seg)) for seg in segments]


def render_cue_text(
    *,
    loudness_time: float | None = None,
    loudness_direction: str | None = "decrease",
    pitch_time: float | None = None,
    segments: Iterable[Any] = (),
    include: Collection[str] | None = None,
    wording: str = DEFAULT_CUE_WORDING,
    values: Mapping[str, Any] | None = None,
) -> str:
    """The cue block of one clip from its numbers.

    Each kind's lines come from its renderer (:class:`dnia.cue_kinds.CueKind`),
    in the block's order.

    Parameters
    ----------
    loudness_time, loudness_direction:
        The loudness cue's time in seconds and ``"decrease"``/``"increase"``;
        ``loudness_time=None`` for no change.
    pitch_time:
        The pitch cue's time in seconds, or ``None``.
    segments:
        The sub-instructions in order: ``segments`` table rows (dicts with
        ``text``, ``start``, ``end``, ``duration_s``),
        :class:`dnia.cues.segments.Segment` objects, or
        ``(text, start, end[, duration_s])`` tuples.
    include:
        The cue kinds to render, a subset of :func:`dnia.cue_kinds.block_order`
        (or a comma-separated string); default all.  The lines come in the
        block's order whatever the order of ``include``.
    wording:
        How the loudness line names the change (:func:`loudness_line`).
    values:
        More ``cues`` columns (a row of the table, or what the kinds'
        detectors gave), for the renderers of other kinds; where it names
        the loudness or pitch columns it wins over the keywords.

    Returns
    -------
    str
        The lines joined by ``\\n``, no trailing newline.
    """
    inc = check_kinds(include)
    row = {
        "loudness_time": loudness_time,
        "loudness_direction": loudness_direction,
        "pitch_time": pitch_time,
        **(values or {}),
    }
    segments = list(segments)
    lines: list[str] = []
    for kind in in_block_order():
        if kind.name in inc:
            lines.extend(kind.render(row, segments, wording))
    return "\n".join(lines)


def render_clip_block(
    cues_row: Mapping[str, Any],
    segment_rows: Sequence[Mapping[str, Any]],
    include: Collection[str] | None = None,
    wording: str = DEFAULT_CUE_WORDING,
) -> str:
    """The cue block of a clip from its ``cues`` row and its ``segments`` rows.

    Parameters
    ----------
    cues_row:
        One row of the ``cues`` table (:data:`dnia.schema.CUES`) as a dict.
    segment_rows:
        The clip's rows of the ``segments`` table (any order; sorted by
        ``segment_index``).
    include, wording:
        As :func:`render_cue_text`; with all three kinds and the wording the
        table was computed with (its provenance's ``cue_wording``) the result
        equals the row's ``cue_text``.
    """
    segs = sorted(
        (
            s
            for s in segment_rows
            if s.get("clip_id", cues_row.get("clip_id")) == cues_row.get("clip_id")
        ),
        key=lambda s: s["segment_index"],
    )
    return render_cue_text(segments=segs, include=include, wording=wording, values=cues_row)


def replace_cue_lines(cue_text: str, **lines: str | None) -> str:
    """``cue_text`` with the line of each named kind replaced.

    Parameters
    ----------
    cue_text:
        A clip's block.
    **lines:
        ``kind=line``: the new line of that kind (``loudness=``
        :func:`loudness_line`, ``pitch=`` :func:`pitch_line`, or any kind of
        :data:`dnia.cue_kinds.KINDS` whose lines its prefix starts); ``None``
        keeps the block's own.  Every line of the kind is replaced.

    Raises
    ------
    ValueError
        For an unknown kind.
    """
    check_kinds(list(lines))
    prefixes = line_prefixes()
    new = [(prefixes[kind], line) for kind, line in lines.items() if line is not None]
    out = []
    for old in cue_text.split("\n"):
        out.append(next((line for p, line in new if old.startswith(p)), old))
    return "\n".join(out)


def filter_cue_text(cue_text: str, include: Collection[str] | None = None) -> str:
    """The lines of a cue block whose kind is in ``include``, in the block's order.

    Parameters
    ----------
    cue_text:
        A clip's full block (the ``cue_text`` column of the cues table).
    include:
        The kinds to keep, as :func:`render_cue_text` takes them; all kinds
        (or ``None``) return ``cue_text`` unchanged, a subset keeps the lines
        starting (after leading blanks) with the prefixes of its kinds
        (:func:`dnia.cue_kinds.line_prefixes`).

    Raises
    ------
    ValueError
        For an unknown kind.
    """
    inc = check_kinds(include)
    prefixes = line_prefixes()
    if inc >= set(prefixes):
        return cue_text
    keep = tuple(p for kind, p in prefixes.items() if kind in inc)
    return "\n".join(line for line in cue_text.splitlines() if line.lstrip().startswith(keep))
