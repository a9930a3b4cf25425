"""The vote store's schema versions and the migrations between them (SQLAlchemy Core).

The version a database is at is kept in its ``study`` table under
:data:`~dnia.annotate.tables.VERSION_KEY`; a database that has the tables
but not that key was written before versions existed: version 1 (dnia up to
the ``annotate`` study of issue 26).  :data:`MIGRATIONS` lists the steps, each
from version N to N+1, in order.  A writing command (``invite``, ``serve``,
``annotators --revoke``, ``dnia options --discard-votes``) runs every step
its database lacks in one transaction holding the store's write lock
(:func:`dnia.annotate.engine.locked`), so an existing database is upgraded in
place without losing a row, once, even with several servers starting at
once; a read-only reader never upgrades (it reads the columns a version has).

Version 2
    ``votes``: ``choices_sha256``, ``transcript_sha256``, ``instructions_sha256``,
    ``heard``, ``heard_reason``, ``discarded_at``, ``discarded_reason`` (all
    null on the votes already there: cast before dnia checked what they were
    cast on); ``annotators.current_served_at`` (set to the time of the upgrade
    where a clip is being served, so that assignment counts against the cap);
    the ``audio_served`` table.

To add a column later: add it to :mod:`dnia.annotate.tables`, raise
:data:`~dnia.annotate.tables.SCHEMA_VERSION`, and append one
:class:`Migration` with an :func:`add_columns` step (and a backfill where the
old rows need a value).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import sqlalchemy as sa
from sqlalchemy.schema import CreateColumn

from dnia.annotate.tables import (
    ANNOTATORS,
    AUDIO_SERVED,
    METADATA,
    SCHEMA_VERSION,
    STUDY,
    VERSION_KEY,
    VOTE_COLUMNS_V2,
    VOTES,
)
from dnia.errors import DniaError

#: One step of a migration: it runs on a connection inside the migration's transaction.
Step = Callable[[sa.Connection], None]


class SchemaError(DniaError):
    """A database this dnia cannot use as it is (a newer schema, or no vote store at all)."""


@dataclass(frozen=True)
class Migration:
    """The steps from version ``to - 1`` to ``to``."""

    to: int
    what: str
    steps: tuple[Step, ...]


def add_columns(table: sa.Table, names: Sequence[str]) -> Step:
    """A step that adds the columns ``names`` of ``table`` (as defined there) where missing."""

    def step(con: sa.Connection) -> None:
        have = {c["name"] for c in sa.inspect(con).get_columns(table.name)}
        quoted = con.dialect.identifier_preparer.format_table(table)
        for name in names:
            if name not in have:
                column = CreateColumn(table.c[name]).compile(dialect=con.dialect)
                con.execute(sa.text(f"ALTER TABLE {quoted} ADD COLUMN {column}"))

    return step


def create_table(table: sa.Table) -> Step:
    """A step that creates ``table`` (as defined in :mod:`dnia.annotate.tables`) where missing."""

    def step(con: sa.Connection) -> None:
        table.create(con, checkfirst=True)

    return step


def _served_now(con: sa.Connection) -> None:
    """Clips being served when the database is upgraded count as served now (the cap)."""
    con.execute(
        ANNOTATORS.update()
        .where(ANNOTATORS.c.current_clip.is_not(None), ANNOTATORS.c.current_served_at.is_(None))
        .values(current_served_at=time.time())
    )


#: Every migration, in order; ``MIGRATIONS[-1].to`` is :data:`SCHEMA_VERSION`.
MIGRATIONS: tuple[Migration, ...] = (
    Migration(
        2,
        "what each vote was cast on and whether it was heard; open assignments",
        (
            add_columns(VOTES, VOTE_COLUMNS_V2),
            add_columns(ANNOTATORS, ("current_served_at",)),
            create_table(AUDIO_SERVED),
            _served_now,
        ),
    ),
)


def stored_version(con: sa.Connection) -> int | None:
    """The schema version of the database behind ``con``; None where it has no vote tables."""
    inspector = sa.inspect(con)
    if not inspector.has_table("votes"):
        return None
    if not inspector.has_table("study"):
        return 1
    row = con.execute(sa.select(STUDY.c.value).where(STUDY.c.key == VERSION_KEY)).first()
    if row is None:
        return 1
    try:
        return int(row.value)
    except ValueError:
        raise SchemaError(f"schema version {row.value!r} is not a number") from None


def _set_version(con: sa.Connection, version: int) -> None:
    done = con.execute(STUDY.update().where(STUDY.c.key == VERSION_KEY).values(value=str(version)))
    if done.rowcount == 0:
        con.execute(STUDY.insert().values(key=VERSION_KEY, value=str(version)))


def prepare(con: sa.Connection, *, create: bool) -> tuple[int | None, int]:
    """Bring the database behind ``con`` to :data:`SCHEMA_VERSION`; ``(version before, after)``.

    Runs in the caller's transaction (which holds the write lock).  A
    database without the vote tables gets them where ``create`` is true (the
    version before is None), else :class:`SchemaError`.

    Raises
    ------
    SchemaError
        A database written by a newer dnia, or none to open with ``create`` false.
    """
    before = stored_version(con)
    if before is None:
        if not create:
            raise SchemaError("no votes database here (nothing was served yet)")
        METADATA.create_all(con)
        _set_version(con, SCHEMA_VERSION)
        return None, SCHEMA_VERSION
    check_known(before)
    for migration in MIGRATIONS:
        if migration.to > before:
            for step in migration.steps:
                step(con)
    if before != SCHEMA_VERSION:
        STUDY.create(con, checkfirst=True)
        _set_version(con, SCHEMA_VERSION)
    return before, SCHEMA_VERSION


def check_known(version: int) -> None:
    """Refuse a database of a schema newer than this dnia knows."""
    if version > SCHEMA_VERSION:
        raise SchemaError(
            f"the database is at schema version {version}, newer than this dnia knows "
            f"({SCHEMA_VERSION}); upgrade dnia to use it"
        )
