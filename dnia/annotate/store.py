"""The vote store: listeners, their votes and the study's secrets, in an SQL database.

By default SQLite at ``ROOT/votes/votes.sqlite`` in WAL mode with
``synchronous=FULL``: each vote is one ``INSERT ... ON CONFLICT DO UPDATE``
committed (and on disk) before the web app answers, so a vote the browser
saw acknowledged survives ``kill -9`` of the server, and a vote sent twice
(a retry, a double click) stays one row.  Any SQLAlchemy URL works
(``postgresql://user@host/db`` for a study served from several machines;
``postgresql://`` means the psycopg 3 driver the ``annotate`` extra installs).

Tables: :mod:`dnia.annotate.tables`.  Tokens are stored as their sha256
(:mod:`dnia.annotate.tokens`).
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

import sqlalchemy as sa
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from dnia.annotate.evidence import default_db_path
from dnia.annotate.tables import ANNOTATORS, METADATA, STUDY, VOTES
from dnia.annotate.tokens import hash_token, new_token, well_formed
from dnia.errors import DniaError
from dnia.labels import Vote
from dnia.vocabulary import LETTERS

#: The longest annotator name, in characters.
MAX_NAME = 200


class StoreError(DniaError):
    """The vote database cannot be opened or refused a change (names the database)."""


@dataclass(frozen=True)
class Annotator:
    """A listener as the web app needs them."""

    id: int
    name: str
    seed: str
    token_hash: str
    revoked: bool
    current_clip: str | None


class Judged(NamedTuple):
    """One clip a listener has judged: their choice (None: timed out) and when first (Unix s)."""

    clip_id: str
    choice: str | None
    first_voted_at: float


def database_url(root: str | Path, db: str | None = None) -> str:
    """The SQLAlchemy URL of the store: ``db`` if given, else SQLite at ``ROOT/votes/votes.sqlite``."""
    if db:
        if db.startswith("postgresql://"):
            return "postgresql+psycopg://" + db.removeprefix("postgresql://")
        return db
    return f"sqlite:///{default_db_path(root).resolve()}"


def _on_sqlite_connect(dbapi_connection: Any, _record: Any) -> None:
    cur = dbapi_connection.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=FULL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=30000")
    cur.close()


class VoteStore:
    """Listeners and votes in one database (module docstring).

    Parameters
    ----------
    url:
        An SQLAlchemy URL (:func:`database_url`).
    create:
        Create the tables where they are missing (the default); with False
        a database without them is an error.
    """

    def __init__(self, url: str, *, create: bool = True) -> None:
        self.url = url
        shown = sa.engine.make_url(url).render_as_string(hide_password=True)
        self.shown = shown
        try:
            if url.startswith("sqlite"):
                self.engine = sa.create_engine(
                    url, connect_args={"timeout": 30, "check_same_thread": False}
                )
                sa.event.listen(self.engine, "connect", _on_sqlite_connect)
            else:
                self.engine = sa.create_engine(url, pool_pre_ping=True, pool_size=10)
            if create:
                METADATA.create_all(self.engine)
            elif not sa.inspect(self.engine).has_table("votes"):
                raise StoreError(f"{shown}: no votes database here (nothing was served yet)")
        except (SQLAlchemyError, ImportError) as exc:
            raise StoreError(f"{shown}: cannot open the vote database ({_reason(exc)})") from None

    @classmethod
    def for_root(cls, root: str | Path, db: str | None = None, *, create: bool = True) -> VoteStore:
        """The store of ``root``: ``db`` (a URL) or ``ROOT/votes/votes.sqlite`` (folder made)."""
        if not db:
            folder = default_db_path(root).parent
            if not create and not folder.joinpath(default_db_path(root).name).is_file():
                raise StoreError(
                    f"{default_db_path(root)}: no votes database (run dnia annotate invite)"
                )
            folder.mkdir(parents=True, exist_ok=True)
        return cls(database_url(root, db), create=create)

    def close(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()

    def _write(self, statement: Any) -> Any:
        try:
            with self.engine.begin() as con:
                return con.execute(statement)
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: {_reason(exc)}") from None

    def _read(self, statement: Any) -> list[Any]:
        try:
            with self.engine.connect() as con:
                return list(con.execute(statement))
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: {_reason(exc)}") from None

    # --- listeners ------------------------------------------------------------------

    def invite(self, name: str) -> str:
        """Register the listener ``name``; return their token (shown once, stored hashed)."""
        name = check_name(name)
        token = new_token()
        row = {
            "name": name,
            "token_hash": hash_token(token),
            "seed": new_token(),
            "created_at": time.time(),
        }
        try:
            with self.engine.begin() as con:
                con.execute(ANNOTATORS.insert().values(**row))
        except IntegrityError:
            raise StoreError(f"annotator {name!r} is already invited") from None
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: {_reason(exc)}") from None
        return token

    def revoke(self, name: str) -> None:
        """Stop the link of ``name`` working (their votes stay)."""
        done = self._write(
            ANNOTATORS.update()
            .where(ANNOTATORS.c.name == name, ANNOTATORS.c.revoked_at.is_(None))
            .values(revoked_at=time.time())
        )
        if done.rowcount == 0:
            known = self._read(sa.select(ANNOTATORS.c.name).where(ANNOTATORS.c.name == name))
            what = "is already revoked" if known else "is not invited"
            raise StoreError(f"annotator {name!r} {what}")

    def annotator(self, token: str) -> Annotator | None:
        """The listener whose link holds ``token`` (None: no such link; revoked ones included)."""
        if not well_formed(token):
            return None
        rows = self._read(sa.select(ANNOTATORS).where(ANNOTATORS.c.token_hash == hash_token(token)))
        if not rows:
            return None
        r = rows[0]
        return Annotator(
            r.id, r.name, r.seed, r.token_hash, r.revoked_at is not None, r.current_clip
        )

    def annotators(self) -> list[dict[str, Any]]:
        """Every listener with their progress: votes, timeouts, last vote time, revoked."""
        v = VOTES.c
        stats = (
            sa.select(
                v.annotator_id,
                sa.func.count(v.choice).label("votes"),
                sa.func.sum(sa.case((v.timed_out, 1), else_=0)).label("timeouts"),
                sa.func.max(v.voted_at).label("last"),
            )
            .group_by(v.annotator_id)
            .subquery()
        )
        a = ANNOTATORS.c
        query = (
            sa.select(
                a.name, a.created_at, a.revoked_at, stats.c.votes, stats.c.timeouts, stats.c.last
            )
            .select_from(ANNOTATORS.outerjoin(stats, stats.c.annotator_id == a.id))
            .order_by(a.created_at, a.name)
        )
        return [
            {
                "name": r.name,
                "created_at": r.created_at,
                "revoked_at": r.revoked_at,
                "votes": int(r.votes or 0),
                "timeouts": int(r.timeouts or 0),
                "last_vote_at": r.last,
            }
            for r in self._read(query)
        ]

    def set_current(self, annotator_id: int, clip_id: str) -> None:
        """Remember the clip last served to a listener."""
        self._write(
            ANNOTATORS.update().where(ANNOTATORS.c.id == annotator_id).values(current_clip=clip_id)
        )

    # --- the study's secrets --------------------------------------------------------

    def get(self, key: str) -> str | None:
        """A value of the ``study`` table."""
        rows = self._read(sa.select(STUDY.c.value).where(STUDY.c.key == key))
        return rows[0].value if rows else None

    def put(self, key: str, value: str) -> None:
        """Set a value of the ``study`` table."""
        self._write(self._upsert(STUDY, {"key": key, "value": value}, ["key"], {"value": value}))

    def rotate_admin_token(self) -> str:
        """A new admin token (the old one stops working); returned once, stored hashed."""
        token = new_token()
        self.put("admin_token_hash", hash_token(token))
        return token

    def is_admin(self, token: str) -> bool:
        """Whether ``token`` is the current admin token."""
        stored = self.get("admin_token_hash")
        return bool(stored) and well_formed(token) and stored == hash_token(token)

    def secret(self) -> str:
        """The study's anti-forgery secret, made on first use."""
        value = self.get("form_secret")
        if value is None:
            row = {"key": "form_secret", "value": new_token()}
            self._write(self._upsert_nothing(STUDY, row, ["key"]))
            value = self.get("form_secret") or ""
        return value

    # --- votes ----------------------------------------------------------------------

    def _insert(self, table: sa.Table) -> Any:
        dialect = self.engine.dialect.name
        if dialect == "sqlite":
            return sqlite.insert(table)
        if dialect == "postgresql":
            return postgresql.insert(table)
        raise StoreError(
            f"{self.shown}: database {dialect!r} is not supported (SQLite or PostgreSQL)"
        )

    def _upsert(
        self, table: sa.Table, row: Mapping[str, Any], keys: list[str], update: Mapping[str, Any]
    ) -> Any:
        return (
            self._insert(table)
            .values(**row)
            .on_conflict_do_update(index_elements=keys, set_=update)
        )

    def _upsert_nothing(self, table: sa.Table, row: Mapping[str, Any], keys: list[str]) -> Any:
        return self._insert(table).values(**row).on_conflict_do_nothing(index_elements=keys)

    def cast(
        self,
        annotator_id: int,
        clip_id: str,
        choice: str,
        *,
        shown_order: str,
        listened_s: float | None,
        seconds_to_vote: float | None,
        settings: Mapping[str, Any],
    ) -> None:
        """Record (or change) a listener's vote on a clip; committed when this returns.

        A changed vote replaces the choice, the time and ``seconds_to_vote``;
        ``listened_s`` keeps the largest of the visits' (seconds).
        """
        if choice not in LETTERS:
            raise StoreError(f"clip {clip_id}: choice {choice!r}; expected one letter A-E")
        now = time.time()
        values = {
            "choice": choice,
            "timed_out": False,
            "shown_order": shown_order,
            "listened_s": listened_s,
            "seconds_to_vote": seconds_to_vote,
            "voted_at": now,
            "settings": json.dumps(dict(settings), sort_keys=True),
        }
        row = {"annotator_id": annotator_id, "clip_id": clip_id, "first_voted_at": now, **values}
        insert = self._insert(VOTES).values(**row)
        # A vote changed on a revisit (heard again or not) keeps the most listened in one
        # visit: a revisit needs no replay, and a retried request must not count twice.
        old, new = sa.func.coalesce(VOTES.c.listened_s, 0.0), insert.excluded.listened_s
        update = {**values, "listened_s": sa.case((new > old, new), else_=VOTES.c.listened_s)}
        keys = ["annotator_id", "clip_id"]
        self._write(insert.on_conflict_do_update(index_elements=keys, set_=update))

    def time_out(
        self,
        annotator_id: int,
        clip_id: str,
        *,
        shown_order: str,
        listened_s: float | None,
        settings: Mapping[str, Any],
    ) -> None:
        """Record that a clip's time ran out unvoted (never replaces a vote)."""
        now = time.time()
        row = {
            "annotator_id": annotator_id,
            "clip_id": clip_id,
            "choice": None,
            "timed_out": True,
            "shown_order": shown_order,
            "listened_s": listened_s,
            "seconds_to_vote": None,
            "first_voted_at": now,
            "voted_at": now,
            "settings": json.dumps(dict(settings), sort_keys=True),
        }
        self._write(self._upsert_nothing(VOTES, row, ["annotator_id", "clip_id"]))

    def judged(self, annotator_id: int) -> list[Judged]:
        """The clips a listener has judged, in the order they first judged them."""
        v = VOTES.c
        query = (
            sa.select(v.clip_id, v.choice, v.first_voted_at)
            .where(v.annotator_id == annotator_id)
            .order_by(v.first_voted_at, v.id)
        )
        return [Judged._make(r) for r in self._read(query)]

    def judged_choice(self, annotator_id: int, clip_id: str) -> tuple[bool, str | None]:
        """Whether a listener has judged ``clip_id``, and their choice (None: timed out)."""
        v = VOTES.c
        query = sa.select(v.choice).where(v.annotator_id == annotator_id, v.clip_id == clip_id)
        rows = self._read(query)
        return (True, rows[0].choice) if rows else (False, None)

    def counts(self) -> dict[str, int]:
        """Votes per clip (timed-out presentations not counted)."""
        v = VOTES.c
        query = (
            sa.select(v.clip_id, sa.func.count().label("n"))
            .where(v.choice.is_not(None))
            .group_by(v.clip_id)
        )
        return {r.clip_id: int(r.n) for r in self._read(query)}

    def timeouts(self) -> dict[str, int]:
        """Timed-out presentations per clip."""
        v = VOTES.c
        query = (
            sa.select(v.clip_id, sa.func.count().label("n")).where(v.timed_out).group_by(v.clip_id)
        )
        return {r.clip_id: int(r.n) for r in self._read(query)}

    def rows(self) -> Iterator[dict[str, Any]]:
        """Every vote (not the timeouts) with its listener's name, by clip then name."""
        v, a = VOTES.c, ANNOTATORS.c
        query = (
            sa.select(
                v.clip_id,
                a.name.label("annotator"),
                v.choice,
                v.shown_order,
                v.listened_s,
                v.seconds_to_vote,
                v.voted_at,
                v.settings,
            )
            .select_from(VOTES.join(ANNOTATORS, a.id == v.annotator_id))
            .where(v.choice.is_not(None))
            .order_by(v.clip_id, a.name)
        )
        for r in self._read(query):
            yield dict(r._mapping)

    def votes(self) -> list[Vote]:
        """``(clip_id, annotator, choice)`` of every vote."""
        return [(r["clip_id"], r["annotator"], r["choice"]) for r in self.rows()]


def check_name(name: str) -> str:
    """An annotator name as given, or a :class:`StoreError` saying what is wrong with it."""
    clean = name.strip()
    if not clean:
        raise StoreError("annotator name is empty")
    if len(clean) > MAX_NAME:
        raise StoreError(f"annotator name {clean[:20]!r}...: over {MAX_NAME} characters")
    if any(not ch.isprintable() for ch in clean):
        raise StoreError(f"annotator name {clean!r}: control characters are not allowed")
    return clean


def _reason(exc: BaseException) -> str:
    """The first line of a database error, without SQLAlchemy's background link."""
    text = str(getattr(exc, "orig", None) or exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
