"""The folder an export writes: checked, staged beside ``--out``, renamed into place.

An export is written into a temporary folder beside ``--out`` and renamed
into place when complete, so an interrupted export leaves either nothing or
the whole folder.  An existing non-empty ``--out`` is replaced only with
``force`` and only when an earlier export wrote it (it holds the marker
``.dnia-output.json``); the root, a folder holding it, and anything the
root holds are never a valid ``--out`` (:mod:`dnia.outputs`).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from dnia.fsutil import fsync_dir
from dnia.outputs import check_output, check_replaceable, write_marker

#: Prefix of the temporary folders an export stages its output in.
STAGE_PREFIX = ".dnia-tmp-export-"


#: The command name in the marker of an export folder.
MARKER_COMMAND = "export"


def check_out(
    out: str | os.PathLike,
    root: str | os.PathLike,
    *,
    force: bool,
    reads: Sequence[str | os.PathLike | None] = (),
) -> Path:
    """Check that ``out`` may receive an export of ``root``; return it resolved.

    ``out`` may not be, hold or lie inside the root's annotation, audio,
    derived tables, originals, votes or manifest, nor any file in ``reads``
    (a votes CSV); a new folder inside the root elsewhere is fine.  A
    non-empty ``out`` is replaced only with ``force``, and only when an
    earlier export wrote it (its marker, :data:`dnia.outputs.MARKER`).

    Raises
    ------
    DniaError
        (:class:`~dnia.outputs.OutputRefused`) naming the path and why.
    """
    out_p = check_output(out, option="--out", roots=[root], reads=reads)
    check_replaceable(out_p, option="--out", command=MARKER_COMMAND, force=force)
    return out_p


@contextlib.contextmanager
def staged_folder(out: Path) -> Iterator[Path]:
    """Yield a temporary folder that replaces ``out`` when the block ends without error.

    The temporary folder lives beside ``out`` so the final rename is atomic;
    on an error it is removed and ``out`` is left as it was.
    """
    out = Path(out)
    parent = out.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
        tmp = Path(tempfile.mkdtemp(prefix=f"{STAGE_PREFIX}{out.name}.", dir=parent))
    except OSError as exc:  # name the folder asked for, not the temporary one
        raise OSError(exc.errno, exc.strerror, str(out)) from None
    try:
        # mkdtemp makes 0700; the export gets the mode a plain mkdir would.
        os.chmod(tmp, 0o777 & ~_umask())
        try:
            yield tmp
            write_marker(tmp, MARKER_COMMAND)
            _fsync_tree(tmp)
        except OSError as exc:
            if exc.filename is None:  # pyarrow and write() name no file: name the export
                raise OSError(exc.errno, exc.strerror, str(out)) from exc
            raise
        if out.exists():
            old = Path(tempfile.mkdtemp(prefix=f"{STAGE_PREFIX}old-{out.name}.", dir=parent))
            os.rmdir(old)
            os.rename(out, old)
            os.rename(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.rename(tmp, out)
        fsync_dir(parent)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _fsync_tree(folder: Path) -> None:
    for dirpath, _, filenames in os.walk(folder):
        for name in filenames:
            with contextlib.suppress(OSError):
                fd = os.open(os.path.join(dirpath, name), os.O_RDONLY)
                try:
                    os.fsync(fd)
                finally:
                    os.close(fd)
        fsync_dir(dirpath)


@dataclass
class ExportResult:
    """What an export wrote: the folder, its files (relative paths) and notes for the user."""

    out: Path
    format: str
    files: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)
    counts: dict[str, int] = field(default_factory=dict)

    def summary(self) -> str:
        """A few lines for the terminal."""
        lines = [f"wrote {self.format} export to {self.out} ({len(self.files)} files)"]
        lines += [f"  {k}: {v}" for k, v in self.counts.items()]
        lines += [f"note: {n}" for n in dict.fromkeys(self.notes)]  # once, where configs share it
        return "\n".join(lines)
