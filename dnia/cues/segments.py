"""Sub-instruction times from a word alignment, and which ones are long.

Times
    The sub-instructions of a clip (:func:`dnia.cues.split_sub_instructions`)
    partition it, as in the paper's cue blocks: the first starts at 0.000,
    each starts where the one before ends, and the last ends at the clip's
    end; times are rounded to the millisecond.  The boundary between two sub-instructions is the end of the last
    timed word of the earlier one, so a pause before a sub-instruction counts
    to it (the paper's in-context example: "Go straight." is [0.000, 0.360]
    and the hesitation belongs to "and err, take the second left").  A
    sub-instruction none of whose words has a time gets its boundary by
    linear interpolation on the word count between the nearest known
    boundaries.  Boundaries never go backwards nor past the clip's end.
Timing
    Each sub-instruction says where its two ends came from (``timing``):
    ``aligned`` when both are known, i.e. the clip's start or end, or the
    end of a word the aligner timed (status ``aligned``); ``interpolated``
    when an end was estimated (its last word had no time of its own, or one
    filled in from its neighbours) while other words of the clip are
    aligned; ``spread`` when no word of the clip is aligned, so every
    boundary is the clip's length spread by word count (an aligner that
    could not align the clip at all).  :func:`has_aligned_word` says which.
Long
    A sub-instruction is *long* (``is_long``) when its duration is at least
    :data:`LONG_RATIO` (1.5) times the median duration of the clip's other
    sub-instructions.  Durations are per sub-instruction, as the paper
    measures them ("the duration of each sub-instruction"), not per word.
    On the paper's cafeteria block this marks 6.88 s, 6.04 s and 6.04 s
    (median of the others 3.80 s), on its lab B block 7.40 s and 5.36 s
    (median of the others 2.64 s), and in its in-context example 3.12 s
    against 0.36 s.  A clip with a single sub-instruction has none long.
    The first and last pieces include the silence before and after the
    speech (they partition the clip), which can make them long.
"""

from __future__ import annotations

import math
import statistics
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dnia.cues.subinstructions import sub_instruction_spans
from dnia.errors import DniaError

#: Duration ratio to the median of the clip's other sub-instructions that makes one long.
LONG_RATIO = 1.5

#: The values of ``segments.timing`` (see the module docstring).
ALIGNED, INTERPOLATED, SPREAD = "aligned", "interpolated", "spread"
TIMINGS: tuple[str, ...] = (ALIGNED, INTERPOLATED, SPREAD)


@dataclass(frozen=True)
class Segment:
    """One sub-instruction with its time span (seconds from the clip's start)."""

    index: int
    text: str
    start: float
    end: float
    first_word: int
    stop_word: int  # one past the last word
    is_long: bool = False
    timing: str = ALIGNED  # aligned | interpolated | spread (see the module docstring)

    @property
    def duration_s(self) -> float:
        """``end - start`` in seconds (to the millisecond, as the times are)."""
        return round(self.end - self.start, 3)


def mark_long(durations: Sequence[float], ratio: float = LONG_RATIO) -> list[bool]:
    """Which durations are at least ``ratio`` times the median of the others.

    Parameters
    ----------
    durations:
        Seconds, one per sub-instruction of a clip.
    ratio:
        > 0.

    Examples
    --------
    >>> mark_long([0.36, 3.12])
    [False, True]
    """
    if not ratio > 0:
        raise ValueError(f"ratio must be > 0, not {ratio!r}")
    d = [float(x) for x in durations]
    if len(d) < 2:
        return [False] * len(d)
    out = []
    for i, x in enumerate(d):
        others = d[:i] + d[i + 1 :]
        med = statistics.median(others)
        out.append(x >= ratio * med - 1e-9 and x > med)
    return out


def _word_time(w: Any, key: str) -> float | None:
    v = w.get(key) if isinstance(w, Mapping) else getattr(w, key, None)
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def word_is_aligned(w: Any) -> bool:
    """True when the aligner itself timed word ``w`` (status ``aligned``, with an end).

    ``w`` is a ``words`` row (dict), an :class:`dnia.align.AlignedWord` or any
    object with ``start``/``end``; one without a ``status`` counts as aligned
    when it has an end.
    """
    status = w.get("status") if isinstance(w, Mapping) else getattr(w, "status", None)
    if status is not None and status != ALIGNED:
        return False
    return _word_time(w, "end") is not None


def has_aligned_word(words: Sequence[Any]) -> bool:
    """True when at least one of ``words`` was timed by the aligner (:func:`word_is_aligned`)."""
    return any(word_is_aligned(w) for w in words)


def build_segments(
    text: str,
    words: Sequence[Any],
    duration_s: float,
    *,
    long_ratio: float = LONG_RATIO,
) -> list[Segment]:
    """The sub-instructions of ``text`` with their times from ``words``.

    Parameters
    ----------
    text:
        The release transcription.
    words:
        One entry per release word (whitespace token of ``text``), in order:
        objects with ``start``/``end`` attributes or dicts with those keys,
        seconds or ``None`` where the aligner gave no time.
    duration_s:
        The clip's duration in seconds.
    long_ratio:
        See :func:`mark_long`.

    Raises
    ------
    DniaError
        When ``words`` does not have one entry per release word.
    """
    if not (isinstance(duration_s, (int, float)) and math.isfinite(duration_s)):
        raise ValueError(f"duration_s must be a finite number, not {duration_s!r}")
    tokens = text.split()
    if len(words) != len(tokens):
        raise DniaError(
            f"the alignment has {len(words)} words but the transcription has {len(tokens)}"
        )
    spans = sub_instruction_spans(text)
    if not spans:
        return []
    edges = _edges(spans, words, max(0.0, float(duration_s)))
    n = len(spans)
    flags = mark_long([edges[i + 1] - edges[i] for i in range(n)], long_ratio)
    timing = _timings(spans, words)
    return [
        Segment(
            index=i,
            text=" ".join(tokens[a:b]),
            start=edges[i],
            end=edges[i + 1],
            first_word=a,
            stop_word=b,
            is_long=flags[i],
            timing=timing[i],
        )
        for i, (a, b) in enumerate(spans)
    ]


def _edges(spans: Sequence[tuple[int, int]], words: Sequence[Any], duration: float) -> list[float]:
    """The ``len(spans) + 1`` segment edges in seconds: 0, each boundary, ``duration``.

    A boundary is the end of the last word before it (estimated where the
    aligner gave none), kept monotone and inside the clip, in milliseconds.
    """
    ends = word_end_estimates(words, duration)
    bounds = [ends[b - 1] for _, b in spans[:-1]]
    edges = [0.0, *bounds, duration]
    # Monotone, inside the clip.
    for i in range(1, len(edges)):
        edges[i] = min(max(edges[i], edges[i - 1]), duration)
    # Milliseconds, as the cue block prints them (aligners resolve 10-20 ms).
    return [round(e, 3) for e in edges]


def _timings(spans: Sequence[tuple[int, int]], words: Sequence[Any]) -> list[str]:
    """Each segment's ``timing``: both ends aligned, one interpolated, or all spread."""
    n = len(spans)
    if not has_aligned_word(words):
        return [SPREAD] * n
    known = [True, *(word_is_aligned(words[b - 1]) for _, b in spans[:-1]), True]
    return [ALIGNED if known[i] and known[i + 1] else INTERPOLATED for i in range(n)]


def word_end_estimates(words: Sequence[Any], duration_s: float) -> list[float]:
    """The end time of every word, estimated where the aligner gave none.

    A word with an ``end`` keeps it; one with only a ``start`` ends there; one
    with neither is placed by linear interpolation on the word position
    between the nearest timed words: from the end of the timed word before it
    (the clip's start where there is none) to the start of the timed word
    after it (the clip's end where there is none), so a run of untimed words
    shares that gap evenly and its last word ends where speech resumes.

    Returns
    -------
    list of float
        Seconds, one per word.
    """
    n = len(words)
    est: list[float | None] = []
    for w in words:
        e = _word_time(w, "end")
        est.append(e if e is not None else _word_time(w, "start"))
    out: list[float] = []
    for i, t in enumerate(est):
        if t is not None:
            out.append(t)
            continue
        lj = next((j for j in range(i - 1, -1, -1) if est[j] is not None), -1)
        lt = est[lj] if lj >= 0 else 0.0
        rj = next((j for j in range(i + 1, n) if est[j] is not None), None)
        if rj is None:
            r_pos, rt = n - 1, float(duration_s)
        else:
            rs = _word_time(words[rj], "start")
            # The next timed word's start is where the word before it ends.
            r_pos, rt = rj - 1, rs if rs is not None else est[rj]
        out.append(lt + (rt - lt) * (i - lj) / (r_pos - lj))
    return out


def segment_rows(clip_id: str, segments: Sequence[Segment]) -> list[dict]:
    """Rows of the ``segments`` table (:data:`dnia.schema.SEGMENTS`)."""
    return [
        {
            "clip_id": clip_id,
            "segment_index": s.index,
            "text": s.text,
            "start": s.start,
            "end": s.end,
            "duration_s": s.duration_s,
            "is_long": s.is_long,
            "timing": s.timing,
        }
        for s in segments
    ]


def word_segment_index(segments: Sequence[Segment], n_words: int) -> list[int | None]:
    """The ``segment_index`` of each release word."""
    out: list[int | None] = [None] * n_words
    for s in segments:
        for i in range(s.first_word, min(s.stop_word, n_words)):
            out[i] = s.index
    return out
