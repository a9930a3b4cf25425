"""What a ``dnia precompute-cues`` worker does with one clip: read, align, measure.

:func:`run_clip` is the worker function of the stage
(:func:`dnia.stages.run_stage`); it never raises (a clip's failure is its
result, the other clips go on).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dnia.align import cached_aligner, words_table_rows
from dnia.align.base import Aligner
from dnia.audio.decode import load_mono
from dnia.cues.clip import CueSettings, series_rows
from dnia.cues.features import measure
from dnia.errors import DependencyError
from dnia.stages import failure


@dataclass(frozen=True)
class ClipTask:
    """One clip to read and, as asked, align and measure."""

    clip_id: str
    path: str
    text: str
    align: bool
    measure: bool
    aligner: str
    aligner_options: tuple[tuple[str, Any], ...]
    settings: CueSettings


def aligner_for(name: str, options: tuple[tuple[str, Any], ...]) -> Aligner:
    """One aligner per process and request (the model loads once per worker).

    Raises
    ------
    DependencyError
        The backend's module or package is not installed.
    """
    try:
        return cached_aligner(name, **dict(options))
    except ImportError as exc:  # a backend module or its package is not installed
        raise DependencyError(
            f"the {name} aligner is not available here ({exc}); "
            "pip install dnia[asr], or choose another --aligner"
        ) from None


def run_clip(task: ClipTask) -> dict[str, Any]:
    """Read ``task``'s clip and align and measure it as asked.

    Returns
    -------
    dict
        ``clip_id``, ``sha256``, ``sample_rate`` (Hz), ``duration_s``,
        ``notes``, ``warnings``, and ``words`` (rows of the ``words`` table)
        and ``aligner`` (its provenance) when aligned, ``frames`` (rows) when
        measured; or only ``clip_id`` and ``error`` (one line) when it failed.
    """
    out: dict[str, Any] = {"clip_id": task.clip_id}
    try:
        audio = load_mono(task.path)
        x, sr, notes = audio.samples, audio.sample_rate, audio.notes
        out.update(
            sha256=audio.sha256,
            sample_rate=sr,
            duration_s=x.size / sr,
            notes=notes,
            warnings=audio.warnings,
        )
        if task.align:
            aligner = aligner_for(task.aligner, task.aligner_options)
            alignment = aligner.align(x, sr, task.text)
            out["words"] = words_table_rows(task.clip_id, alignment)
            out["aligner"] = dict(aligner.provenance())
            notes.extend(alignment.notes)
        if task.measure:
            out["frames"] = series_rows(task.clip_id, measure(x, sr, task.settings.features))
    except Exception as exc:  # one clip's failure must not stop the others
        return failure(task.clip_id, exc)
    return out
