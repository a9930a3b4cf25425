"""One ``dnia annotate serve`` per study: a lock held while a server runs.

A second server on the same root, or on the same SQLite vote database,
would confuse two studies' state on one machine (two servers of one
address would share an admin token, and each would cap votes per clip on
its own count), so it is refused.  So :func:`serve_lock` holds an exclusive ``flock`` on

* ``ROOT/votes/.serve.lock``, for the root, whatever ``--db`` says; and
* ``.NAME.serve.lock`` beside an SQLite database ``NAME`` outside
  ``ROOT/votes/`` (a database that two roots share),

for as long as the server runs.  The file names the holder (pid, host,
address, since); a second ``serve`` stops at once, exit 2, with one line
naming the first one's pid and port.  The kernel releases an ``flock`` when
its holder dies however it dies, so a file left by a killed (or SIGTERMed:
uvicorn ends the process with the signal) server never blocks the next one.  A lock file is opened without following a symbolic
link and must be a regular file: anything else there is refused, naming it.

A PostgreSQL database has no file here to lock: servers on several
machines sharing one are the documented way to run a large study.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import stat
import time
from collections.abc import Iterator
from pathlib import Path

from dnia.annotate.db_url import sqlite_file
from dnia.errors import DniaError
from dnia.fsutil import kind_of
from dnia.vote_files import VOTES_DIR

#: The root's lock file, relative to the root.
ROOT_LOCK = f"{VOTES_DIR}/.serve.lock"

_FLAGS = (
    os.O_RDWR
    | os.O_CREAT
    | getattr(os, "O_NOFOLLOW", 0)
    | getattr(os, "O_NONBLOCK", 0)
    | getattr(os, "O_CLOEXEC", 0)
)
_BUSY = (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)


class ServerRunning(DniaError):
    """Another ``dnia annotate serve`` holds the lock of this root or database (exit 2)."""


def lock_paths(root: str | os.PathLike, url: str) -> list[tuple[Path, str]]:
    """The lock files a server of ``root`` with its votes at ``url`` holds, each with what it
    guards in words (module docstring)."""
    votes = Path(root).resolve() / VOTES_DIR
    paths = [(votes / Path(ROOT_LOCK).name, f"the study {Path(root)}")]
    db = sqlite_file(url)
    if db is not None:
        db = db.expanduser().resolve()
        if db.parent != votes:
            paths.append((db.parent / f".{db.name}.serve.lock", f"the vote database {db}"))
    return paths


def _holder(path: Path) -> str:
    """Who holds ``path``, from what it wrote there, for the message."""
    for _ in range(50):  # the holder writes its name just after it takes the lock
        try:
            info = json.loads(path.read_text(encoding="utf-8"))
            return (
                f"pid {info.get('pid', '?')} on host {info.get('host', '?')}, port "
                f"{info.get('port', '?')} ({info.get('url', '?')}), since {info.get('since', '?')}"
            )
        except FileNotFoundError:
            return "a server that has just stopped (start this one again)"
        except (OSError, ValueError):
            time.sleep(0.02)
    return "another process"


def _open(path: Path) -> int:
    """The descriptor of the regular lock file ``path`` (created 0600 where missing)."""
    try:
        fd = os.open(path, _FLAGS, 0o600)
    except OSError as exc:
        try:
            mode = os.lstat(path).st_mode
        except OSError:
            mode = stat.S_IFREG
        if not stat.S_ISREG(mode):
            raise DniaError(
                f"{path}: is {kind_of(mode)}; the server's lock file must be a regular file "
                "(remove it)"
            ) from None
        raise DniaError(
            f"{path}: cannot create the server's lock file ({exc.strerror or exc})"
        ) from None
    mode = os.fstat(fd).st_mode
    if not stat.S_ISREG(mode):
        os.close(fd)
        raise DniaError(
            f"{path}: is {kind_of(mode)}; the server's lock file must be a regular file (remove it)"
        )
    return fd


def _take(path: Path, what: str, info: dict[str, object]) -> int:
    """Hold the lock ``path`` and write ``info`` into it; the descriptor (closing it releases)."""
    while True:
        fd = _open(path)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            os.close(fd)
            if exc.errno in _BUSY:
                raise ServerRunning(
                    f"{what}: another 'dnia annotate serve' is running on it: {_holder(path)}; "
                    "stop it first (a second server would stop its admin link working)"
                ) from None
            raise DniaError(f"{path}: cannot lock ({exc.strerror or exc})") from None
        try:  # the last holder may have removed the file between our open and our flock
            same = os.path.samestat(os.fstat(fd), os.stat(path, follow_symlinks=False))
        except FileNotFoundError:
            same = False
        if same:
            break
        os.close(fd)
    os.ftruncate(fd, 0)
    os.write(fd, (json.dumps(info) + "\n").encode())
    return fd


@contextlib.contextmanager
def serve_lock(root: str | os.PathLike, url: str, *, host: str, port: int) -> Iterator[None]:
    """Hold the locks of a server of ``root`` on ``host:port`` with its votes at ``url``.

    Raises
    ------
    ServerRunning
        Another server holds one of them; nothing was changed.
    DniaError
        A lock file cannot be made (a read-only root) or is not a regular file.
    """
    shown = f"[{host}]" if ":" in host else host
    info: dict[str, object] = {
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "port": port,
        "url": f"http://{shown}:{port}/",
        "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    paths = lock_paths(root, url)
    try:
        paths[0][0].parent.mkdir(exist_ok=True)
    except OSError as exc:
        raise DniaError(
            f"{paths[0][0].parent}: cannot make the votes folder ({exc.strerror or exc})"
        ) from None
    held: list[tuple[Path, int]] = []
    try:
        for path, what in paths:
            held.append((path, _take(path, what, info)))
        yield
    finally:
        for path, fd in reversed(held):
            with contextlib.suppress(OSError):
                os.unlink(path)  # still ours: we hold the flock, so nobody replaced it
            os.close(fd)
