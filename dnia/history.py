"""The annotation's earlier versions: dated copies in ``ROOT/.annotation-history/``.

Before a command replaces a root's ``annotation.csv`` with different bytes
(``dnia ingest --force``, ``dnia ingest --recordings`` adding clips, ``dnia
download --force``), the annotation as it was is copied to
``ROOT/.annotation-history/annotation-<UTC time>.csv``, e.g.
``annotation-2026-12-25T04-13-18Z.csv``.  A copy is written under a
temporary name, fsynced and then linked to its final name, so it appears
whole or not at all, and an existing copy is never overwritten (a second
copy in the same second gets ``-2``, ``-3``, ...).  The folder is one of the
root contents no command's output may overwrite (:data:`dnia.outputs.ROOT_CONTENTS`);
to go back, copy a version onto ``annotation.csv`` by hand.
"""

from __future__ import annotations

import contextlib
import errno
import os
import stat
import tempfile
import time
from pathlib import Path

from dnia.errors import DniaError
from dnia.fsutil import TMP_PREFIX, fsync_dir

#: The folder of earlier annotations, relative to the root.
HISTORY_DIR = ".annotation-history"


def history_dir(root: str | os.PathLike) -> Path:
    """``ROOT/.annotation-history``."""
    return Path(root) / HISTORY_DIR


def _folder(root: Path) -> Path:
    """The history folder, made if missing; refused when something else has its name."""
    folder = history_dir(root)
    try:
        os.mkdir(folder, 0o777)
    except FileExistsError:
        st = os.lstat(folder)
        if not stat.S_ISDIR(st.st_mode):
            raise DniaError(
                f"{folder}: exists and is not a folder (a link or a file); expected the folder "
                "of the annotation's earlier versions; move it away, nothing was written"
            ) from None
    return folder


def keep_history(root: str | os.PathLike, *, now: float | None = None) -> Path | None:
    """Copy ``ROOT/annotation.csv`` into the history folder before it is replaced.

    Parameters
    ----------
    root:
        The root (the caller holds its lock, :func:`dnia.lock.root_lock`).
    now:
        The time the copy is named for, seconds since the epoch (default: now).

    Returns
    -------
    Path or None
        The copy written, or ``None`` when the root has no annotation.
    """
    root = Path(root)
    src = root / "annotation.csv"
    if not src.is_file():
        return None
    data = src.read_bytes()
    folder = _folder(root)
    stamp = time.strftime("%Y-%m-%dT%H-%M-%SZ", time.gmtime(time.time() if now is None else now))
    fd, tmp = tempfile.mkstemp(prefix=TMP_PREFIX + "annotation.", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, stat.S_IMODE(src.stat().st_mode))
        n = 1
        while True:
            dest = folder / f"annotation-{stamp}{'' if n == 1 else f'-{n}'}.csv"
            try:
                os.link(tmp, dest)  # fails on an existing name: never overwrites
                break
            except FileExistsError:
                n += 1
            except OSError as exc:  # a file system without hard links
                if exc.errno not in (errno.EPERM, errno.ENOTSUP, errno.EOPNOTSUPP, errno.EXDEV):
                    raise
                if os.path.lexists(dest):
                    n += 1
                    continue
                os.rename(tmp, dest)
                break
    finally:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
    fsync_dir(folder)
    return dest


def versions(root: str | os.PathLike) -> list[Path]:
    """The dated copies of ``root``'s earlier annotations, oldest first."""
    folder = history_dir(root)
    if not folder.is_dir():
        return []

    def order(p: Path) -> tuple[str, int]:
        stamp, _, n = p.stem.removeprefix("annotation-").partition("Z-")
        return (stamp.rstrip("Z"), int(n) if n.isdigit() else 1)

    return sorted((p for p in folder.glob("annotation-*.csv") if p.is_file()), key=order)
