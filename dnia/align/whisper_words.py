"""The ``whisper-words`` aligner: Whisper's own word timestamps, mapped onto the text.

Where ``faster-whisper`` force-aligns the given text, this aligner lets
Whisper transcribe the clip (faster-whisper with ``word_timestamps=True``,
the paper's initial prompt by default, beam 5, CTranslate2's seed fixed at
0) and gives each word of the text the times of the Whisper words it maps
onto (:func:`dnia.align.words.map_to_release`).  On a clip whose text *is*
Whisper's transcript (new recordings after ``dnia transcribe --fill``, or
``dnia decide``) the mapping is one to one and the alignment costs nothing
beyond the transcription; that is how ``dnia decide`` aligns, so
``precompute-cues --aligner whisper-words`` on such a root computes the
cue block ``decide`` prints.

Words of the text Whisper did not say get status ``"missing"`` and the cue
stage estimates their times from their neighbours, as for every aligner.
"""

from __future__ import annotations

import os
from typing import Any, ClassVar

import numpy as np

from dnia.align.base import Aligner, Alignment, release_words
from dnia.align.faster_whisper_backend import FasterWhisperAligner
from dnia.align.signal import INPUT_RULES
from dnia.align.words import BackendWord, map_to_release, missing_notes
from dnia.vocabulary import PAPER_PROMPT


def words_onto_text(text: str, transcription: Alignment) -> Alignment:
    """The words of ``text`` with the times of ``transcription``'s words (an :class:`Alignment`).

    Parameters
    ----------
    text:
        The transcription to align (its whitespace tokens are the words).
    transcription:
        Whisper's own transcription of the clip
        (:meth:`FasterWhisperAligner.transcribe`), times in seconds.
    """
    backend = [BackendWord(w.word, w.start, w.end, w.score) for w in transcription.words]
    words = map_to_release(release_words(text), backend)
    return Alignment(
        words=words,
        backend=WhisperWordsAligner.name,
        model=transcription.model,
        backend_version=transcription.backend_version,
        model_revision=transcription.model_revision,
        transcript=transcription.transcript,
        notes=missing_notes(words, "Whisper's transcript has no word for it"),
        duration_s=transcription.duration_s,
    )


class WhisperWordsAligner(Aligner):
    """Whisper's transcription with word times, mapped onto the text (module docstring).

    Parameters
    ----------
    model, device, compute_type, threads, beam_size:
        As for :class:`~dnia.align.faster_whisper_backend.FasterWhisperAligner`.
    initial_prompt:
        Whisper's initial prompt; the paper's
        (:data:`dnia.vocabulary.PAPER_PROMPT`) by default, ``""`` for none.
    """

    name = "whisper-words"
    cache_rules: ClassVar[dict[str, Any]] = {
        **INPUT_RULES,
        "times": "whisper word timestamps",
    }

    def __init__(
        self,
        model: str | os.PathLike | None = None,
        *,
        device: str = "cpu",
        compute_type: str | None = None,
        threads: int | None = None,
        beam_size: int = 5,
        initial_prompt: str = PAPER_PROMPT,
    ) -> None:
        self.whisper = FasterWhisperAligner(
            model, device=device, compute_type=compute_type, threads=threads, beam_size=beam_size
        )
        self.initial_prompt = initial_prompt or None

    def transcribe(self, audio: np.ndarray, sample_rate: int) -> Alignment:
        """Whisper's own transcription of the clip, with this aligner's prompt."""
        return self.whisper.transcribe(audio, sample_rate, initial_prompt=self.initial_prompt)

    def align(self, audio: np.ndarray, sample_rate: int, text: str) -> Alignment:
        """Transcribe the clip and map ``text``'s words onto Whisper's (module docstring)."""
        return words_onto_text(text, self.transcribe(audio, sample_rate))

    def provenance(self) -> dict[str, Any]:
        prov = self.whisper.provenance()
        prov["backend"] = self.name
        prov["parameters"] = {
            **prov["parameters"],
            "mode": "Whisper's own word timestamps, mapped onto the annotation's words",
            "initial_prompt": self.initial_prompt,
        }
        return prov
