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

Which votes count: :func:`tally_votes` is the one place that decides it, for
the loader, ``dnia eval`` and ``dnia export`` alike.  A vote is left out,
and the note says how many and on which clips, when it was set aside
(``--discard-votes``), cast on other option texts than the clip's current
ones (:func:`choices_sha256` differs), cast with another transcription
shown than the current one, or cast before the clip could have been heard
(``heard`` false; kept with ``keep_unheard``).  A vote without an options
hash (stored before dnia kept one, or from a 3-column votes CSV) is counted
as it is, with a note that its options cannot be checked.

The votes CSV (:mod:`dnia.annotate.votes_csv`) neutralises cells a
spreadsheet would run as a formula (:func:`csv_cell`); :func:`read_vote_records`
undoes exactly that (:func:`csv_value`), so names read back as they were.
"""

from __future__ import annotations

import csv
import hashlib
import io
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia.errors import AnnotationError, few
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


def choices_sha256(choices: Sequence[str]) -> str:
    """sha256 of the five option texts A..E as shown: UTF-8, joined by the unit separator.

    The one definition of what a vote's ``choices_sha256`` holds; the loader
    compares it with the hash of the clip's current choices.
    """
    texts = [str(c) for c in choices]
    if len(texts) != 5:
        raise ValueError(f"expected the five option texts A..E, got {len(texts)}")
    return hashlib.sha256("\x1f".join(texts).encode("utf-8")).hexdigest()


def text_sha256(text: str) -> str:
    """sha256 of a text's UTF-8 bytes (a transcription shown, the instructions served)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class VoteRecord:
    """One vote with what it was cast on (what :func:`tally_votes` judges it by).

    ``choices_sha256`` / ``transcript_sha256`` are None where unknown (a vote
    stored before dnia kept them, a CSV without the columns) or, for the
    transcript, where none was shown; ``heard`` is None where not checked.
    """

    clip_id: str
    annotator: str
    choice: str
    choices_sha256: str | None = None
    transcript_sha256: str | None = None
    heard: bool | None = None
    heard_reason: str | None = None
    discarded: bool = False

    @property
    def vote(self) -> Vote:
        """``(clip_id, annotator, choice)``."""
        return (self.clip_id, self.annotator, self.choice)


#: Why :func:`tally_votes` leaves a vote out, in the order it checks, and how a note says it.
LEFT_OUT: dict[str, str] = {
    "discarded": "set aside with --discard-votes",
    "options": "cast on other option texts than the clip's current ones",
    "transcript": "cast with another transcription shown than the clip's current one",
    "unheard": "cast before the clip could have been heard (keep them: keep_unheard=True, "
    "--keep-unheard)",
}


@dataclass(frozen=True)
class VoteTally:
    """The votes that count, and those left out (:func:`tally_votes`).

    Attributes
    ----------
    votes:
        ``(clip_id, annotator, choice)`` of every vote that counts, sorted.
    left_out:
        Reason (a key of :data:`LEFT_OUT`) -> the clip id of each vote left out for it.
    unchecked:
        The clip id of each counted vote whose options cannot be checked (no hash).
    """

    votes: tuple[Vote, ...]
    left_out: dict[str, tuple[str, ...]] = field(default_factory=dict)
    unchecked: tuple[str, ...] = ()

    def counts(self) -> dict[str, list[int]]:
        """Counts over A..E by clip id of the votes that count."""
        return vote_counts(self.votes)

    def notes(self, origin: str | Path) -> list[str]:
        """At most two lines for the user: what was left out, and what cannot be checked."""
        out = []
        n_out = sum(len(v) for v in self.left_out.values())
        if n_out:
            parts = [
                f"{len(clips)} {LEFT_OUT[why]} ({few(list(dict.fromkeys(clips)))})"
                for why, clips in self.left_out.items()
                if clips
            ]
            total = n_out + len(self.votes)
            out.append(f"{origin}: {n_out} of {total} votes left out: " + "; ".join(parts))
        if self.unchecked:
            clips = list(dict.fromkeys(self.unchecked))
            out.append(
                f"{origin}: {len(self.unchecked)} votes on {len(clips)} clips ({few(clips)}) carry "
                "no hash of their options (stored before dnia kept one, or a votes CSV without "
                "the choices_sha256 column): their options cannot be checked; counted as they are"
            )
        return out


def _left_out_why(
    r: VoteRecord,
    choices: Mapping[str, str | None],
    transcripts: Mapping[str, str | None],
    keep_unheard: bool,
) -> str | None:
    if r.discarded:
        return "discarded"
    now = choices.get(r.clip_id)
    if r.choices_sha256 is not None and now is not None and r.choices_sha256 != now:
        return "options"
    shown = r.transcript_sha256
    if shown is not None and r.clip_id in transcripts and shown != transcripts[r.clip_id]:
        return "transcript"
    if r.heard is False and not keep_unheard:
        return "unheard"
    return None


def tally_votes(
    records: Iterable[VoteRecord],
    *,
    choices: Mapping[str, str | None],
    transcripts: Mapping[str, str | None],
    keep_unheard: bool = False,
) -> VoteTally:
    """The votes that count towards rho* (module docstring), and why the others do not.

    Parameters
    ----------
    records:
        Every vote read (:func:`read_vote_records`, or the study's database).
    choices:
        Clip id -> :func:`choices_sha256` of its current choices (None: the
        clip has none; its votes are not checked).
    transcripts:
        Clip id -> :func:`text_sha256` of its current transcription.
    keep_unheard:
        Count the votes cast before the clip could have been heard too.
    """
    kept: list[Vote] = []
    left_out: dict[str, list[str]] = {}
    unchecked: list[str] = []
    for r in records:
        why = _left_out_why(r, choices, transcripts, keep_unheard)
        if why is not None:
            left_out.setdefault(why, []).append(r.clip_id)
            continue
        kept.append(r.vote)
        if r.choices_sha256 is None:
            unchecked.append(r.clip_id)
    order = {k: i for i, k in enumerate(LEFT_OUT)}
    return VoteTally(
        tuple(sorted(kept)),
        {k: tuple(v) for k, v in sorted(left_out.items(), key=lambda kv: order[kv[0]])},
        tuple(unchecked),
    )


def current_hashes(
    records: Iterable[Any],
) -> tuple[dict[str, str | None], dict[str, str | None]]:
    """Each clip's current :func:`choices_sha256` and :func:`text_sha256` of its transcription.

    ``records`` are the annotation's clips (:class:`dnia.sources.ClipRecord`:
    ``clip_id``, ``choices``, ``transcription``); a clip without its five
    choices maps to None (its votes' options are not checked).
    """
    choices: dict[str, str | None] = {}
    transcripts: dict[str, str | None] = {}
    for rec in records:
        clip = str(rec.clip_id)
        texts = tuple(rec.choices or ())
        choices[clip] = choices_sha256(texts) if len(texts) == 5 else None
        transcripts[clip] = text_sha256(str(rec.transcription or ""))
    return choices, transcripts


#: A cell's first characters a spreadsheet reads as a formula (OWASP's CSV injection list),
#: and the quote :func:`csv_cell` prefixes with (escaped too, so that it can be undone).
CSV_FORMULA_START = ("=", "+", "-", "@", "\t", "\r", "'")


def csv_cell(value: str) -> str:
    """``value`` safe in a spreadsheet: a single quote before a formula's first character."""
    return "'" + value if value.startswith(CSV_FORMULA_START) else value


def csv_value(cell: str) -> str:
    """The value :func:`csv_cell` wrote ``cell`` for: exactly that one quote removed."""
    if len(cell) >= 2 and cell[0] == "'" and cell[1:].startswith(CSV_FORMULA_START):
        return cell[1:]
    return cell


def read_votes(path: str | Path) -> dict[str, list[int]]:
    """Read a votes CSV (``clip_id,annotator,choice``) into counts per clip (every row).

    Raises
    ------
    AnnotationError
        As :func:`read_vote_rows`.
    """
    return vote_counts(read_vote_rows(path))


def read_vote_rows(path: str | Path) -> list[Vote]:
    """Read a votes CSV (``clip_id,annotator,choice``, further columns ignored), one tuple per vote.

    Every row, whatever its hashes say (:func:`read_vote_records` has them).

    Raises
    ------
    AnnotationError
        As :func:`read_vote_records`.
    """
    return [r.vote for r in read_vote_records(path)]


def _flag(path: Path, row_no: int, name: str, text: str) -> bool | None:
    value = text.strip().lower()
    if value in ("", "none", "null"):
        return None
    if value in ("true", "1", "yes"):
        return True
    if value in ("false", "0", "no"):
        return False
    raise AnnotationError(
        f"{path} row {row_no} field {name!r}: {text!r}; expected true, false or empty",
        file=str(path),
        row=row_no,
        field=name,
    )


def _read_csv_rows(path: Path) -> tuple[list[dict[str, str]], dict[str, str]]:
    """The rows of a votes CSV and its columns (lowercased name -> name as written)."""
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise AnnotationError(
            f"{path}: cannot read the votes file ({exc})", file=str(path)
        ) from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    names = {(n or "").strip().lower(): n for n in (reader.fieldnames or [])}
    missing = [c for c in ("clip_id", "annotator", "choice") if c not in names]
    if missing:
        raise AnnotationError(
            f"{path} row 1: missing column(s) {', '.join(missing)}; expected clip_id,annotator,choice",
            file=str(path),
            row=1,
        )
    return list(reader), names


def _record(
    path: Path, row_no: int, row: Mapping[str, str], names: Mapping[str, str]
) -> VoteRecord:
    def cell(name: str) -> str:
        return csv_value((row.get(names[name]) or "").strip()) if name in names else ""

    clip, choice = cell("clip_id"), cell("choice").upper()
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
    return VoteRecord(
        clip,
        cell("annotator"),
        choice,
        choices_sha256=cell("choices_sha256").lower() or None,
        transcript_sha256=cell("transcript_sha256").lower() or None,
        heard=_flag(path, row_no, "heard", cell("heard")),
        heard_reason=cell("heard_reason") or None,
        discarded=bool(cell("discarded_at")),
    )


def read_vote_records(path: str | Path) -> list[VoteRecord]:
    """Read a votes CSV, one :class:`VoteRecord` per row.

    ``clip_id,annotator,choice`` are required; ``choices_sha256``,
    ``transcript_sha256``, ``heard``, ``heard_reason`` and ``discarded_at``
    are read where present (``dnia annotate export`` writes them).  Each
    cell's formula guard (:func:`csv_cell`) is undone.

    Raises
    ------
    AnnotationError
        Naming the file, the row and the field: a missing column, a choice
        outside A-E, an empty clip id, a ``heard`` that is not true/false, or
        an annotator voting twice on a clip.
    """
    path = Path(path)
    rows, names = _read_csv_rows(path)
    records: list[VoteRecord] = []
    seen: set[tuple[str, str]] = set()
    for row_no, row in enumerate(rows, start=2):
        r = _record(path, row_no, row, names)
        if (r.clip_id, r.annotator) in seen:
            raise AnnotationError(
                f"{path} row {row_no} ({r.clip_id}) field 'annotator': {r.annotator!r} already "
                "voted on this clip",
                file=str(path),
                row=row_no,
                field="annotator",
            )
        seen.add((r.clip_id, r.annotator))
        records.append(r)
    return records
