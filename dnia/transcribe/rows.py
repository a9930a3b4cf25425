"""The rows and the provenance of ``derived/transcripts.parquet`` (:data:`dnia.schema.TRANSCRIPTS`).

A transcript's expensive part (its ``text`` and ``words``, from the model) is
kept from run to run; the columns compared with the annotation
(``reference_words``, ``edits``, ``wer``) and ``hesitations`` are derived
again on every run (:func:`assemble_row`), so a corrected annotation or a
filled one needs no model.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dnia.sources import ClipRecord
from dnia.store import make_provenance, write_table
from dnia.tables import table_from_rows
from dnia.transcribe.wer import hesitations_in, word_edits

__all__ = [
    "TABLE",
    "Transcript",
    "assemble_row",
    "reference_of",
    "text_sha256",
    "transcripts_provenance",
    "unscored_reason",
    "write_transcripts",
]

#: The table's name in :data:`dnia.schema.SCHEMAS` and under ``ROOT/derived``.
TABLE = "transcripts"


def text_sha256(text: str) -> str:
    """sha256 of a text (UTF-8), hex."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class Transcript:
    """What the model gave for one clip, and the audio it heard."""

    clip_id: str
    text: str
    #: Whisper's words: dicts with ``word``, ``start``, ``end`` (s) and ``probability``.
    words: list[dict[str, Any]]
    sha256: str


def reference_of(record: ClipRecord, filled: Mapping[str, str]) -> str | None:
    """The annotation's transcription to score ``record``'s transcript against, if any.

    None when the annotation has no transcription (a clip of new recordings)
    or holds the very text ``dnia transcribe --fill`` wrote there (``filled``:
    clip id -> sha256 of that text): a transcript is not scored against itself.
    """
    ref = record.transcription
    if not ref.strip():
        return None
    if filled.get(record.clip_id) == text_sha256(ref):
        return None
    return ref


def unscored_reason(record: ClipRecord, filled: Mapping[str, str]) -> str:
    """Why ``record``'s transcript has no WER, in a few words."""
    ref = record.transcription
    if not ref.strip():
        return (
            "no transcription in the annotation yet to compare with (on a root of 'dnia "
            "ingest --recordings', --fill writes this transcript there)"
        )
    if filled.get(record.clip_id) == text_sha256(ref):
        return "not scored: the annotation holds the transcript --fill wrote"
    return "not scored: the annotation's transcription has no word once hesitations are removed"


def assemble_row(
    record: ClipRecord,
    transcript: Transcript,
    request: Mapping[str, Any],
    filled: Mapping[str, str],
) -> dict[str, Any]:
    """One row of the table: the transcript, the run's settings and its WER against the annotation.

    The WER columns are null where :func:`reference_of` gives no reference or
    the reference normalises to no word (all hesitations).
    """
    ref = reference_of(record, filled)
    edits: int | None = None
    n_ref: int | None = None
    if ref is not None:
        e, n = word_edits(ref, transcript.text)
        if n > 0:
            edits, n_ref = e, n
    return {
        "clip_id": record.clip_id,
        "text": transcript.text,
        "words": transcript.words,
        "model": request["model"],
        "initial_prompt": request["initial_prompt"],
        "beam_size": request["beam_size"],
        "reference_words": n_ref,
        "edits": edits,
        "wer": None if n_ref is None or edits is None else edits / n_ref,
        "hesitations": hesitations_in(transcript.text),
        "audio_sha256": transcript.sha256,
    }


def transcripts_provenance(
    request: Mapping[str, Any],
    model: Mapping[str, Any],
    shas: Mapping[str, str],
    filled: Mapping[str, str],
) -> dict[str, Any]:
    """The table's provenance.

    Parameters
    ----------
    request:
        The cache key: ``model``, ``model_revision``, ``initial_prompt``,
        ``beam_size``; a clip is reused only under the same request.
    model:
        The model's own provenance (faster-whisper and CTranslate2 versions,
        the model folder, decoding parameters).
    shas:
        Clip id -> sha256 of the audio each transcript was computed from.
    filled:
        Clip id -> sha256 of the text ``--fill`` wrote into the annotation.
    """
    return make_provenance(
        TABLE,
        request=dict(request),
        **{k: v for k, v in model.items() if k not in ("table", "request")},
        audio_sha256=dict(shas),
        filled_text_sha256=dict(filled),
    )


def write_transcripts(
    path: Path, rows: list[dict[str, Any]], provenance: Mapping[str, Any]
) -> None:
    """Write the rows atomically with their provenance (:func:`dnia.store.write_table`)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    write_table(path, table_from_rows(TABLE, rows), provenance)
