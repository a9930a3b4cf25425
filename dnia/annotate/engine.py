"""Opening the vote database: SQLAlchemy engines, file modes, read-only readers, the write lock.

SQLite
    WAL mode, ``synchronous=FULL``, foreign keys on.  pysqlite's own
    transaction handling is switched off and every transaction starts with an
    explicit ``BEGIN`` (SQLAlchemy's recipe), so a schema migration's
    ``ALTER TABLE`` runs inside its transaction; :func:`locked` begins with
    ``BEGIN IMMEDIATE``, the database's write lock, held until the commit.
    A read-only store opens the file with ``mode=ro`` (``immutable=1`` where
    no connection has it open, so no ``-wal``/``-shm`` file is made): it never
    creates, upgrades or writes the database.
PostgreSQL
    :func:`locked` takes a transaction-level advisory lock
    (``pg_advisory_xact_lock``), so several servers sharing one database
    assign clips one at a time; a read-only store's transactions are
    ``READ ONLY``.

Privacy (the database holds listeners' names and votes): a database file
the store creates is mode 0600, or 0660 where its folder is group-shared
(the folder has the setgid bit or group write: a study run by a group);
SQLite gives its ``-wal`` and ``-shm`` files the database's mode.  A
``votes/`` folder the store creates is 0700, or 02770 where the root is
group-shared.  An existing file is left as it is; :func:`exposure` says
when it is readable by more people than that rule allows.
"""

from __future__ import annotations

import contextlib
import os
import sqlite3
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import sqlalchemy as sa

#: Key of PostgreSQL's advisory lock that :func:`locked` takes (any constant 64-bit number).
PG_LOCK_KEY = 0x646E_6961_766F_7465  # "dniavote"

#: Execution option that makes :func:`_begin` start a SQLite transaction with BEGIN IMMEDIATE.
_IMMEDIATE = "dnia_immediate"


def group_shared(folder: Path) -> bool:
    """Whether ``folder`` is shared with its group: setgid bit or group write permission."""
    try:
        mode = folder.stat().st_mode
    except OSError:
        return False
    return bool(mode & (stat.S_ISGID | stat.S_IWGRP))


def private_mode(folder: Path) -> int:
    """The mode of a database file created in ``folder``: 0660 when group-shared, else 0600."""
    return 0o660 if group_shared(folder) else 0o600


def make_private_folder(folder: Path) -> None:
    """Create ``folder`` (one level) as 0700, or 02770 where its parent is group-shared."""
    if folder.is_dir():
        return
    mode = 0o2770 if group_shared(folder.parent) else 0o700
    try:
        folder.mkdir(mode=mode)
    except FileExistsError:
        return
    os.chmod(folder, mode)  # mkdir's mode is masked by the umask


def create_private_file(path: Path) -> None:
    """Create an empty ``path`` with :func:`private_mode` unless it exists (never truncates)."""
    mode = private_mode(path.parent)
    try:
        fd = os.open(path, os.O_CREAT | os.O_EXCL | os.O_WRONLY | os.O_NOFOLLOW, mode)
    except FileExistsError:
        return
    try:
        os.fchmod(fd, mode)  # os.open's mode is masked by the umask
    finally:
        os.close(fd)


def exposure(path: Path) -> str | None:
    """A one-line warning when the database ``path`` is readable beyond :func:`private_mode`."""
    try:
        mode = stat.S_IMODE(path.stat().st_mode)
    except OSError:
        return None
    allowed = private_mode(path.parent)
    if not mode & ~allowed & 0o077:
        return None
    who = "everyone on this machine" if mode & 0o007 else "its group"
    return (
        f"warning: {path} holds listeners' names and votes and is readable by {who} "
        f"(mode {mode:04o}); chmod {allowed:o} {path} to keep it private"
    )


def read_only_uri(path: Path) -> str:
    """The SQLite URI that reads ``path`` without writing anything beside it.

    A WAL database has its ``-wal`` file while any connection has it open (a
    study being served, or one that crashed).  Then the reader joins it
    read-only and sees every committed vote.  Without that file nobody has
    the database open, and ``immutable=1`` reads the file as it is, without
    creating the ``-wal`` and ``-shm`` companions a read-only WAL reader
    would otherwise leave beside it.
    """
    uri = path.resolve().as_uri()
    if Path(f"{path}-wal").exists():
        return f"{uri}?mode=ro"
    return f"{uri}?mode=ro&immutable=1"


def _on_connect(dbapi_connection: Any, _record: Any) -> None:
    dbapi_connection.isolation_level = None  # transactions begin in _begin, DDL included
    cur = dbapi_connection.cursor()
    cur.execute("PRAGMA journal_mode=WAL")
    cur.execute("PRAGMA synchronous=FULL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=30000")
    cur.close()


def _on_read_only_connect(dbapi_connection: Any, _record: Any) -> None:
    dbapi_connection.isolation_level = None
    cur = dbapi_connection.cursor()
    cur.execute("PRAGMA busy_timeout=30000")
    cur.execute("PRAGMA query_only=ON")
    cur.close()


def _begin(conn: Any) -> None:
    immediate = conn.get_execution_options().get(_IMMEDIATE)
    conn.exec_driver_sql("BEGIN IMMEDIATE" if immediate else "BEGIN")


def sqlite_engine(path: Path, *, read_only: bool) -> sa.Engine:
    """An engine over the SQLite file ``path`` (module docstring)."""
    if read_only:
        uri = read_only_uri(path)
        engine = sa.create_engine(
            "sqlite://",
            creator=lambda: sqlite3.connect(uri, uri=True, timeout=30, check_same_thread=False),
        )
        sa.event.listen(engine, "connect", _on_read_only_connect)
    else:
        engine = sa.create_engine(
            f"sqlite:///{path}", connect_args={"timeout": 30, "check_same_thread": False}
        )
        sa.event.listen(engine, "connect", _on_connect)
    sa.event.listen(engine, "begin", _begin)
    return engine


def server_engine(url: str, *, read_only: bool) -> sa.Engine:
    """An engine over a database server's URL (PostgreSQL)."""
    engine = sa.create_engine(url, pool_pre_ping=True, pool_size=10)
    if read_only and engine.dialect.name == "postgresql":
        engine = engine.execution_options(postgresql_readonly=True)
    return engine


@contextlib.contextmanager
def locked(engine: sa.Engine) -> Iterator[sa.Connection]:
    """A connection in a transaction that holds the store's write lock until it commits.

    One such transaction runs at a time per database (module docstring): what
    a clip's cap and a schema migration need.
    """
    with engine.connect() as con:
        if con.dialect.name == "sqlite":
            con.execution_options(**{_IMMEDIATE: True})
        with con.begin():
            if con.dialect.name == "postgresql":
                con.execute(sa.select(sa.func.pg_advisory_xact_lock(PG_LOCK_KEY)))
            yield con
