"""Which entries of a source are laid out: the one ``annotation.csv`` and the audio, flat."""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from dnia.ingest.entry import Entry, IngestError
from dnia.ingest.source import Source
from dnia.root import ANNOTATION, AUDIO_EXTENSIONS


def _skipped(e: Entry) -> bool:
    return e.parts[0] == "__MACOSX" or any(p.startswith(".") for p in e.parts)


@dataclass
class Plan:
    """What :func:`plan_layout` chose.

    Attributes
    ----------
    annotation:
        The entry that becomes ``annotation.csv``, or the ``annotation=`` file.
    audio:
        The entries that become ``audio/<name>``.
    left_out:
        Files of the source not laid out.
    notes:
        Lines worth telling the user.
    """

    annotation: Entry | Path
    audio: list[Entry]
    left_out: int
    notes: list[str]


def _one_per_file(entries: Iterable[Entry]) -> list[Entry]:
    """``entries`` less those that name a file already named (a folder's link and its target)."""
    out: list[Entry] = []
    seen: set[tuple[int, int]] = set()
    for e in entries:
        if e.ident is not None:
            if e.ident in seen:
                continue
            seen.add(e.ident)
        out.append(e)
    return out


def plan_layout(src: Source, annotation: Path | None) -> Plan:
    """Choose the annotation (``annotation`` if given) and the audio files of ``src``."""
    files = [e for e in src.entries if not e.is_dir]
    usable = [e for e in files if not _skipped(e)]
    candidates = _one_per_file(e for e in usable if e.basename.casefold() == ANNOTATION)
    notes = []
    chosen: Entry | Path
    if annotation is not None:
        chosen = annotation
        if candidates:
            notes.append(f"used --annotation {annotation}; {candidates[0].name} was left out")
    elif len(candidates) == 1:
        chosen = candidates[0]
    elif not candidates:
        raise IngestError(
            f"{src.path}: no {ANNOTATION} inside; pass --annotation FILE (the release's audio "
            "archive holds only audio: 'dnia download' fetches the annotation from GitHub)"
        )
    else:
        names = ", ".join(e.name for e in candidates)
        raise IngestError(
            f"{src.path}: {len(candidates)} files named {ANNOTATION} ({names}); expected one: "
            "pass --annotation FILE, or ingest the folder that holds the one you want"
        )
    audio: list[Entry] = []
    by_name: dict[str, Entry] = {}
    for e in usable:
        if Path(e.basename).suffix.lower() not in AUDIO_EXTENSIONS:
            continue
        key = e.basename.casefold()
        if key in by_name and e.ident is not None and e.ident == by_name[key].ident:
            continue  # one file under two names (a link and its target): one clip
        if key in by_name:
            raise IngestError(
                f"{src.path}: two audio files named {e.basename}: {by_name[key].name} and "
                f"{e.name}; expected one per clip (ingest the folder that holds the clips you want)"
            )
        by_name[key] = e
        audio.append(e)
    if not audio:
        notes.append(f"no audio files ({' '.join(AUDIO_EXTENSIONS)}) in {src.path}")
    used = len(audio) + (1 if isinstance(chosen, Entry) else 0)
    return Plan(chosen, audio, len(files) - used, notes)
