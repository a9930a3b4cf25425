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
* The lines of a cue kind start with a fixed prefix (:data:`PREFIXES`), so
  an ablation can also keep lines by prefix (:func:`filter_cue_text`).

The paper's lab B block ends its last line with a doubled ``););``, a typo
(its cafeteria block ends with ``;``): the toolkit always writes ``;``.
"""

from __future__ import annotations

from collections.abc import Collection, Iterable, Mapping, Sequence
from typing import Any

#: The three cue kinds, in the order their lines appear.
CUE_KINDS: tuple[str, ...] = ("loudness", "pitch", "duration")

#: The prefix of every line of each cue kind.
PREFIXES: dict[str, str] = {
    "loudness": "Large loudness",
    "pitch": "Large pitch",
    "duration": "Duration:",
}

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


def _include(include: Collection[str] | None) -> frozenset[str]:
    if include is None:
        return frozenset(CUE_KINDS)
    if isinstance(include, str):
        include = [p.strip() for p in include.split(",") if p.strip()]
    inc = frozenset(include)
    unknown = inc - set(CUE_KINDS)
    if unknown:
        raise ValueError(
            f"unknown cue kind(s) {sorted(unknown)}; expected a subset of {list(CUE_KINDS)}"
        )
    return inc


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
        return f"{PREFIXES['loudness']} decrease: {NO_CHANGE}"
    word = direction or "decrease"
    if word not in ("decrease", "increase"):
        raise ValueError(f"loudness direction must be 'decrease' or 'increase', not {word!r}")
    if wording == "paper":
        word = "decrease"
    return f"{PREFIXES['loudness']} {word}: at time = {format_time(time)} second"


def pitch_line(time: float | None) -> str:
    """``Large pitch change: at time = 23.000 second`` (or ``... No Change``)."""
    if time is None:
        return f"{PREFIXES['pitch']} change: {NO_CHANGE}"
    return f"{PREFIXES['pitch']} change: at time = {format_time(time)} second"


def duration_line(text: str, start: float, end: float, duration_s: float | None = None) -> str:
    """``Duration: "TEXT" => [START, END] (D seconds);``.

    ``duration_s`` defaults to ``end - start``.
    """
    d = float(end) - float(start) if duration_s is None else float(duration_s)
    return (
        f'{PREFIXES["duration"]} "{text}" => '
        f"[{format_time(start)}, {format_time(end)}] ({d + 0.0:.2f} seconds);"
    )


def _seg_fields(seg: Any) -> tuple[str, float, float, float | None]:
    if isinstance(seg, Mapping):
        return seg["text"], seg["start"], seg["end"], seg.get("duration_s")
    if isinstance(seg, (tuple, list)):
        return (seg[0], seg[1], seg[2], seg[3] if len(seg) > 3 else None)
    return seg.text, seg.start, seg.end, getattr(seg, "duration_s", None)


def render_cue_text(
    *,
    loudness_time: float | None = None,
    loudness_direction: str | None = "decrease",
    pitch_time: float | None = None,
    segments: Iterable[Any] = (),
    include: Collection[str] | None = None,
    wording: str = DEFAULT_CUE_WORDING,
) -> str:
    """The cue block of one clip from its numbers.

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
        The cue kinds to render, a subset of ``{"loudness", "pitch",
        "duration"}`` (or a comma-separated string); default all.
    wording:
        How the loudness line names the change (:func:`loudness_line`).

    Returns
    -------
    str
        The lines joined by ``\\n``, no trailing newline.
    """
    inc = _include(include)
    lines: list[str] = []
    if "loudness" in inc:
        lines.append(loudness_line(loudness_time, loudness_direction, wording))
    if "pitch" in inc:
        lines.append(pitch_line(pitch_time))
    if "duration" in inc:
        for seg in segments:
            text, start, end, dur = _seg_fields(seg)
            lines.append(duration_line(text, start, end, dur))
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
    return render_cue_text(
        loudness_time=cues_row.get("loudness_time"),
        loudness_direction=cues_row.get("loudness_direction"),
        pitch_time=cues_row.get("pitch_time"),
        segments=segs,
        include=include,
        wording=wording,
    )


def replace_cue_lines(
    cue_text: str, *, loudness: str | None = None, pitch: str | None = None
) -> str:
    """``cue_text`` with its ``Large loudness`` and/or ``Large pitch`` line replaced.

    Parameters
    ----------
    cue_text:
        A clip's block.
    loudness, pitch:
        The new line of that kind (:func:`loudness_line`, :func:`pitch_line`);
        ``None`` keeps the block's own.
    """
    out = []
    for line in cue_text.split("\n"):
        if loudness is not None and line.startswith(PREFIXES["loudness"]):
            line = loudness
        elif pitch is not None and line.startswith(PREFIXES["pitch"]):
            line = pitch
        out.append(line)
    return "\n".join(out)


def filter_cue_text(cue_text: str, include: Collection[str] | None = None) -> str:
    """Keep only the lines of ``cue_text`` whose cue kind is in ``include``."""
    inc = _include(include)
    keep = tuple(PREFIXES[k] for k in CUE_KINDS if k in inc)
    return "\n".join(line for line in cue_text.split("\n") if line.startswith(keep))
