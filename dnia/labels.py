"""Human label distributions rho* for the confidence measure.

The paper's confidence C(rho) = 1 / KL(rho || rho*) needs rho*(y) > 0 for
every option.  The public release carries one majority label per clip, not
the 20 annotators' votes, so:

* from a single label, rho* is a smoothed one-hot: ``1 - eps`` on the label
  and ``eps / 4`` on each other option (:data:`EPS` = 0.05, the weight of one
  vote out of 20, spread over the four other options);
* from vote counts (a votes CSV ``clip_id,annotator,choice``), rho* is the
  normalised counts; only where some count is zero is it smoothed the same
  way: ``(1 - eps) * counts / total`` plus ``eps`` shared equally by the
  zero-count options.  A unanimous vote therefore gives exactly the smoothed
  one-hot of its label.

``label_source`` records which rule made each distribution.
"""

from __future__ import annotations

import csv
from collections.abc import Iterable, Sequence
from pathlib import Path

from dnia.errors import AnnotationError
from dnia.vocabulary import LETTERS

#: Smoothing mass: one vote of the paper's 20 annotators.
EPS = 0.05


def majority_source(eps: float = EPS) -> str:
    """The ``label_source`` of a distribution smoothed from one majority label."""
    return f"majority, smoothed eps={eps:g}"


def smoothed_one_hot(label: int, eps: float = EPS, n: int = 5) -> list[float]:
    """A one-hot over ``n`` options with ``eps`` spread over the others.

    Parameters
    ----------
    label:
        Index of the chosen option, 0 .. n-1.
    eps:
        Total mass given to the other options, 0 < eps < 1.

    Returns
    -------
    list of float
        ``n`` strictly positive values summing to 1.
    """
    if not 0 < eps < 1:
        raise ValueError(f"eps must be in (0, 1), got {eps}")
    if not 0 <= label < n:
        raise ValueError(f"label must be in 0..{n - 1}, got {label}")
    other = eps / (n - 1)
    return [1.0 - eps if i == label else other for i in range(n)]


def distribution_from_votes(counts: Sequence[int], eps: float = EPS) -> tuple[list[float], str]:
    """rho* from vote counts over A..E, and its ``label_source``.

    Returns the normalised counts (``label_source`` ``"votes"``) or, where a
    count is zero, the smoothed version (``"votes, smoothed eps=..."``).
    """
    counts = [int(c) for c in counts]
    if len(counts) != 5 or any(c < 0 for c in counts):
        raise ValueError(f"expected 5 non-negative counts, got {counts}")
    total = sum(counts)
    if total == 0:
        raise ValueError("no votes")
    zeros = [i for i, c in enumerate(counts) if c == 0]
    if not zeros:
        return [c / total for c in counts], "votes"
    dist = [(1.0 - eps) * c / total for c in counts]
    for i in zeros:
        dist[i] = eps / len(zeros)
    return dist, f"votes, smoothed eps={eps:g}"


#: One vote: (clip id, annotator, the release letter chosen).
Vote = tuple[str, str, str]


def vote_counts(votes: Iterable[Vote]) -> dict[str, list[int]]:
    """Counts over A..E by clip id, in first-seen clip order."""
    counts: dict[str, list[int]] = {}
    for clip, _, choice in votes:
        counts.setdefault(clip, [0] * 5)[LETTERS.index(choice)] += 1
    return counts


def read_votes(path: str | Path) -> dict[str, list[int]]:
    """Read a votes CSV (``clip_id,annotator,choice``) into counts per clip.

    Raises
    ------
    AnnotationError
        As :func:`read_vote_rows`.
    """
    return vote_counts(read_vote_rows(path))


def read_vote_rows(path: str | Path) -> list[Vote]:
    """Read a votes CSV (``clip_id,annotator,choice``, further columns ignored), one tuple per vote.

    Raises
    ------
    AnnotationError
        Naming the file, the row and the field: a missing column, a choice
        outside A-E, an empty clip id, or an annotator voting twice on a clip.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise AnnotationError(
            f"{path}: cannot read the votes file ({exc})", file=str(path)
        ) from None
    reader = csv.DictReader(text.splitlines())
    names = {(n or "").strip().lower(): n for n in (reader.fieldnames or [])}
    missing = [c for c in ("clip_id", "annotator", "choice") if c not in names]
    if missing:
        raise AnnotationError(
            f"{path} row 1: missing column(s) {', '.join(missing)}; expected clip_id,annotator,choice",
            file=str(path),
            row=1,
        )
    votes: list[Vote] = []
    seen: set[tuple[str, str]] = set()
    for row_no, row in enumerate(reader, start=2):
        clip = (row[names["clip_id"]] or "").strip()
        annotator = (row[names["annotator"]] or "").strip()
        choice = (row[names["choice"]] or "").strip().upper()
        if not clip:
            raise AnnotationError(
                f"{path} row {row_no} field 'clip_id': empty", file=str(path), row=row_no
            )
        if choice not in LETTERS:
            raise AnnotationError(
                f"{path} row {row_no} ({clip}) field 'choice': {choice!r}; expected one letter A-E",
                file=str(path),
                row=row_no,
                field="choice",
            )
        if (clip, annotator) in seen:
            raise AnnotationError(
                f"{path} row {row_no} ({clip}) field 'annotator': {annotator!r} already voted on this clip",
                file=str(path),
                row=row_no,
                field="annotator",
            )
        seen.add((clip, annotator))
        votes.append((clip, annotator, choice))
    return votes
