"""The ``--db`` URL of the vote store, checked before anything opens it (standard library only).

``dnia annotate`` takes the vote database as an SQLAlchemy URL:
``sqlite:///PATH`` (a relative path after three slashes, an absolute one
after four) or ``postgresql://USER@HOST/DB``.  What a user is likely to type
instead gets one line saying the form to use:

* a bare path (``--db votes.sqlite``): the URL form, spelled out for that path;
* ``postgres://`` (Heroku's spelling, which SQLAlchemy refuses): did you mean
  ``postgresql://``;
* an in-memory SQLite database (``sqlite://``, ``sqlite:///:memory:``): refused,
  because every vote would vanish with the process (and an invite link would
  point into a database that no longer exists).

The command line checks the SQLite file a URL names like any other output
(:mod:`dnia.cli.guard`), so this module must not import SQLAlchemy.
"""

from __future__ import annotations

from pathlib import Path
from urllib.parse import unquote

from dnia.errors import DniaError

#: The databases the vote store supports (SQLAlchemy dialect names).
DIALECTS: tuple[str, ...] = ("sqlite", "postgresql")


class DbUrlError(DniaError):
    """A ``--db`` value that is not a URL of a database the vote store can keep votes in."""


def _split(url: str) -> tuple[str, str]:
    """``(dialect, rest)`` of ``dialect[+driver]://rest``."""
    scheme, _, rest = url.partition("://")
    return scheme.split("+", 1)[0].lower(), rest


def sqlite_file(url: str) -> Path | None:
    """The file an SQLite URL names (as written: relative paths stay relative), else None.

    None for a URL of another database and for an in-memory SQLite database
    (``sqlite://``, ``sqlite:///:memory:``, ``mode=memory``).
    """
    if "://" not in url:
        return None
    dialect, rest = _split(url)
    if dialect != "sqlite":
        return None
    path, _, query = rest.partition("?")
    if not path.startswith("/"):
        return None  # sqlite:// (memory) or sqlite://host/... (not a file SQLAlchemy opens)
    path = unquote(path[1:])
    if path in ("", ":memory:") or "mode=memory" in query:
        return None
    return Path(path)


def check_db_url(db: str, *, option: str = "--db") -> str:
    """The SQLAlchemy URL to open for ``--db db``.

    ``postgresql://`` becomes ``postgresql+psycopg://`` (the psycopg 3 driver
    the ``annotate`` extra installs); every other accepted URL is returned as given.

    Raises
    ------
    DbUrlError
        For a bare path, ``postgres://``, an unsupported database, or an
        in-memory SQLite database (module docstring), naming the value.
    """
    text = db.strip()
    if "://" not in text:
        where = Path(text).expanduser()
        raise DbUrlError(
            f"{option} {db}: not a database URL; for an SQLite file write sqlite:///{where} "
            "(sqlite:/// then the path, so an absolute path has four slashes), "
            "or postgresql://USER@HOST/DB for PostgreSQL"
        )
    dialect, rest = _split(text)
    if dialect == "postgres":
        raise DbUrlError(
            f"{option} {db}: unknown database 'postgres'; did you mean postgresql://{rest}?"
        )
    if dialect not in DIALECTS:
        raise DbUrlError(
            f"{option} {db}: the vote store keeps votes in SQLite or PostgreSQL; "
            "expected sqlite:///PATH or postgresql://USER@HOST/DB"
        )
    if dialect == "sqlite" and sqlite_file(text) is None:
        raise DbUrlError(
            f"{option} {db}: an in-memory database would lose every vote when the command "
            "ends; name a file: sqlite:///PATH"
        )
    if text.lower().startswith("postgresql://"):
        return "postgresql+psycopg://" + text[len("postgresql://") :]
    return text
