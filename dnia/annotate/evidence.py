"""The votes a DNIA root holds, and rho* from them (standard library only).

This is what :func:`dnia.load_dataset`, ``dnia export`` and ``dnia eval``
read; it needs neither SQLAlchemy nor the web app.  Where the votes come
from, first match wins:

1. an explicit votes CSV (``votes_path``, the ``--votes`` option), else
2. ``ROOT/votes/votes.sqlite``, the listening study's default database,
   read through :mod:`sqlite3` in read-only mode (a study may be running), else
3. ``ROOT/votes/votes.csv`` (a study served from PostgreSQL, exported there).

Timed-out presentations are not votes and are not read.  A clip without
votes keeps its majority-label distribution.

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
import sqlite3
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

from dnia.errors import AnnotationError, DniaError
from dnia.labels import EPS, Vote, read_vote_rows, vote_counts
from dnia.vocabulary import LETTERS

#: The folder of a root that holds the study's votes.
VOTES_DIR = "votes"
#: The default database file in it.
DB_NAME = "votes.sqlite"
#: A votes CSV in it, read where there is no database.
CSV_NAME = "votes.csv"
#: The rules that turn votes into rho*, the default first.
RHO_CHOICES: tuple[str, ...] = ("votes", "dawid-skene")

#: The query that reads every vote (not the timed-out presentations) of the store's tables.
_VOTES_SQL = (
    "SELECT v.clip_id, a.name, v.choice FROM votes v JOIN annotators a ON a.id = v.annotator_id "
    "WHERE v.choice IS NOT NULL ORDER BY v.clip_id, a.name"
)


def default_db_path(root: str | Path) -> Path:
    """``ROOT/votes/votes.sqlite``: where ``dnia annotate`` keeps its votes by default."""
    return Path(root) / VOTES_DIR / DB_NAME


def root_votes_file(root: str | Path) -> Path | None:
    """The votes file of ``root`` that is read without an explicit CSV, or None."""
    db = default_db_path(root)
    if db.is_file():
        return db
    csv_path = Path(root) / VOTES_DIR / CSV_NAME
    return csv_path if csv_path.is_file() else None


@dataclass(frozen=True)
class VoteEvidence:
    """Every vote read for a root, and the file it came from.

    Attributes
    ----------
    votes:
        ``(clip_id, annotator, choice)`` per vote, sorted.
    origin:
        The CSV or database file they were read from.
    """

    votes: tuple[Vote, ...]
    origin: Path

    def counts(self) -> dict[str, list[int]]:
        """Vote counts over A..E by clip id."""
        return vote_counts(self.votes)

    def fingerprint(self) -> str:
        """sha256 of the votes themselves (not the file: a database's bytes move with its WAL)."""
        blob = "\n".join("\x1f".join(v) for v in self.votes).encode("utf-8")
        return hashlib.sha256(blob).hexdigest()


def _read_only_uri(path: Path) -> str:
    """The URI that reads ``path`` without writing anything beside it.

    A WAL database has its ``-wal`` file while any connection has it open (a
    study being served, or one that crashed).  Then the reader joins it
    read-only and sees every committed vote.  Without that file nobody has
    the database open, and ``immutable=1`` reads the file as it is, without
    creating the ``-wal`` and ``-shm`` companions a read-only WAL reader
    would otherwise leave in ``votes/``.
    """
    uri = path.resolve().as_uri()
    if Path(f"{path}-wal").exists():
        return f"{uri}?mode=ro"
    return f"{uri}?mode=ro&immutable=1"


def read_db_votes(path: str | Path) -> list[Vote]:
    """Every vote in a ``dnia annotate`` SQLite database, opened read-only.

    Raises
    ------
    AnnotationError
        When the file is not such a database (naming it).
    """
    path = Path(path)
    try:
        con = sqlite3.connect(_read_only_uri(path), uri=True, timeout=30)
    except sqlite3.Error as exc:
        raise AnnotationError(
            f"{path}: cannot open the votes database ({exc})", file=str(path)
        ) from None
    try:
        rows = con.execute(_VOTES_SQL).fetchall()
    except sqlite3.Error as exc:
        raise AnnotationError(
            f"{path}: not a dnia annotate votes database ({exc})", file=str(path)
        ) from None
    finally:
        con.close()
    bad = [r for r in rows if r[2] not in LETTERS]
    if bad:
        clip, who, choice = bad[0]
        raise AnnotationError(
            f"{path}: clip {clip}, annotator {who!r}: choice {choice!r}; expected one letter A-E",
            file=str(path),
        )
    return [(str(c), str(a), str(x)) for c, a, x in rows]


def read_evidence(root: str | Path, votes_path: str | Path | None = None) -> VoteEvidence | None:
    """The votes for ``root``: ``votes_path`` if given, else the root's own (module docstring).

    Returns None where there is no votes file or it holds no vote.
    """
    path = Path(votes_path) if votes_path is not None else root_votes_file(root)
    if path is None:
        return None
    is_db = votes_path is None and path.name == DB_NAME
    votes = read_db_votes(path) if is_db else read_vote_rows(path)
    if not votes:
        return None
    return VoteEvidence(tuple(sorted(votes)), path)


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
    root: str | Path, votes_path: str | Path | None = None, rho: str = "votes"
) -> tuple[VoteEvidence | None, Mapping[str, tuple[list[float], str]] | None]:
    """The votes of ``root`` and, for ``rho="dawid-skene"``, their distributions.

    With ``rho="votes"`` the second value is None: the clips table makes rho*
    from the counts itself.
    """
    check_rho(rho)
    evidence = read_evidence(root, votes_path)
    if evidence is None and rho != "votes":
        raise DniaError(
            f"rho {rho!r} needs votes: {votes_path or Path(root) / VOTES_DIR} holds none "
            "(collect them with dnia annotate, or pass a votes CSV)"
        )
    if evidence is None or rho == "votes":
        return evidence, None
    return evidence, dawid_skene_distributions(evidence)
