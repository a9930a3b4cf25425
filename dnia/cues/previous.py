"""What an earlier ``dnia precompute-cues`` run left that this one may reuse.

Its words and frames, per clip, with the provenance that says under which
aligner request and feature settings they were computed, the sha256 of each
clip's audio, the sha256 of the transcription aligned, the durations, rates
and audio warnings (see :mod:`dnia.cues.pipeline`, "Incremental").
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any

from dnia.cues.writer import TABLES, ClipInputs, text_sha256
from dnia.errors import DniaError, NothingToDoError
from dnia.root import Root
from dnia.sources import ClipRecord
from dnia.store import read_table

__all__ = ["EarlierTable", "Previous", "nothing_to_compute", "previous_run"]


@dataclass
class EarlierTable:
    """Rows and provenance of one table from a previous run."""

    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def shas(self) -> dict[str, str]:
        return self.provenance.get("audio_sha256") or {}

    def key(self, name: str) -> Any:
        return (self.provenance.get("cue_stage") or {}).get(name)


def _load(root: Root, name: str, notes: list[str]) -> EarlierTable:
    """Table ``name`` of ``root``'s derived folder by clip (none there or unreadable: empty)."""
    path = root.derived(name)
    if not path.is_file():
        return EarlierTable()
    try:
        table, prov = read_table(path, name)
    except DniaError as exc:
        notes.append(f"{path}: unreadable, recomputing it ({exc})")
        return EarlierTable()
    rows: dict[str, list[dict[str, Any]]] = {}
    for r in table.to_pylist():
        rows.setdefault(r["clip_id"], []).append(r)
    return EarlierTable(rows, prov)


@dataclass
class Previous:
    """What a previous run left that this one may reuse: its words and frames."""

    words: EarlierTable
    frames: EarlierTable
    #: Whether the words were aligned with this run's request, the frames measured so.
    words_ok: bool
    frames_ok: bool

    @cached_property
    def texts(self) -> dict[str, str]:
        return self.words.provenance.get("text_sha256") or {}

    @cached_property
    def durations(self) -> dict[str, float]:
        return {
            **(self.frames.provenance.get("durations_s") or {}),
            **(self.words.provenance.get("durations_s") or {}),
        }

    @cached_property
    def rates(self) -> dict[str, int]:
        return self.frames.provenance.get("sample_rates") or {}

    @cached_property
    def warnings(self) -> dict[str, list[str]]:
        return self.frames.provenance.get("audio_warnings") or {}

    def has_words(self, rec: ClipRecord) -> bool:
        """Words of ``rec``'s transcription aligned with this run's request."""
        cid = rec.clip_id
        return (
            self.words_ok
            and cid in self.words.rows
            and self.texts.get(cid) == text_sha256(rec.transcription)
        )

    def has_frames(self, clip_id: str) -> bool:
        """Frames of ``clip_id`` measured with this run's settings."""
        return self.frames_ok and clip_id in self.frames.rows and clip_id in self.durations

    def inputs(
        self,
        rec: ClipRecord,
        sha256: str | None,
        *,
        words: bool = True,
        frames: bool = True,
        warnings: bool = False,
    ) -> ClipInputs:
        """``rec``'s inputs from the previous run (the words, frames, warnings as asked)."""
        cid = rec.clip_id
        return ClipInputs(
            rec,
            sha256,
            self.durations.get(cid, 0.0),
            self.rates.get(cid),
            self.words.rows[cid] if words else [],
            self.frames.rows[cid] if frames else [],
            list(self.warnings.get(cid) or []) if warnings else [],
        )


def previous_run(
    root: Root,
    records: Sequence[ClipRecord],
    request: Mapping[str, Any],
    features_key: Mapping[str, Any],
    force: bool,
    notes: list[str],
) -> Previous:
    """The previous run's tables (none with ``force``); an unreadable one is noted.

    Raises
    ------
    NothingToDoError
        No clip has audio and there are no words nor frames to keep.
    """
    # All four are read, so an unreadable one is noted; words and frames are reused.
    previous = {name: (EarlierTable() if force else _load(root, name, notes)) for name in TABLES}
    words, frames = previous["words"], previous["frames"]
    if (
        not words.rows
        and not frames.rows
        and not any(root.audio_path(r).is_file() for r in records)
    ):
        raise nothing_to_compute(root, records)
    return Previous(
        words,
        frames,
        words_ok=words.key("align") == request,
        frames_ok=frames.key("features") == features_key,
    )


def nothing_to_compute(root: Root, records: Sequence[ClipRecord]) -> NothingToDoError:
    return NothingToDoError(
        f"{root.audio_dir}: nothing to compute: no clip has audio (none of the {len(records)} "
        f"clips of {root.annotation_path} has its file there); no table was written; copy the "
        "release's WAV files there or run 'dnia download'"
    )
