"""One writer per DNIA root: an exclusive lock file held while a command writes into it.

Every command that writes into a root (``normalise``, ``manifest``,
``split``, ``precompute-cues``, ``ingest --force``, ``download``, and an
export or evaluation whose output lies inside the root) holds
``ROOT/.dnia.lock`` while it runs.  The file names the holder (pid, host,
command, start time); a second writer stops at once with exit 2 naming it.

The lock is an ``flock`` on that file, so the kernel releases it when the
holder dies however it dies: a lock file left by a dead process (``kill
-9``, a power cut) is recovered by the next command without asking.  The
file is removed when the holder finishes.  A lock taken again inside the
same process (``download`` runs ``ingest`` and ``manifest``) nests.

The listening study's vote database (``votes/``) relies on the database's
own locking and takes no root lock, so a study can run for weeks while
other commands work.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import socket
import time
from collections.abc import Iterator
from pathlib import Path

from dnia.errors import DniaError

#: The lock file, relative to the root.
LOCK_NAME = ".dnia.lock"

#: Locks this process holds: resolved root -> (open file descriptor, depth).
_HELD: dict[Path, list[int]] = {}


#: The errors of a non-blocking ``flock`` when another process holds the lock.
_BUSY_ERRNOS = (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)


class LockBusy(Exception):
    """A non-blocking :func:`flocked` found the lock held by another process."""


class RootLocked(DniaError):
    """Another command is writing into the same root (exit 2)."""


@contextlib.contextmanager
def flocked(path: str | os.PathLike, *, blocking: bool = True) -> Iterator[int]:
    """Hold an exclusive ``flock`` on the file ``path`` (created if missing) for the block.

    Parameters
    ----------
    path:
        The lock file; its folder must exist.  The file is left in place.
    blocking:
        Wait for another holder to release it (``True``), or fail at once.

    Yields
    ------
    int
        The lock file's open descriptor (closed, so the lock released, after the block).

    Raises
    ------
    LockBusy
        Not blocking, when another process holds the lock.
    OSError
        From opening the file (no permission, a read-only file system, ...):
        never taken for a busy lock, whatever its errno.
    """
    fd = os.open(path, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX if blocking else fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if not blocking and exc.errno in _BUSY_ERRNOS:
                raise LockBusy(str(path)) from exc
            raise
        yield fd
    finally:
        os.close(fd)


def _holder(path: Path) -> str:
    """Who holds the lock, from the file's contents, for the message."""
    for _ in range(20):  # the holder writes its name just after it takes the lock
        try:
            info = json.loads(path.read_text(encoding="utf-8"))
            return (
                f"'dnia {info.get('command', '?')}' (pid {info.get('pid', '?')} on host "
                f"{info.get('host', '?')}, since {info.get('since', '?')})"
            )
        except FileNotFoundError:
            return "another process (it just finished)"
        except (OSError, ValueError):
            time.sleep(0.01)
    return "another process"


def _acquire(path: Path, command: str) -> tuple[contextlib.ExitStack, int]:
    """Take the lock file ``path`` and write the holder's name into it.

    Returns the stack that holds the lock (closing it releases the lock) and
    the lock file's descriptor.
    """
    while True:
        stack = contextlib.ExitStack()
        try:
            fd = stack.enter_context(flocked(path, blocking=False))
        except LockBusy:
            raise RootLocked(
                f"{path.parent}: another command is writing into this root: "
                f"{_holder(path)}; wait for it to finish (its lock is {path})"
            ) from None
        # The previous holder may have removed the file between our open and
        # our flock: then we hold a lock on a file nobody else can see; retry.
        try:
            same = os.path.samestat(os.fstat(fd), os.stat(path))
        except FileNotFoundError:
            same = False
        if same:
            break
        stack.close()
    info = {
        "command": command,
        "pid": os.getpid(),
        "host": socket.gethostname(),
        "since": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }
    os.ftruncate(fd, 0)
    os.write(fd, (json.dumps(info) + "\n").encode())
    return stack, fd


@contextlib.contextmanager
def root_lock(root: str | os.PathLike, command: str) -> Iterator[None]:
    """Hold the exclusive lock of ``root`` for the block.

    Parameters
    ----------
    root:
        The root folder (it must exist).
    command:
        The command taking it (``normalise --in-place``), named to a second writer.

    Raises
    ------
    RootLocked
        When another process holds the lock; nothing has been written.
    """
    key = Path(root).resolve()
    held = _HELD.get(key)
    if held is not None:
        held[1] += 1
        try:
            yield
        finally:
            held[1] -= 1
        return
    path = key / LOCK_NAME
    try:
        stack, fd = _acquire(path, command)
    except OSError as exc:
        why = {
            errno.EACCES: "permission denied",
            errno.EPERM: "permission denied",
            errno.EROFS: "the file system is read-only",
            errno.ENOSPC: "no space left on the device",
        }.get(exc.errno or 0)
        if why is None:
            raise
        raise DniaError(
            f"{key}: cannot write into this root: {why} (creating its lock file {LOCK_NAME})"
        ) from None
    _HELD[key] = [fd, 1]
    try:
        yield
    finally:
        del _HELD[key]
        with contextlib.suppress(OSError):
            os.unlink(path)  # still ours: we hold the flock, so nobody replaced it
        stack.close()


@contextlib.contextmanager
def lock_if_inside(
    path: str | os.PathLike, roots: list[str | os.PathLike], command: str
) -> Iterator[None]:
    """Hold the lock of each root in ``roots`` that ``path`` lies inside (for ``--out`` folders)."""
    out = Path(path).expanduser().resolve()
    with contextlib.ExitStack() as stack:
        for r in roots:
            rp = Path(r).expanduser().resolve()
            if rp in out.parents and rp.is_dir():
                stack.enter_context(root_lock(rp, command))
        yield
