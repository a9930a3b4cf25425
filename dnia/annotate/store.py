"""The vote store: listeners, their votes and the study's secrets, in an SQL database.

By default SQLite at ``ROOT/votes/votes.sqlite`` in WAL mode with
``synchronous=FULL``: each vote is one ``INSERT ... ON CONFLICT DO UPDATE``
committed (and on disk) before the web app answers, so a vote the browser
saw acknowledged survives ``kill -9`` of the server, and a vote sent twice
(a retry, a double click) stays one row.  Any SQLAlchemy URL of SQLite or
PostgreSQL works (``postgresql://user@host/db`` for a study served from
several machines; ``postgresql://`` means the psycopg 3 driver the
``annotate`` extra installs); :func:`dnia.annotate.db_url.check_db_url`
refuses the rest in one line.

The database has a schema version: a writing store upgrades an older one in
place (:mod:`dnia.annotate.migrations`); a read-only store
(``read_only=True``: ``annotators``, ``stats``, ``export``) never creates,
upgrades or writes anything and reads the columns its version has.  File
modes and the write lock: :mod:`dnia.annotate.engine`.  Tables:
:mod:`dnia.annotate.tables`.  Tokens are stored as their sha256
(:mod:`dnia.annotate.tokens`).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import sqlalchemy as sa
from sqlalchemy.exc import IntegrityError, SQLAlchemyError

from dnia.annotate import slots
from dnia.annotate.db_url import DbUrlError, check_db_url, sqlite_file
from dnia.annotate.engine import (
    create_private_file,
    locked,
    make_private_folder,
    server_engine,
    sqlite_engine,
)
from dnia.annotate.migrations import SchemaError, prepare, stored_version
from dnia.annotate.tables import ANNOTATORS, AUDIO_SERVED, STUDY, VOTES
from dnia.annotate.tokens import hash_token, new_token, well_formed
from dnia.annotate.vote_rows import ClipFull, Judged, Meaning, StoreError, VoteRows, reason
from dnia.vote_files import default_db_path

__all__ = [
    "Annotator",
    "ClipFull",
    "Judged",
    "Meaning",
    "StoreError",
    "VoteStore",
    "check_name",
    "database_url",
]

#: The longest annotator name, in characters.
MAX_NAME = 200

#: The ``study`` key of the admin token hashes: ``admin_token_hash:SERVER``, one per server.
ADMIN_KEY = "admin_token_hash"


@dataclass(frozen=True)
class Annotator:
    """A listener as the web app needs them."""

    id: int
    name: str
    seed: str
    token_hash: str
    revoked: bool
    current_clip: str | None
    current_served_at: float | None = None


#: How a clip to serve is chosen inside the store's lock:
#: ``(current clip, its served time, clips judged, load per clip) -> clip or None``.
Chooser = Callable[[str | None, float | None, set[str], dict[str, int]], str | None]


def database_url(root: str | Path, db: str | None = None) -> str:
    """The SQLAlchemy URL of the store: ``db`` if given (checked), else ``ROOT/votes/votes.sqlite``.

    Raises
    ------
    StoreError
        ``db`` is not a URL of a database that keeps votes (:func:`check_db_url`).
    """
    if db:
        try:
            return check_db_url(db)
        except DbUrlError as exc:
            raise StoreError(str(exc)) from None
    return f"sqlite:///{default_db_path(root).resolve()}"


class VoteStore(VoteRows):
    """Listeners and votes in one database (module docstring).

    Parameters
    ----------
    url:
        An SQLAlchemy URL (:func:`database_url`).
    create:
        Create the database and its tables where they are missing (the
        default); with False a database without them is an error.
    read_only:
        Never create, upgrade or write anything (implies ``create=False``).
    """

    def __init__(self, url: str, *, create: bool = True, read_only: bool = False) -> None:
        self.url = url
        self.read_only = read_only
        try:
            shown = sa.engine.make_url(url).render_as_string(hide_password=True)
        except SQLAlchemyError:
            shown = url
        self.shown = shown
        try:
            self.engine = self._engine(url, create=create and not read_only)
            if read_only:
                self._open_read_only()
            else:
                with locked(self.engine) as con:
                    self.upgraded_from, self.version = prepare(con, create=create)
                self._vote_columns = set(VOTES.c.keys())
                self._has_audio = True
        except (SchemaError, DbUrlError) as exc:
            raise StoreError(f"{shown}: {exc}") from None
        except (SQLAlchemyError, ImportError, OSError) as exc:
            raise StoreError(f"{shown}: cannot open the vote database ({reason(exc)})") from None

    def _engine(self, url: str, *, create: bool) -> sa.Engine:
        if sa.engine.make_url(url).get_backend_name() != "sqlite":
            return server_engine(url, read_only=self.read_only)
        path = sqlite_file(url)
        if path is None:
            check_db_url(url)  # raises the in-memory refusal
            raise DbUrlError(f"{url}: not an SQLite file URL")
        if not path.is_file():
            if not create:
                raise SchemaError(f"{path}: no votes database (nothing was served yet)")
            create_private_file(path)
        return sqlite_engine(path, read_only=self.read_only)

    def _open_read_only(self) -> None:
        with self.engine.connect() as con:
            version = stored_version(con)
            if version is None:
                raise SchemaError("no votes database here (nothing was served yet)")
            inspector = sa.inspect(con)
            self._vote_columns = {c["name"] for c in inspector.get_columns("votes")}
            self._has_audio = inspector.has_table(AUDIO_SERVED.name)
        self.upgraded_from, self.version = version, version

    @classmethod
    def for_root(
        cls,
        root: str | Path,
        db: str | None = None,
        *,
        create: bool = True,
        read_only: bool = False,
    ) -> VoteStore:
        """The store of ``root``: ``db`` (a URL) or ``ROOT/votes/votes.sqlite``.

        A writing store creates ``votes/`` (private: :mod:`dnia.annotate.engine`);
        a read-only one, or one with ``create`` false, never creates anything.
        """
        url = database_url(root, db)
        if not db:
            path = default_db_path(root)
            if (read_only or not create) and not path.is_file():
                raise StoreError(f"{path}: no votes database (run dnia annotate invite)")
            if not read_only:
                try:
                    make_private_folder(path.parent)
                except OSError as exc:
                    raise StoreError(f"{path.parent}: cannot create it ({exc.strerror})") from None
        return cls(url, create=create, read_only=read_only)

    def close(self) -> None:
        """Close every pooled connection."""
        self.engine.dispose()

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
            raise StoreError(f"{self.shown}: {reason(exc)}") from None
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
        r = rows[0]._mapping
        return Annotator(
            r["id"],
            r["name"],
            r["seed"],
            r["token_hash"],
            r["revoked_at"] is not None,
            r["current_clip"],
            r.get("current_served_at"),
        )

    def annotators(self) -> list[dict[str, Any]]:
        """Every listener with their progress: votes, unheard, timeouts, last vote time, revoked."""
        v = VOTES.c
        heard = self._vote_column("heard")
        unheard = (
            sa.func.sum(sa.case((heard.is_(False), 1), else_=0))
            if "heard" in self._vote_columns
            else sa.literal(0)
        )
        stats = (
            sa.select(
                v.annotator_id,
                sa.func.count(v.choice).label("votes"),
                sa.func.sum(sa.case((v.timed_out, 1), else_=0)).label("timeouts"),
                sa.func.max(v.voted_at).label("last"),
                unheard.label("unheard"),
            )
            .group_by(v.annotator_id)
            .subquery()
        )
        a = ANNOTATORS.c
        query = (
            sa.select(
                a.name,
                a.created_at,
                a.revoked_at,
                stats.c.votes,
                stats.c.timeouts,
                stats.c.last,
                stats.c.unheard,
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
                "unheard": int(r.unheard or 0),
                "timeouts": int(r.timeouts or 0),
                "last_vote_at": r.last,
            }
            for r in self._read(query)
        ]

    def set_current(self, annotator_id: int, clip_id: str) -> None:
        """Make ``clip_id`` the clip served to a listener now (no cap check: :meth:`assign`)."""
        self._write(
            ANNOTATORS.update()
            .where(ANNOTATORS.c.id == annotator_id)
            .values(current_clip=clip_id, current_served_at=time.time())
        )

    def assign(self, annotator_id: int, choose: Chooser, *, open_s: float | None) -> str | None:
        """Serve a listener a clip: ``choose`` picks it from the load, inside the write lock.

        ``choose`` gets the listener's current clip and when it was served,
        the clips they judged, and each clip's votes plus the open assignments
        of the other listeners (:mod:`dnia.annotate.slots`; ``open_s``: how
        long an assignment stays open).  The clip it returns becomes their
        current clip, served now; None leaves them without one.
        """
        a = ANNOTATORS.c
        now = time.time()
        try:
            with locked(self.engine) as con:
                me = con.execute(
                    sa.select(a.current_clip, a.current_served_at).where(a.id == annotator_id)
                ).first()
                if me is None:
                    return None
                mine = VOTES.c.annotator_id == annotator_id
                judged = {r.clip_id for r in con.execute(sa.select(VOTES.c.clip_id).where(mine))}
                others = slots.load(con, now=now, open_s=open_s, exclude=annotator_id)
                clip = choose(me.current_clip, me.current_served_at, judged, others)
                if clip is not None:
                    con.execute(
                        ANNOTATORS.update()
                        .where(a.id == annotator_id)
                        .values(current_clip=clip, current_served_at=now)
                    )
                return clip
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: {reason(exc)}") from None

    # --- the study's secrets --------------------------------------------------------

    def get(self, key: str) -> str | None:
        """A value of the ``study`` table."""
        rows = self._read(sa.select(STUDY.c.value).where(STUDY.c.key == key))
        return rows[0].value if rows else None

    def put(self, key: str, value: str) -> None:
        """Set a value of the ``study`` table."""
        self._write(self._upsert(STUDY, {"key": key, "value": value}, ["key"], {"value": value}))

    def keep_text(self, kind: str, sha256: str, text: str) -> None:
        """Keep ``text`` under ``study`` key ``KIND:SHA256`` (the instructions a vote names)."""
        row = {"key": f"{kind}:{sha256}", "value": text}
        self._write(self._upsert_nothing(STUDY, row, ["key"]))

    def rotate_admin_token(self, server: str = "") -> str:
        """A new admin token of ``server``; returned once, stored hashed.

        Each server keeps its own token (``study`` key
        ``admin_token_hash:SERVER``; ``SERVER`` names the machine and the
        address it listens on: :func:`dnia.annotate.serve.server_key`), so
        several servers sharing one PostgreSQL database each have a working
        admin link.  A new token of the same server replaces its old one (a
        restart's old link stops working), as does the one key of the dnia
        before per-server tokens.
        """
        token = new_token()
        self.put(f"{ADMIN_KEY}:{server}", hash_token(token))
        self._write(STUDY.delete().where(STUDY.c.key == ADMIN_KEY))
        return token

    def forget_admin_token(self, server: str = "") -> None:
        """Remove ``server``'s admin token (its link stops working): a server that stops."""
        self._write(STUDY.delete().where(STUDY.c.key == f"{ADMIN_KEY}:{server}"))

    def is_admin(self, token: str) -> bool:
        """Whether ``token`` is the admin token of one of the study's servers."""
        if not well_formed(token):
            return False
        wanted = hash_token(token)
        rows = self._read(
            sa.select(STUDY.c.key).where(
                STUDY.c.value == wanted, STUDY.c.key.startswith(f"{ADMIN_KEY}:", autoescape=True)
            )
        )
        return bool(rows)

    def secret(self) -> str:
        """The study's anti-forgery secret, made on first use."""
        value = self.get("form_secret")
        if value is None:
            row = {"key": "form_secret", "value": new_token()}
            self._write(self._upsert_nothing(STUDY, row, ["key"]))
            value = self.get("form_secret") or ""
        return value

    # --- votes ----------------------------------------------------------------------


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
