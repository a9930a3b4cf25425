"""Where a command may write: the output path rule and the marker of a folder it wrote.

The rule, for every command that writes (``--out``, ``--json``, ``-o``,
``--to``): an output may never *be*, *hold* or *lie inside* anything the
command reads or that a DNIA root holds (``annotation.csv``, ``audio/``,
``.originals/``, ``derived/``, ``votes/``, ``data_manifest.csv``), nor be the
root or a folder above it, unless it lies inside a destination the command's
``--help`` documents (``derived/`` for ``precompute-cues`` and ``split``,
``ROOT/data_manifest.csv`` for ``manifest``, ...).  A new folder inside the
root that overlaps none of those (``ROOT/exports/hf``) is allowed.  Paths are
compared after resolving links (:meth:`pathlib.Path.resolve`), and existing
files also by device and inode (:func:`os.path.samefile`), so a link or a
second name for an input is caught too.

A folder a command writes whole (an export, a normalised copy) carries the
marker file :data:`MARKER` naming the command.  ``--force`` replaces only a
folder holding this command's marker: it never removes anything else.
Refusals raise :class:`OutputRefused` (exit 2) before anything is written.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

from dnia import __version__
from dnia.errors import DniaError
from dnia.fsutil import atomic_write_text

#: What a DNIA root holds that no output may overwrite, relative to the root: the
#: annotation and its dated earlier versions, the audio and what ``normalise --in-place``
#: replaced, the derived tables, the votes, the manifest, the writers' lock, and the
#: files by which ``ingest`` and ``download`` know the root is theirs.
ROOT_CONTENTS: tuple[str, ...] = (
    "annotation.csv",
    ".annotation-history",
    "audio",
    ".originals",
    "derived",
    "votes",
    "data_manifest.csv",
    ".dnia.lock",
    ".dnia-output.json",
    "download.json",
)

#: The marker file a command leaves in a folder it wrote whole.
MARKER = ".dnia-output.json"


class OutputRefused(DniaError):
    """An output path that would overwrite an input or a root's contents (exit 2)."""


def resolved(path: str | os.PathLike) -> Path:
    """``path`` made absolute with ``~`` expanded and every existing link resolved."""
    return Path(path).expanduser().resolve()


def _inside(a: Path, b: Path) -> bool:
    """Whether ``a`` is ``b`` or lies inside it (both resolved)."""
    return a == b or b in a.parents


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def enclosing_roots(path: Path) -> list[Path]:
    """The DNIA roots (folders holding ``annotation.csv``) that ``path`` is or lies inside."""
    found = []
    for folder in (path, *path.parents):
        if (folder / "annotation.csv").is_file() and folder.is_dir():
            found.append(folder)
    return found


def guarded_paths(
    roots: Iterable[str | os.PathLike] = (), reads: Iterable[str | os.PathLike | None] = ()
) -> list[Path]:
    """What an output may not overlap: each root's :data:`ROOT_CONTENTS` and the files read."""
    out: list[Path] = []
    for root in roots:
        r = resolved(root)
        out += [r / name for name in ROOT_CONTENTS]
    out += [resolved(p) for p in reads if p is not None]
    return out


def check_output(
    path: str | os.PathLike,
    *,
    option: str,
    roots: Iterable[str | os.PathLike] = (),
    reads: Iterable[str | os.PathLike | None] = (),
    allowed: Iterable[str | os.PathLike] = (),
    output_is_root: bool = False,
) -> Path:
    """Check that ``path`` may be written by a command; return it resolved.

    Parameters
    ----------
    path:
        The output the user named (a file or a folder).
    option:
        How the user named it (``--out``, ``--json``), for the message.
    roots:
        The DNIA roots the command reads or writes: ``path`` may not be one
        of them, hold one, or overlap their :data:`ROOT_CONTENTS`.  Any
        other root ``path`` lies inside (:func:`enclosing_roots`) counts too.
    reads:
        Further files or folders the command reads (``--manifest``, ``--votes``).
    allowed:
        Documented destinations of this command: a ``path`` inside one of
        them is accepted without further checks.
    output_is_root:
        The output is itself a root the command writes (``normalise --out``):
        its own ``annotation.csv`` does not make it a root to guard.

    Raises
    ------
    OutputRefused
        Naming the path and what it would overwrite.
    """
    roots = [resolved(r) for r in roots]
    reads = [p for p in reads if p is not None]
    out = resolved(path)
    for a in allowed:
        if _inside(out, resolved(a)):
            return out
    # Any other DNIA root the output lies in (a copy beside, the root of a command
    # that names none, such as 'eval report') is guarded the same way.
    found = enclosing_roots(out.parent if output_is_root else out)
    roots += [a for a in found if a not in roots]
    for r in roots:
        if _inside(r, out):
            what = "is the DNIA root" if r == out else "holds the DNIA root"
            raise OutputRefused(f"{option} {path}: {what} {r}; choose a path outside it")
    for g in guarded_paths(roots, reads):
        if _inside(out, g) or _inside(g, out) or _same_file(out, g):
            if out == g or _same_file(out, g):
                how = "is"
            elif _inside(out, g):
                how = "lies inside"
            else:
                how = "holds"
            raise OutputRefused(
                f"{option} {path}: {how} {g}, which this command reads or the root holds; "
                "writing there would destroy it; choose another path"
            )
    return out


def read_marker(folder: str | os.PathLike) -> dict[str, Any] | None:
    """The marker a command left in ``folder`` (``None`` when there is none or it is unreadable)."""
    try:
        data = json.loads((Path(folder) / MARKER).read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) else None


def marker_text(command: str, **fields: Any) -> str:
    """The JSON text of a marker naming ``command`` (and any ``fields``)."""
    body: dict[str, Any] = {"command": command, "dnia_version": __version__, **fields}
    return json.dumps(body, indent=2, sort_keys=True) + "\n"


def write_marker(folder: str | os.PathLike, command: str, **fields: Any) -> None:
    """Leave the marker naming ``command`` in ``folder`` (atomically)."""
    atomic_write_text(Path(folder) / MARKER, marker_text(command, **fields))


def written_by(folder: str | os.PathLike, command: str, **fields: Any) -> bool:
    """Whether ``folder`` holds the marker of ``command`` with these ``fields``."""
    m = read_marker(folder)
    if m is None or m.get("command") != command:
        return False
    return all(m.get(k) == v for k, v in fields.items())


def check_replaceable(
    folder: Path, *, option: str, command: str, force: bool, fields: Mapping[str, Any] = {}
) -> None:
    """Refuse to write over a non-empty ``folder`` unless ``force`` and this command wrote it.

    An absent or empty folder is always fine.  A non-empty one needs
    ``force`` and this command's marker (:func:`written_by`).

    Raises
    ------
    OutputRefused
        For a file in the way, a non-empty folder without ``force``, or one
        some other command or person wrote.
    """
    if not folder.exists():
        return
    if not folder.is_dir():
        raise OutputRefused(f"{option} {folder}: exists and is not a folder")
    if not any(folder.iterdir()):
        return
    ours = written_by(folder, command, **fields)
    if not force:
        hint = " or pass --force to replace it" if ours else ""
        raise OutputRefused(
            f"{option} {folder}: exists and is not empty; choose another folder{hint}"
        )
    if not ours:
        raise OutputRefused(
            f"{option} {folder}: not replaced: --force replaces only a folder that "
            f"'dnia {command}' wrote (it holds {MARKER}); this one does not, so it may hold "
            "data of yours; choose another folder or remove it yourself"
        )
