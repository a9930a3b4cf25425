"""Where a DNIA root keeps its listeners' votes, and how they are read without SQLAlchemy.

``ROOT/votes/votes.sqlite`` (the listening study's default database) is read
through :mod:`sqlite3` in read-only mode, a study may be running; else
``ROOT/votes/votes.csv``.  Standard library only, below every command that
must know whether a clip has votes before it changes the clip
(:mod:`dnia.voted_clips`) and below the loader's rho*
(:mod:`dnia.annotate.evidence`).
"""

from __future__ import annotations

import sqlite3
from pathlib import Path

from dnia.errors import AnnotationError
from dnia.labels import Vote, VoteRecord
from dnia.vocabulary import LETTERS

#: The folder of a root that holds the study's votes.
VOTES_DIR = "votes"
#: The default database file in it.
DB_NAME = "votes.sqlite"
#: A votes CSV in it, read where there is no database.
CSV_NAME = "votes.csv"
#: The columns of ``votes`` read beside clip, name and choice where the database has them
#: (schema version 2 on; null on older votes: :mod:`dnia.annotate.tables`).
_META_COLUMNS = ("choices_sha256", "transcript_sha256", "heard", "heard_reason", "discarded_at")


def _votes_sql(have: set[str]) -> str:
    """The query that reads every vote (not the timed-out presentations) of the store's tables."""
    extra = ", ".join(f"v.{c}" if c in have else f"NULL AS {c}" for c in _META_COLUMNS)
    return (
        f"SELECT v.clip_id, a.name, v.choice, {extra} FROM votes v "
        "JOIN annotators a ON a.id = v.annotator_id "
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
    """``(clip_id, annotator, choice)`` of every vote in a ``dnia annotate`` SQLite database.

    Every vote read, whatever it was cast on (:func:`read_db_records`).
    """
    return [r.vote for r in read_db_records(path)]


def read_db_records(path: str | Path) -> list[VoteRecord]:
    """Every vote in a ``dnia annotate`` SQLite database, opened read-only, with its hashes.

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
        have = {row[1] for row in con.execute("PRAGMA table_info(votes)")}
        rows = con.execute(_votes_sql(have)).fetchall()
    except sqlite3.Error as exc:
        raise AnnotationError(
            f"{path}: not a dnia annotate votes database ({exc})", file=str(path)
        ) from None
    finally:
        con.close()
    bad = [r for r in rows if r[2] not in LETTERS]
    if bad:
        clip, who, choice = bad[0][:3]
        raise AnnotationError(
            f"{path}: clip {clip}, annotator {who!r}: choice {choice!r}; expected one letter A-E",
            file=str(path),
        )
    return [
        VoteRecord(
            str(c),
            str(a),
            str(x),
            choices_sha256=opts,
            transcript_sha256=shown,
            heard=None if heard is None else bool(heard),
            heard_reason=why,
            discarded=dropped is not None,
        )
        for c, a, x, opts, shown, heard, why, dropped in rows
    ]
