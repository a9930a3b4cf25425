"""What a ``dnia transcribe`` worker does with one clip: read it and transcribe it.

:func:`run_clip` is the worker function of the stage
(:func:`dnia.stages.run_stage`); it never raises (a clip's failure is its
result, the other clips go on).  Each process loads the model once
(:func:`dnia.align.cached_aligner`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from dnia.align import cached_aligner
from dnia.align.faster_whisper_backend import FasterWhisperAligner
from dnia.audio.decode import load_mono
from dnia.errors import DependencyError
from dnia.stages import failure

__all__ = ["TranscribeTask", "model_for", "run_clip", "word_rows"]


@dataclass(frozen=True)
class TranscribeTask:
    """One clip to transcribe, and how."""

    clip_id: str
    path: str
    #: ``None`` (the bundled tiny.en), a faster-whisper name or a model folder.
    model: str | None
    #: faster-whisper's ``initial_prompt``; None for none.
    initial_prompt: str | None
    beam_size: int
    #: CPU threads of the model in this worker.
    threads: int
    #: Refuse the clip if its header says it lasts longer, seconds (None: no limit).
    max_duration_s: float | None = None
    #: ``cpu`` or ``cuda`` (resolved from ``auto`` before the tasks are made).
    device: str = "cpu"
    #: CTranslate2 compute type (``int8``, ``float32``, ...).
    compute_type: str = "int8"


def model_for(
    model: str | None,
    beam_size: int,
    threads: int,
    device: str = "cpu",
    compute_type: str = "int8",
) -> FasterWhisperAligner:
    """The faster-whisper model of this process for these settings (loaded once).

    Raises
    ------
    DependencyError
        faster-whisper is not installed, or the model cannot be found or loaded.
    """
    options: dict[str, Any] = {
        "beam_size": beam_size,
        "threads": threads,
        "device": device,
        "compute_type": compute_type,
    }
    if model is not None:
        options["model"] = model
    try:
        aligner = cached_aligner("faster-whisper", **options)
    except ImportError as exc:  # the backend module cannot be imported
        raise DependencyError(
            f"dnia transcribe needs faster-whisper ({exc}); pip install dnia[asr]"
        ) from None
    assert isinstance(aligner, FasterWhisperAligner)
    return aligner


def word_rows(alignment: Any) -> list[dict[str, Any]]:
    """The ``words`` column of a transcript: Whisper's words with times (s) and probability."""
    return [
        {
            "word": w.word,
            "start": w.start,
            "end": w.end,
            "probability": None if w.score is None else float(w.score),
        }
        for w in alignment.words
    ]


def run_clip(task: TranscribeTask) -> dict[str, Any]:
    """Read ``task``'s clip and transcribe it.

    Returns
    -------
    dict
        ``clip_id``, ``sha256`` (of the audio file), ``text``, ``words``
        (see :func:`word_rows`), ``notes`` (what reading the audio noticed:
        a downmix, a truncated or all-silent file) and ``model`` (the
        model's provenance); or only ``clip_id`` and ``error`` (one line)
        when it failed (unreadable or empty audio, a model error).
    """
    try:
        audio = load_mono(task.path, max_duration_s=task.max_duration_s)
        model = model_for(task.model, task.beam_size, task.threads, task.device, task.compute_type)
        alignment = model.transcribe(audio.samples, audio.sample_rate, task.initial_prompt)
    except Exception as exc:  # one clip's failure must not stop the others
        return failure(task.clip_id, exc)
    return {
        "clip_id": task.clip_id,
        "sha256": audio.sha256,
        "text": alignment.transcript or "",
        "words": word_rows(alignment),
        "notes": list(audio.notes) + list(audio.warnings),
        "model": model.provenance(),
    }
