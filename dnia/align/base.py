"""The alignment interface every backend implements.

The unit of alignment is the *release word*: a whitespace token of the
release transcription, punctuation kept (``"lab"``, ``"A,"``).  The ``words``
table has one row per release word, in order (``word_index`` 0..n-1), so the
sub-instruction cuts of :mod:`dnia.cues` (which fall on whitespace) map onto
words exactly.  A backend that tokenises differently (whisperx drops
punctuation, pocketsphinx has no symbols) maps its output back onto these
words; a word it gave no time gets ``start``/``end`` ``None`` and status
``"missing"`` (or ``"interpolated"`` once a time has been filled in from its
neighbours), never silently dropped.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

#: A word's status in an alignment and in the ``words`` table.
WordStatus = Literal["aligned", "interpolated", "missing"]


def release_words(text: str) -> list[str]:
    """The release words of a transcription: its whitespace tokens, in order."""
    return text.split()


@dataclass
class AlignedWord:
    """One release word with its time span in seconds from the clip's start."""

    word: str
    start: float | None
    end: float | None
    score: float | None = None
    status: WordStatus = "aligned"


@dataclass
class Alignment:
    """The words of one clip and where they came from."""

    words: list[AlignedWord]
    backend: str
    model: str
    backend_version: str
    model_revision: str | None = None
    #: The backend's own transcription, where it made one (re-transcription).
    transcript: str | None = None
    #: Words or tokens the backend could not handle, for the report.
    notes: list[str] = field(default_factory=list)
    #: The clip's length in seconds (the bound :func:`dnia.align.interpolate_missing` fills to).
    duration_s: float | None = None


class Aligner(ABC):
    """A word aligner.  Subclasses import their heavy packages in ``__init__``."""

    #: The ``--aligner`` name: ``whisperx``, ``faster-whisper`` or ``pocketsphinx``.
    name: str = ""
    #: Rules that change the words without being an option, part of a words table's
    #: cache key: words computed before a rule changed are aligned again (the bundled
    #: backends name the resampler of their input, :data:`dnia.align.signal.INPUT_RULES`).
    cache_rules: ClassVar[dict[str, Any]] = {}

    @abstractmethod
    def align(self, audio: np.ndarray, sample_rate: int, text: str) -> Alignment:
        """Align ``text`` (the release transcription) to ``audio``.

        Parameters
        ----------
        audio:
            float32 samples in [-1, 1), shape (frames,) (mono).
        sample_rate:
            Hz.  Backends resample internally to what their model needs.
        text:
            The transcription; the result has one word per release word.
        """

    def transcribe(self, audio: np.ndarray, sample_rate: int) -> Alignment:
        """The backend's own transcription with word times (where it can make one)."""
        raise NotImplementedError(f"the {self.name} aligner does not transcribe")

    def provenance(self) -> dict:
        """Backend, model and version for the words table's provenance."""
        return {}
