"""The votes a DNIA root holds, and rho* from them (standard library only).

This is what :func:`dnia.load_dataset`, ``dnia export`` and ``dnia eval``
read; it needs neither SQLAlchemy nor the web app.  Where the votes come
from, first match wins:

1. an explicit votes CSV (``votes_path``, the ``--votes`` option), else
2. ``ROOT/votes/votes.sqlite``, the listening study's default database,
   read through :mod:`sqlite3` in read-only mode (a study may be running), else
3. ``ROOT/votes/votes.csv`` (a study served from PostgreSQL, exported there).

Timed-out presentations are not votes and are not read.  A clip without
votes keeps its majority-label distribution.  Which of the votes read count
is decided in one place, :func:`dnia.labels.tally_votes`: votes set aside,
cast on other option texts (or another transcription shown) than the clip's
current ones, or cast before the clip could have been heard are left out,
and :attr:`VoteEvidence.notes` says how many and on which clips.

Two rules turn votes into rho* (``rho``):

* ``"votes"`` (the default): the normalised counts, smoothed where a count
  is zero (:func:`dnia.labels.distribution_from_votes`; ``label_source``
  ``votes`` or ``votes, smoothed eps=0.05``);
* ``"dawid-skene"``: the Dawid-Skene posterior over A..E, which weighs each
  listener by their estimated reliability (:mod:`dnia.annotate.dawid_skene`;
  needs the ``annotate`` extra).  rho* must be strictly positive, so where
  some option's posterior is below ``eps / 4`` (the smallest value a smoothed
  one-hot holds) it is mixed with the uniform distribution,
  ``(1 - eps) * p + eps / 5``, and ``label_source`` says
  ``dawid-skene, smoothed eps=0.05``; otherwise it is ``dawid-skene``.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.labels import (
    EPS,
    Vote,
    VoteRecord,
    current_hashes,
    read_vote_records,
    tally_votes,
    vote_counts,
)
from dnia.vote_files import (
    DB_NAME,
    VOTES_DIR,
    read_db_records,
    root_votes_file,
)

#: The rules that turn votes into rho*, the default first.
RHO_CHOICES: tuple[str, ...] = ("votes", "dawid-skene")


@dataclass(frozen=True)
class VoteEvidence:
    """Every vote read for a root, and the file it came from.

    Attributes
    ----------
    votes:
        ``(clip_id, annotator, choice)`` per vote that counts, sorted
        (:func:`dnia.labels.tally_votes`).
    origin:
        The CSV or database file they were read from.
    notes:
        At most two lines: the votes left out and why, and the votes whose
        options cannot be checked (:meth:`dnia.labels.VoteTally.notes`).
    read:
        Every vote read, the uncounted ones too (what the cache key hashes).
    """

    votes: tuple[Vote, ...]
    origin: Path
    notes: tuple[str, ...] = ()
    read: tuple[VoteRecord, ...] = ()

    def counts(self) -> dict[str, list[int]]:
        """Vote counts over A..E by clip id."""
        return vote_counts(self.votes)

    def fingerprint(self) -> str:
        """sha256 of the votes read (not the file: a database's bytes move with its WAL)."""
        rows = (
            sorted(repr(r) for r in self.read)
            if self.read
            else ["\x1f".join(v) for v in self.votes]
        )
        blob = "\n".join(rows).encode("utf-8")
        return hashlib.sha256(blob).hexdigest()


def read_evidence(
    root: str | Path,
    votes_path: str | Path | None = None,
    *,
    records: Iterable[Any] | None = None,
    keep_unheard: bool = False,
) -> VoteEvidence | None:
    """The votes for ``root``: ``votes_path`` if given, else the root's own (module docstring).

    ``records`` are the annotation's clips (read from ``root`` where not
    given): their current choices and transcriptions are what each vote is
    checked against.  ``keep_unheard`` counts the votes cast before the clip
    could have been heard too.  Returns None where there is no votes file or
    it holds no vote.
    """
    path = Path(votes_path) if votes_path is not None else root_votes_file(root)
    if path is None:
        return None
    is_db = votes_path is None and path.name == DB_NAME
    read = read_db_records(path) if is_db else read_vote_records(path)
    if not read:
        return None
    if records is None:
        from dnia.root import open_root  # deferred: the root's annotation

        records = open_root(root).records()
    choices, transcripts = current_hashes(records)
    tally = tally_votes(read, choices=choices, transcripts=transcripts, keep_unheard=keep_unheard)
    return VoteEvidence(tally.votes, path, tuple(tally.notes(path)), tuple(read))


def check_rho(rho: str) -> str:
    """``rho`` if it names a rule of :data:`RHO_CHOICES`, else a :class:`DniaError`."""
    if rho not in RHO_CHOICES:
        raise DniaError(f"rho {rho!r}: expected one of {', '.join(RHO_CHOICES)}")
    return rho


def dawid_skene_distributions(
    evidence: VoteEvidence, eps: float = EPS
) -> dict[str, tuple[list[float], str]]:
    """rho* and ``label_source`` per voted clip from the Dawid-Skene posterior (module docstring)."""
    from dnia.annotate.dawid_skene import dawid_skene  # deferred: crowd-kit and pandas

    fitted = dawid_skene(evidence.votes)
    return {clip: smooth_posterior(p, eps) for clip, p in fitted.posteriors.items()}


def smooth_posterior(p: list[float], eps: float = EPS) -> tuple[list[float], str]:
    """A posterior over A..E made strictly positive, and its ``label_source``."""
    if min(p) >= eps / 4:
        return list(p), "dawid-skene"
    n = len(p)
    return [(1.0 - eps) * x + eps / n for x in p], f"dawid-skene, smoothed eps={eps:g}"


def label_inputs(
    root: str | Path,
    votes_path: str | Path | None = None,
    rho: str = "votes",
    *,
    records: Iterable[Any] | None = None,
    keep_unheard: bool = False,
) -> tuple[VoteEvidence | None, Mapping[str, tuple[list[float], str]] | None]:
    """The votes of ``root`` that count and, for ``rho="dawid-skene"``, their distributions.

    With ``rho="votes"`` the second value is None: the clips table makes rho*
    from the counts itself.  ``records`` and ``keep_unheard``: :func:`read_evidence`.
    """
    check_rho(rho)
    evidence = read_evidence(root, votes_path, records=records, keep_unheard=keep_unheard)
    if evidence is not None and not evidence.votes and rho != "votes":
        raise DniaError(f"rho {rho!r} needs votes: {evidence.notes[0] if evidence.notes else ''}")
    if evidence is None and rho != "votes":
        raise DniaError(
            f"rho {rho!r} needs votes: {votes_path or Path(root) / VOTES_DIR} holds none "
            "(collect them with dnia annotate, or pass a votes CSV)"
        )
    if evidence is None or rho == "votes":
        return evidence, None
    return evidence, dawid_skene_distributions(evidence)
