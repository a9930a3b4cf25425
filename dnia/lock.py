"""One writer per DNIA root: an exclusive lock file held while a command writes into it.

Every command that writes into a root (``normalise``, ``manifest``,
``split``, ``precompute-cues``, ``ingest``, ``download``, and an export or
evaluation whose output lies inside the root) holds ``ROOT/.dnia.lock``
while it runs.  The file names the holder (pid, host, command, start time);
a second writer stops at once with exit 2 naming it.

The lock is an ``flock`` on that file, so the kernel releases it when the
holder dies however it dies: a lock file left by a dead process (``kill
-9``, a power cut) is recovered by the next command without asking.  The
file is removed when the holder finishes.  A lock taken again inside the
same process (``download`` runs ``ingest`` and ``manifest``) nests.

Only a regular file of one name is taken for the lock.  It is opened with
``O_NOFOLLOW`` and ``O_NONBLOCK`` and checked with ``fstat``: a symbolic
link (to a file outside the root, dangling, or to a folder), a folder, a
FIFO, a socket, a device or a file with a second name (a hard link) planted
at ``ROOT/.dnia.lock`` is refused with exit 2 naming the path and what it
is, and nothing is written through it.  Removing the lock at the end
removes only the file this process holds (its ``fstat`` equals the path's
``lstat``).

A root that does not exist yet (``dnia ingest A.zip --to NEW``, ``dnia
download --to NEW``) cannot hold its lock, so :func:`writing_root` holds
``<parent>/.<name>.dnia.lock`` beside it meanwhile (:func:`new_root_lock_path`):
a second command laying out the same new root exits 2 naming the holder, and
the leftovers of a killed run (its staging folder) are cleaned only under
that lock.  A root assembled aside is born locked: :func:`lock_new_root`
takes the lock file inside the staging folder before it is renamed into place.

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
import stat
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

from dnia.errors import DniaError

#: The lock file, relative to the root.
LOCK_NAME = ".dnia.lock"

#: The flags a lock file is opened with: never through a link, never waiting on a FIFO.
_OPEN_FLAGS = (
    os.O_RDWR
    | os.O_CREAT
    | getattr(os, "O_NOFOLLOW", 0)
    | getattr(os, "O_NONBLOCK", 0)
    | getattr(os, "O_CLOEXEC", 0)
)

#: The errors of a non-blocking ``flock`` when another process holds the lock.
_BUSY_ERRNOS = (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES)
#: The errors of opening a lock path that is not a regular file (a link, a folder, a socket).
_NOT_A_FILE_ERRNOS = (errno.ELOOP, errno.EMLINK, errno.EISDIR, errno.ENXIO, errno.EOPNOTSUPP)


@dataclass
class _Held:
    """A lock this process holds: the lock file's path now, its descriptor, and the depth."""

    path: Path
    fd: int
    stack: contextlib.ExitStack
    depth: int = 1
    #: For the lock of a new root: the root's own lock, once the root was born locked.
    born: _Held | None = None


#: Root locks this process holds, by resolved root.
_HELD: dict[Path, _Held] = {}
#: New-root locks (``<parent>/.<name>.dnia.lock``) this process holds, by resolved root.
_NEW: dict[Path, _Held] = {}


class LockBusy(Exception):
    """A non-blocking :func:`flocked` found the lock held by another process."""


class RootLocked(DniaError):
    """Another command is writing into the same root (exit 2)."""


class NotALockFile(DniaError):
    """The lock path is a link, a folder, a FIFO, a socket or a device (exit 2)."""


def describe(path: Path, st: os.stat_result | None = None) -> str | None:
    """What ``path`` is when it is not a regular file of one name (``None`` when it is one)."""
    try:
        st = st if st is not None else os.lstat(path)
    except OSError:
        return None
    mode = st.st_mode
    if stat.S_ISLNK(mode):
        try:
            target = os.readlink(path)
        except OSError:
            target = "?"
        broken = "" if os.path.exists(path) else " (broken)"
        return f"a symbolic link to {target}{broken}"
    kinds = (
        (stat.S_ISDIR, "a folder"),
        (stat.S_ISFIFO, "a FIFO (named pipe)"),
        (stat.S_ISSOCK, "a socket"),
        (stat.S_ISCHR, "a character device"),
        (stat.S_ISBLK, "a block device"),
    )
    for test, name in kinds:
        if test(mode):
            return name
    if not stat.S_ISREG(mode):
        return "not a regular file"
    if st.st_nlink > 1:
        return f"a file with {st.st_nlink} names (a hard link: another name may lie elsewhere)"
    return None


def _refuse(path: Path, what: str) -> NotALockFile:
    return NotALockFile(
        f"{path}: is {what}, not a lock file; nothing was written through it; remove it "
        "(dnia never made it) and run again"
    )


def _open_lock_file(path: Path) -> int:
    """Open (creating) the lock file ``path``: a regular file of one name, never a link."""
    try:
        fd = os.open(path, _OPEN_FLAGS, 0o644)
    except OSError as exc:
        what = describe(path) if exc.errno in _NOT_A_FILE_ERRNOS else None
        if what is not None:
            raise _refuse(path, what) from None
        raise
    try:
        what = describe(path, os.fstat(fd))
    except BaseException:
        os.close(fd)
        raise
    if what is not None:
        os.close(fd)
        raise _refuse(path, what)
    return fd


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
    NotALockFile
        ``path`` is a symbolic link, a folder, a FIFO, a socket, a device or a
        hard link: it is neither followed nor written.
    LockBusy
        Not blocking, when another process holds the lock.
    OSError
        From opening the file (no permission, a read-only file system, ...):
        never taken for a busy lock, whatever its errno.
    """
    fd = _open_lock_file(Path(path))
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


def _holder(fd: int) -> str:
    """Who holds the lock, from the lock file's contents (read through ``fd``), for the message."""
    for _ in range(20):  # the holder writes its name just after it takes the lock
        try:
            info = json.loads(os.pread(fd, 4096, 0).decode("utf-8"))
            return (
                f"'dnia {info.get('command', '?')}' (pid {info.get('pid', '?')} on host "
                f"{info.get('host', '?')}, since {info.get('since', '?')})"
            )
        except (OSError, ValueError, AttributeError):
            time.sleep(0.01)
    return "another process"


def _acquire(
    path: Path, command: str, busy: Callable[[str], str]
) -> tuple[contextlib.ExitStack, int]:
    """Take the lock file ``path`` and write the holder's name into it.

    ``busy`` makes the message of :class:`RootLocked` from the holder's name.
    Returns the stack that holds the lock (closing it releases the lock) and
    the lock file's descriptor.
    """
    while True:
        stack = contextlib.ExitStack()
        fd = stack.enter_context(_opened(path))
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            if exc.errno not in _BUSY_ERRNOS:
                stack.close()
                raise
            who = _holder(fd)
            stack.close()
            raise RootLocked(busy(who)) from None
        # The previous holder may have removed the file between our open and
        # our flock: then we hold a lock on a file nobody else can see; retry.
        try:
            same = os.path.samestat(os.fstat(fd), os.lstat(path))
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
    os.pwrite(fd, (json.dumps(info) + "\n").encode(), 0)
    return stack, fd


@contextlib.contextmanager
def _opened(path: Path) -> Iterator[int]:
    fd = _open_lock_file(path)
    try:
        yield fd
    finally:
        os.close(fd)


def _release(held: _Held) -> None:
    """Remove the lock file if it is still the one held (never another's), then release it."""
    with contextlib.suppress(OSError):
        if os.path.samestat(os.fstat(held.fd), os.lstat(held.path)):
            os.unlink(held.path)
    held.stack.close()


_WHY = {
    errno.EACCES: "permission denied",
    errno.EPERM: "permission denied",
    errno.EROFS: "the file system is read-only",
    errno.ENOSPC: "no space left on the device",
}


def _busy_root(path: Path) -> Callable[[str], str]:
    return lambda who: (
        f"{path.parent}: another command is writing into this root: {who}; wait for it "
        f"to finish (its lock is {path})"
    )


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
    NotALockFile
        When ``ROOT/.dnia.lock`` is a link, a folder, a FIFO, a socket or a device.
    """
    key = Path(root).resolve()
    held = _HELD.get(key)
    if held is not None:
        held.depth += 1
        try:
            yield
        finally:
            held.depth -= 1
        return
    path = key / LOCK_NAME
    try:
        stack, fd = _acquire(path, command, _busy_root(path))
    except OSError as exc:
        why = _WHY.get(exc.errno or 0)
        if why is None:
            raise
        raise DniaError(
            f"{key}: cannot write into this root: {why} (creating its lock file {LOCK_NAME})"
        ) from None
    held = _HELD[key] = _Held(path, fd, stack)
    try:
        yield
    finally:
        del _HELD[key]
        _release(held)


def new_root_lock_path(root: str | os.PathLike) -> Path:
    """The lock of a root that does not exist yet: ``<parent>/.<name>.dnia.lock``."""
    root = Path(root).resolve()
    return root.parent / f".{root.name}{LOCK_NAME}"


def _missing_parents(folder: Path) -> list[Path]:
    """``folder`` and its ancestors that do not exist yet, deepest first."""
    missing = []
    p = folder
    while not os.path.lexists(p) and p != p.parent:
        missing.append(p)
        p = p.parent
    return missing


def _remove_empty(folders: list[Path]) -> None:
    for p in folders:
        with contextlib.suppress(OSError):
            p.rmdir()


@contextlib.contextmanager
def writing_root(
    root: str | os.PathLike, command: str, *, hint: str = "choose another ROOT"
) -> Iterator[None]:
    """Hold the lock of ``root`` while a command lays it out or writes into it.

    An existing folder is locked with :func:`root_lock`.  For a root that does
    not exist yet, ``<parent>/.<name>.dnia.lock`` (:func:`new_root_lock_path`)
    is held instead, its missing parents made first (and removed again where
    still empty when the block fails); a root the block lays out can be born
    locked with :func:`lock_new_root`, and that lock is held to the end of the
    block.  Nested calls for the same root in one process nest.

    Parameters
    ----------
    root:
        The root to write.
    command:
        The command, named to a second writer (``ingest``).
    hint:
        What the message of a parent that cannot be made or written suggests.

    Raises
    ------
    RootLocked
        Another process holds the lock (of the root, or of the new root).
    NotALockFile
        Either lock path is a link, a folder, a FIFO, a socket or a device.
    DniaError
        The parent folder cannot be made or written.
    """
    root = Path(root).expanduser()
    if root.is_dir():
        with root_lock(root, command):
            yield
        return
    key = root.resolve()
    held = _NEW.get(key)
    if held is not None:
        held.depth += 1
        try:
            yield
        finally:
            held.depth -= 1
        return
    path = new_root_lock_path(root)
    missing = _missing_parents(path.parent)
    created: list[Path] = []  # the folders this run made, deepest first (removed where empty)
    busy = lambda who: (  # noqa: E731
        f"{root}: another command is writing into this root (laying it out): {who}; wait "
        f"for it to finish (its lock is {path})"
    )
    try:
        for p in reversed(missing):
            try:
                os.mkdir(p)
                created.insert(0, p)
            except FileExistsError:  # made meanwhile by another run for this root: shared
                if not p.is_dir():
                    raise
        stack, fd = _acquire(path, command, busy)
    except OSError as exc:
        _remove_empty(created)
        raise DniaError(
            f"{root}: cannot create the folder ({_WHY.get(exc.errno or 0, exc.strerror or exc)}); "
            f"{hint}"
        ) from None
    except BaseException:
        _remove_empty(created)
        raise
    held = _NEW[key] = _Held(path, fd, stack)
    try:
        if root.is_dir():  # laid out by a run that ended between our look and our lock
            with root_lock(root, command):
                yield
        else:
            yield
    finally:
        del _NEW[key]
        if held.born is not None:
            _HELD.pop(key, None)
            _release(held.born)
        _release(held)
        _remove_empty(created)


def lock_new_root(stage: str | os.PathLike, root: str | os.PathLike, command: str) -> None:
    """Lock the root that ``stage`` is about to be renamed to, before the rename.

    The lock file is made inside ``stage``, so the root appears with its lock
    held: no other command can write into it before this one is done (its
    manifest written, say).  It is released when the enclosing
    :func:`writing_root` of ``root`` ends; without one this does nothing.
    """
    key = Path(root).expanduser().resolve()
    new = _NEW.get(key)
    if new is None or new.born is not None:
        return
    stack, fd = _acquire(Path(stage) / LOCK_NAME, command, _busy_root(Path(stage) / LOCK_NAME))
    new.born = _Held(key / LOCK_NAME, fd, stack)
    _HELD[key] = new.born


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
