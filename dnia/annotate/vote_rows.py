"""The votes half of the vote store: casting, timeouts, audio served, reading, setting aside.

:class:`VoteRows` is a base of :class:`dnia.annotate.store.VoteStore`, which
opens the database; see that module and :mod:`dnia.annotate.tables`.
"""

from __future__ import annotations

import json
import time
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

import sqlalchemy as sa
from sqlalchemy.dialects import postgresql, sqlite
from sqlalchemy.exc import SQLAlchemyError

from dnia.annotate import slots
from dnia.annotate.engine import locked
from dnia.annotate.tables import ANNOTATORS, AUDIO_SERVED, VOTES
from dnia.errors import DniaError
from dnia.labels import Vote, VoteRecord
from dnia.vocabulary import LETTERS


class StoreError(DniaError):
    """The vote database cannot be opened or refused a change (names the database)."""


class ClipFull(StoreError):
    """A new vote on a clip whose assignment ran out while the clip reached its cap."""


class Judged(NamedTuple):
    """One clip a listener has judged: their choice (None: timed out) and when first (Unix s)."""

    clip_id: str
    choice: str | None
    first_voted_at: float


@dataclass(frozen=True)
class Meaning:
    """What a vote was cast on, and whether it could have been heard (:mod:`dnia.annotate.tables`).

    None: not known (a caller that does not say; counted as the votes stored
    before dnia kept these are, with a note).
    """

    choices_sha256: str | None = None
    transcript_sha256: str | None = None
    instructions_sha256: str | None = None
    heard: bool | None = None
    heard_reason: str | None = None

    def values(self) -> dict[str, Any]:
        return {
            "choices_sha256": self.choices_sha256,
            "transcript_sha256": self.transcript_sha256,
            "instructions_sha256": self.instructions_sha256,
            "heard": self.heard,
            "heard_reason": self.heard_reason,
        }


class VoteRows:
    """The store's votes (see the module docstring); ``engine``, ``shown`` and the columns
    this database has are set by :class:`dnia.annotate.store.VoteStore`."""

    engine: sa.Engine
    shown: str
    _vote_columns: set[str]
    _has_audio: bool

    def _write(self, statement: Any) -> Any:
        try:
            with self.engine.begin() as con:
                return con.execute(statement)
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: {reason(exc)}") from None

    def _read(self, statement: Any) -> list[Any]:
        try:
            with self.engine.connect() as con:
                return list(con.execute(statement))
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: {reason(exc)}") from None

    def _vote_column(self, name: str) -> Any:
        """A column of ``votes``, or NULL where this database's version lacks it (read-only)."""
        if name in self._vote_columns:
            return VOTES.c[name]
        return sa.null().label(name)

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

    def serve_audio(self, annotator_id: int, clip_id: str) -> None:
        """Note that a listener's request for a clip's audio is answered (the first time counts)."""
        row = {"annotator_id": annotator_id, "clip_id": clip_id, "first_served_at": time.time()}
        self._write(self._upsert_nothing(AUDIO_SERVED, row, ["annotator_id", "clip_id"]))

    def audio_served_at(self, annotator_id: int, clip_id: str) -> float | None:
        """When a listener's first request for a clip's audio was answered (Unix s), or None."""
        if not self._has_audio:
            return None
        s = AUDIO_SERVED.c
        rows = self._read(
            sa.select(s.first_served_at).where(s.annotator_id == annotator_id, s.clip_id == clip_id)
        )
        return rows[0].first_served_at if rows else None

    def _vote_statement(
        self, annotator_id: int, clip_id: str, values: Mapping[str, Any], now: float
    ) -> Any:
        """The upsert of a vote: a changed vote keeps the most listened and stays heard."""
        row = {"annotator_id": annotator_id, "clip_id": clip_id, "first_voted_at": now, **values}
        insert = self._insert(VOTES).values(**row)
        v = VOTES.c
        # A vote changed on a revisit (heard again or not) keeps the most listened in one
        # visit: a revisit needs no replay, and a retried request must not count twice.
        old, new = sa.func.coalesce(v.listened_s, 0.0), insert.excluded.listened_s
        was_heard = v.heard.is_(True)
        update = {
            **values,
            "listened_s": sa.case((new > old, new), else_=v.listened_s),
            "heard": sa.case((was_heard, v.heard), else_=insert.excluded.heard),
            "heard_reason": sa.case(
                (was_heard, v.heard_reason), else_=insert.excluded.heard_reason
            ),
        }
        keys = ["annotator_id", "clip_id"]
        return insert.on_conflict_do_update(index_elements=keys, set_=update)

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
        meaning: Meaning | None = None,
        cap: int | None = None,
        open_s: float | None = None,
    ) -> None:
        """Record (or change) a listener's vote on a clip; committed when this returns.

        A changed vote replaces the choice, the time, ``seconds_to_vote`` and
        what it was cast on (``meaning``); ``listened_s`` keeps the largest of
        the visits' (seconds), and a vote once heard stays heard.  With ``cap``
        (votes per clip), a new vote from a listener whose assignment of the
        clip is no longer open (``open_s``) is refused with :class:`ClipFull`
        where the clip's votes and the other open assignments already reach
        the cap; the check and the vote are one locked transaction.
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
            **(meaning or Meaning()).values(),
        }
        statement = self._vote_statement(annotator_id, clip_id, values, now)
        if cap is None:
            self._write(statement)
            return
        try:
            with locked(self.engine) as con:
                self._check_room(con, annotator_id, clip_id, cap=cap, open_s=open_s, now=now)
                con.execute(statement)
        except SQLAlchemyError as exc:
            raise StoreError(f"{self.shown}: {reason(exc)}") from None

    def _check_room(self, con: sa.Connection, annotator_id: int, clip_id: str, **kw: Any) -> None:
        """Raise :class:`ClipFull` where a new vote on ``clip_id`` would pass the cap (:meth:`cast`)."""
        v, a = VOTES.c, ANNOTATORS.c
        before = con.execute(
            sa.select(v.choice).where(v.annotator_id == annotator_id, v.clip_id == clip_id)
        ).first()
        if before is not None and before.choice is not None:
            return  # a changed vote takes no new place
        me = con.execute(
            sa.select(a.current_clip, a.current_served_at).where(a.id == annotator_id)
        ).first()
        now, open_s = kw["now"], kw["open_s"]
        if me is not None and slots.holds(
            me.current_served_at, me.current_clip, clip_id, now=now, open_s=open_s
        ):
            return
        taken = slots.load(con, now=now, open_s=open_s, exclude=annotator_id).get(clip_id, 0)
        if taken >= kw["cap"]:
            raise ClipFull(
                f"clip {clip_id}: your time for it ran out and it has all the votes it needs"
            )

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

    def _counted(self) -> Any:
        """The condition of a vote that is not set aside (every vote before v2)."""
        discarded = self._vote_column("discarded_at")
        return discarded.is_(None) if "discarded_at" in self._vote_columns else sa.true()

    def counts(self) -> dict[str, int]:
        """Votes per clip (timed-out presentations and votes set aside not counted)."""
        v = VOTES.c
        query = (
            sa.select(v.clip_id, sa.func.count().label("n"))
            .where(v.choice.is_not(None), self._counted())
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

    def unheard(self) -> dict[str, int]:
        """Votes (not set aside) stored with ``heard`` false, per clip."""
        if "heard" not in self._vote_columns:
            return {}
        v = VOTES.c
        query = (
            sa.select(v.clip_id, sa.func.count().label("n"))
            .where(v.choice.is_not(None), v.heard.is_(False), self._counted())
            .group_by(v.clip_id)
        )
        return {r.clip_id: int(r.n) for r in self._read(query)}

    def rows(self) -> Iterator[dict[str, Any]]:
        """Every vote (not the timeouts; those set aside too) with its listener's name."""
        v, a = VOTES.c, ANNOTATORS.c
        extra = [
            self._vote_column(n)
            for n in (
                "choices_sha256",
                "transcript_sha256",
                "instructions_sha256",
                "heard",
                "heard_reason",
                "discarded_at",
                "discarded_reason",
            )
        ]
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
                *extra,
            )
            .select_from(VOTES.join(ANNOTATORS, a.id == v.annotator_id))
            .where(v.choice.is_not(None))
            .order_by(v.clip_id, a.name)
        )
        for r in self._read(query):
            yield dict(r._mapping)

    def records(self) -> list[VoteRecord]:
        """Every vote with what it was cast on (:func:`dnia.labels.tally_votes` reads these)."""
        return [
            VoteRecord(
                r["clip_id"],
                r["annotator"],
                r["choice"],
                choices_sha256=r["choices_sha256"],
                transcript_sha256=r["transcript_sha256"],
                heard=None if r["heard"] is None else bool(r["heard"]),
                heard_reason=r["heard_reason"],
                discarded=r["discarded_at"] is not None,
            )
            for r in self.rows()
        ]

    def votes(self) -> list[Vote]:
        """``(clip_id, annotator, choice)`` of every vote not set aside."""
        return [r.vote for r in self.records() if not r.discarded]

    def discard(self, clip_ids: list[str], reason: str, *, transcript_only: bool = False) -> int:
        """Set aside the votes on ``clip_ids`` (they stay, and no longer count); how many.

        With ``transcript_only``, only the votes cast with a transcription
        shown (a ``transcript_sha256``, or for older votes the study's
        ``transcript`` setting).
        """
        if not clip_ids:
            return 0
        v = VOTES.c
        where = [v.clip_id.in_(clip_ids), v.choice.is_not(None), v.discarded_at.is_(None)]
        if transcript_only:
            shown = sa.or_(
                v.transcript_sha256.is_not(None), v.settings.like('%"transcript": true%')
            )
            where.append(shown)
        done = self._write(
            VOTES.update().where(*where).values(discarded_at=time.time(), discarded_reason=reason)
        )
        return int(done.rowcount or 0)


def reason(exc: BaseException) -> str:
    """The first line of a database error, without SQLAlchemy's background link."""
    text = str(getattr(exc, "orig", None) or exc).strip().splitlines()
    return text[0] if text else type(exc).__name__
