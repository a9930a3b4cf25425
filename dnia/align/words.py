"""Map a backend's words onto the release words, and fill gaps by interpolation.

The release words of a transcription are its whitespace tokens with their
punctuation (:func:`dnia.align.base.release_words`).  Backends see other
tokens: whisperx drops or keeps punctuation depending on its release and has
given no time to numbers and symbols in several; pocketsphinx knows only the
words of its dictionary, in lower case; a re-transcription has its own words
altogether.  :func:`map_to_release` puts the backend's times back onto the
release words:

1. Both word lists are normalised (:func:`normalise_word`: NFKC, case folded,
   letters and digits only; a word with neither, such as ``"&"``, keeps its
   symbols).
2. Where the normalised lists are equal, word ``i`` takes backend word ``i``.
3. Otherwise the two character strings (a word separator between words) are
   aligned by minimum edit distance (unit costs; a separator only pairs with a
   separator).  Each backend character carries a share of its word's span
   (``[start, end]`` cut evenly over its characters), and a release word spans
   the shares of the backend characters paired with its own (matched or
   substituted).  Splits and merges (``"schoolura.com"`` against ``"school"
   "ura.com"``) and misrecognitions (``"hole"`` against ``"hall"``) so keep a
   time; a release word none of whose characters pairs with a timed backend
   character gets ``start``/``end`` ``None`` and status ``"missing"``.

Times stay in order when the backend's are: the pairing is monotonic and a
backend word's character shares increase.  :func:`fill_missing_times` is the
documented helper for consumers that need a time for every word; the raw
result stays available.
"""

from __future__ import annotations

import math
import unicodedata
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from dnia.align.base import AlignedWord, Alignment, WordStatus

#: Status values of the ``words`` table.
ALIGNED: WordStatus = "aligned"
INTERPOLATED: WordStatus = "interpolated"
MISSING: WordStatus = "missing"

_SEPARATOR = -1


@dataclass(frozen=True)
class BackendWord:
    """One word as a backend gave it, times in seconds from the clip's start (or None)."""

    text: str
    start: float | None
    end: float | None
    score: float | None = None


def normalise_word(word: str) -> str:
    """The form two spellings of a word are compared in.

    NFKC, case folded, only letters and digits kept (``"A,"`` -> ``"a"``,
    ``"you're"`` -> ``"youre"``).  A word with no letter or digit keeps its
    non-space characters (``"&"`` -> ``"&"``) so symbols can still match a
    backend that kept them.
    """
    w = unicodedata.normalize("NFKC", word).casefold()
    kept = "".join(ch for ch in w if ch.isalnum())
    if kept:
        return kept
    return "".join(ch for ch in w if not ch.isspace())


def _timed(w: BackendWord) -> bool:
    return (
        w.start is not None
        and w.end is not None
        and math.isfinite(w.start)
        and math.isfinite(w.end)
        and w.end >= w.start
    )


def _edit_matrix(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Levenshtein distance matrix, shape (len(a)+1, len(b)+1), int32.

    Substitution costs 1 between characters and 2 between a character and a
    separator (never cheaper than a deletion plus an insertion), 0 for equal
    symbols.  Each row is computed in a vectorised way: the insertion chain
    ``D[i, j] = min(D[i, j-1] + 1, ...)`` is a running minimum of ``A - j``.
    """
    n, m = len(a), len(b)
    d = np.empty((n + 1, m + 1), dtype=np.int32)
    d[0] = np.arange(m + 1, dtype=np.int32)
    idx = np.arange(m + 1, dtype=np.int32)
    b_sep = b == _SEPARATOR
    for i in range(1, n + 1):
        ai = a[i - 1]
        sub = np.where(b == ai, 0, np.where(b_sep | (ai == _SEPARATOR), 2, 1)).astype(np.int32)
        cand = np.empty(m + 1, dtype=np.int32)
        cand[0] = i
        cand[1:] = np.minimum(d[i - 1, 1:] + 1, d[i - 1, :-1] + sub)
        d[i] = np.minimum.accumulate(cand - idx) + idx
    return d


def _pairs(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int]]:
    """Positions (i, j) paired (matched or substituted) on one minimum-cost path."""
    d = _edit_matrix(a, b)
    i, j = len(a), len(b)
    out: list[tuple[int, int]] = []
    while i > 0 and j > 0:
        ai, bj = a[i - 1], b[j - 1]
        if ai == bj:
            sub = 0
        elif ai == _SEPARATOR or bj == _SEPARATOR:
            sub = 2
        else:
            sub = 1
        if d[i, j] == d[i - 1, j - 1] + sub and sub < 2:
            out.append((i - 1, j - 1))
            i, j = i - 1, j - 1
        elif d[i, j] == d[i - 1, j] + 1:
            i -= 1
        elif d[i, j] == d[i, j - 1] + 1:
            j -= 1
        else:  # a separator substituted at cost 2 (equal to an indel pair)
            i, j = i - 1, j - 1
    out.reverse()
    return out


def _char_sequence(words: Sequence[str]) -> tuple[np.ndarray, list[tuple[int, int, int]]]:
    """Code points of ``words`` joined by separators, and (word, char, length) per position."""
    codes: list[int] = []
    owner: list[tuple[int, int, int]] = []
    for wi, w in enumerate(words):
        if codes:
            codes.append(_SEPARATOR)
            owner.append((-1, 0, 0))
        for k, ch in enumerate(w):
            codes.append(ord(ch))
            owner.append((wi, k, len(w)))
    return np.asarray(codes, dtype=np.int64), owner


def _fraction(start: float, end: float, k: int, n: int) -> float:
    """The time ``k / n`` of the way from ``start`` to ``end`` (s), exactly the ends at 0 and n.

    ``start + (end - start) * n / n`` can miss ``end`` by a rounding step,
    which would put a word past the backend word it came from.
    """
    if k <= 0:
        return start
    if k >= n:
        return end
    return min(max(start + (end - start) * k / n, start), end)


def map_to_release(release: Sequence[str], backend: Sequence[BackendWord]) -> list[AlignedWord]:
    """The release words with the times of the backend's words (see the module docstring).

    Parameters
    ----------
    release:
        The release words, in order.
    backend:
        The backend's words in time order, with times in seconds (or None).

    Returns
    -------
    list of AlignedWord
        One per release word, in order; ``status`` ``"aligned"`` or
        ``"missing"`` (``start``/``end``/``score`` None).
    """
    r_norm = [normalise_word(w) for w in release]
    b_norm = [normalise_word(w.text) for w in backend]
    out = [AlignedWord(w, None, None, None, MISSING) for w in release]
    if not release or not backend:
        return out
    if r_norm == b_norm:
        for i, bw in enumerate(backend):
            if _timed(bw):
                out[i] = AlignedWord(release[i], float(bw.start), float(bw.end), bw.score, ALIGNED)
        return out

    r_codes, r_owner = _char_sequence(r_norm)
    b_codes, b_owner = _char_sequence(b_norm)
    if len(r_codes) == 0 or len(b_codes) == 0:
        return out
    starts: dict[int, float] = {}
    ends: dict[int, float] = {}
    scores: dict[int, list[float]] = {}
    for ri, bi in _pairs(r_codes, b_codes):
        rw = r_owner[ri][0]
        bw_index, k, length = b_owner[bi]
        if rw < 0 or bw_index < 0:
            continue
        bw = backend[bw_index]
        if not _timed(bw):
            continue
        c0 = _fraction(float(bw.start), float(bw.end), k, length)
        c1 = _fraction(float(bw.start), float(bw.end), k + 1, length)
        starts[rw] = min(starts.get(rw, c0), c0)
        ends[rw] = max(ends.get(rw, c1), c1)
        if bw.score is not None and math.isfinite(bw.score):
            scores.setdefault(rw, []).append(float(bw.score))
    for rw, s in starts.items():
        sc = scores.get(rw)
        out[rw] = AlignedWord(release[rw], s, ends[rw], float(np.mean(sc)) if sc else None, ALIGNED)
    return out


def _has_time(w: AlignedWord) -> bool:
    return w.start is not None and w.end is not None and w.status != MISSING


def fill_missing_times(words: Sequence[AlignedWord], duration_s: float) -> list[AlignedWord]:
    """A copy of ``words`` where every word without a time gets one from its neighbours.

    A run of words without a time between two timed words shares the gap
    ``[previous end, next start]``, each word a part proportional to its
    normalised length (at least one character); a run at the start of the
    clip shares ``[0, next start]``, one at the end ``[previous end,
    duration_s]``, and a clip with no timed word at all spreads its words over
    ``[0, duration_s]``.  Filled words get status ``"interpolated"`` and score
    None; timed words are returned unchanged.  The input is not modified.

    Parameters
    ----------
    words:
        The aligned words of one clip, in order (times in seconds).
    duration_s:
        The clip's length in seconds (the bound for a run at the end).
    """
    if not math.isfinite(duration_s) or duration_s < 0:
        raise ValueError(f"duration_s must be a finite number of seconds >= 0, got {duration_s}")
    out = list(words)
    n = len(out)
    i = 0
    while i < n:
        if _has_time(out[i]):
            i += 1
            continue
        j = i
        while j < n and not _has_time(out[j]):
            j += 1
        left = float(out[i - 1].end) if i > 0 else 0.0
        right = float(out[j].start) if j < n else max(left, float(duration_s))
        right = max(right, left)
        weights = [max(1, len(normalise_word(w.word))) for w in out[i:j]]
        total = float(sum(weights))
        t = left
        for k, wgt in zip(range(i, j), weights):
            t1 = right if k == j - 1 else min(t + (right - left) * wgt / total, right)
            out[k] = replace(out[k], start=t, end=t1, score=None, status=INTERPOLATED)
            t = t1
        i = j
    return out


def interpolate_missing(alignment: Alignment) -> Alignment:
    """``alignment`` with :func:`fill_missing_times` applied; the original is left unchanged.

    Needs ``alignment.duration_s`` (every backend sets it).
    """
    if alignment.duration_s is None:
        raise ValueError("the alignment does not record the clip's duration (duration_s)")
    return replace(alignment, words=fill_missing_times(alignment.words, alignment.duration_s))


def missing_notes(words: Sequence[AlignedWord], why: str) -> list[str]:
    """One note per word without a time: ``word 3 'B,': why``."""
    return [f"word {i} {w.word!r}: {why}" for i, w in enumerate(words) if w.status == MISSING]
