"""The cue blocks an evaluation puts in its prompts, read from a root's derived tables.

:func:`load_cue_texts` reads each clip's ``cue_text`` from
``ROOT/derived/cues.parquet`` (checked fresh against the audio present), with
the loudness line written again in a mode's wording;
:func:`threshold_cue_texts` runs Algorithm 1 again on
``ROOT/derived/frames.parquet`` at a sensitivity mode's thresholds;
:class:`CueTexts` holds a run's blocks, one set per wording and thresholds.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

from dnia.cues.text import loudness_line, pitch_line, replace_cue_lines
from dnia.errors import DniaError, few
from dnia.fsutil import sha256_file
from dnia.prompting.modes import Mode


def _current_audio_sha256(root: Any, records: Sequence[Any]) -> dict[str, str | None]:
    out: dict[str, str | None] = {}
    for r in records:
        path = root.audio_path(r)
        out[r.clip_id] = sha256_file(path) if path.is_file() else None
    return out


def load_cue_texts(
    root: Any, records: Sequence[Any], modes: Sequence[Mode], wording: str | None = None
) -> dict[str, str]:
    """The ``cue_text`` of every record from ``ROOT/derived/cues.parquet`` (checked fresh).

    With ``wording`` (``"paper"`` or ``"directional"``), the loudness line
    is written again in that wording from the row's ``loudness_time``
    and ``loudness_direction``, whichever wording the table was computed with.

    Raises
    ------
    DniaError
        When the table is missing, stale, or lacks some clips; the message
        says ``dnia precompute-cues ROOT`` computes it.
    """
    from dnia.store import check_fresh, read_table  # deferred: pyarrow

    path = root.derived("cues")
    names = ", ".join(m.name for m in modes if m.has_cues)
    if not path.is_file():
        raise DniaError(
            f"{path} not found: mode(s) {names} need the vocal cues; compute them with "
            f"'dnia precompute-cues {root.path}'"
        )
    check_fresh(path, _current_audio_sha256(root, records))
    table, _ = read_table(path, "cues")
    texts = dict(zip(table.column("clip_id").to_pylist(), table.column("cue_text").to_pylist()))
    if wording is not None:
        for row in table.select(["clip_id", "loudness_time", "loudness_direction"]).to_pylist():
            line = loudness_line(row["loudness_time"], row["loudness_direction"], wording)
            texts[row["clip_id"]] = replace_cue_lines(texts[row["clip_id"]], loudness=line)
    missing = [r.clip_id for r in records if r.clip_id not in texts]
    if missing:
        raise DniaError(
            f"{path} has no cues for {few(missing)}; compute them with 'dnia precompute-cues {root.path}'"
        )
    return texts


def threshold_cue_texts(
    root: Any,
    records: Sequence[Any],
    cue_texts: Mapping[str, str],
    thresholds: tuple[float, float],
    wording: str = "paper",
) -> dict[str, str]:
    """Cue blocks with the loudness and pitch lines found again at other thresholds.

    Runs Algorithm 1 (:func:`dnia.cues.detect_from_frames`) on
    ``ROOT/derived/frames.parquet`` with the cues table's edge exclusion, and
    replaces the loudness (in ``wording``) and pitch lines of each block
    (:func:`dnia.cues.text.replace_cue_lines`); the duration lines stay.

    Raises
    ------
    DniaError
        When the frames table is missing or lacks a clip.
    """
    from dnia.cues.detect import detect_from_frames  # deferred: numpy
    from dnia.store import read_table  # deferred: pyarrow

    path = root.derived("frames")
    if not path.is_file():
        raise DniaError(
            f"{path} not found: the threshold modes need the per-second loudness and pitch; "
            f"compute them with 'dnia precompute-cues {root.path}'"
        )
    frames, prov = read_table(path, "frames")
    cues, _ = read_table(root.derived("cues"), "cues")
    edges = set(cues.column("edge_exclusion_s").to_pylist())
    edge = edges.pop() if len(edges) == 1 else 3.0
    wanted = {r.clip_id for r in records}
    rows = [row for row in frames.to_pylist() if row["clip_id"] in wanted]
    loud, pitch = thresholds
    found = detect_from_frames(
        rows,
        durations=prov.get("durations_s") or {},
        loudness_threshold=loud,
        pitch_threshold_hz=pitch,
        edge_s=edge,
    )
    out = {}
    for r in records:
        det = found.get(r.clip_id)
        if det is None:
            raise DniaError(f"{path} has no frames for {r.clip_id}; run 'dnia precompute-cues'")
        new_loud = loudness_line(
            det.loudness.time if det.loudness else None,
            det.loudness.direction if det.loudness else None,
            wording,
        )
        new_pitch = pitch_line(det.pitch.time if det.pitch else None)
        out[r.clip_id] = replace_cue_lines(cue_texts[r.clip_id], loudness=new_loud, pitch=new_pitch)
    return out


@dataclass
class CueTexts:
    """A run's cue blocks: one set per wording, and one per (thresholds, wording)."""

    by_wording: dict[str, dict[str, str]] = field(default_factory=dict)
    by_thresholds: dict[tuple[tuple[float, float], str], dict[str, str]] = field(
        default_factory=dict
    )

    @classmethod
    def load(cls, root: Any, records: Sequence[Any], modes: Sequence[Mode]) -> CueTexts:
        """Read the cue (and frames) tables the modes need; text-only modes read none."""
        out = cls()
        # One set of cue blocks per wording; the loudness line is written in the mode's.
        for w in dict.fromkeys(m.wording for m in modes if m.has_cues):
            out.by_wording[w] = load_cue_texts(root, records, modes, wording=w)
        for m in modes:
            tk = (m.thresholds, m.wording)
            if m.thresholds is not None and tk not in out.by_thresholds:
                out.by_thresholds[tk] = threshold_cue_texts(
                    root, records, out.by_wording[m.wording], m.thresholds, m.wording
                )
        return out

    def of(self, mode: Mode) -> dict[str, str] | None:
        """``clip_id -> cue_text`` of a mode, ``None`` for a mode without a cue block."""
        if not mode.has_cues:
            return None
        if mode.thresholds:
            return self.by_thresholds[(mode.thresholds, mode.wording)]
        return self.by_wording[mode.wording]
