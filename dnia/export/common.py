"""What every export format shares: the staged output folder and the tables to export.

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
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pyarrow as pa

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
        lines += [f"note: {n}" for n in self.notes]
        return "\n".join(lines)


def derived_available(root: Path) -> list[str]:
    """The derived configs (words, segments, frames, cues) whose table exists in ``root``."""
    from dnia.root import Root

    r = Root(Path(root))
    return [n for n in ("words", "segments", "frames", "cues") if r.derived(n).is_file()]


def cache_for(root: Path) -> Path:
    """The loader's per-root cache folder (its remembered audio facts are reused)."""
    from dnia.loader import _root_cache
    from dnia.paths import cache_dir

    return _root_cache(cache_dir() / "datasets", Path(root).resolve())


def load_built(
    root: Path,
    names: Sequence[str],
    *,
    embed_audio: bool = False,
    votes_path: str | os.PathLike | None = None,
    prompt_modes: Sequence[str] | None = None,
    jobs: int | None = 1,
) -> dict[str, Any]:
    """Build each config of ``names`` (see :func:`dnia.loader.build_config`), by name."""
    from dnia.loader import build_config

    cache = cache_for(root)
    out = {}
    for name in names:
        out[name] = build_config(
            root,
            name,
            embed_audio=embed_audio and name == "clips",
            votes_path=votes_path,
            prompt_modes=prompt_modes,
            jobs=jobs,
            cache=cache,
        )
    return out


def concat_splits(built: Any) -> pa.Table:
    """All splits of a built config as one table, in split order."""
    tables = list(built.splits.values())
    return pa.concat_tables(tables) if len(tables) > 1 else tables[0]


def uncertainty_names(values: Sequence[int | None]) -> list[str | None]:
    """Class indices of the ``uncertainty`` column back to ``"LU"`` / ``"VU"``."""
    from dnia.vocabulary import UNCERTAINTY_TYPES

    return [None if v is None else UNCERTAINTY_TYPES[v] for v in values]


def by_clip(table: pa.Table, column: str) -> Mapping[str, Any]:
    """``clip_id -> value`` of one column of a one-row-per-clip table."""
    return dict(zip(table.column("clip_id").to_pylist(), table.column(column).to_pylist()))
