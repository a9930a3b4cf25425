"""Whisper's own transcript of each clip, and dnia's one WER definition.

::

    from dnia.transcribe import transcribe_root, pooled_wer
    report = transcribe_root("dnia-root")          # tiny.en, the paper's prompt, beam 5
    print(report.pooled_wer, report.hesitations_kept)

:mod:`dnia.transcribe.wer` holds the WER definition (lowercase, punctuation
removed, hesitation tokens removed from both sides, word-level edit distance,
pooled over clips) that ``dnia transcribe``, the tests and the benchmarks all
use; the paper's initial prompt (``PAPER_PROMPT``) is
:data:`dnia.vocabulary.PAPER_PROMPT`.  :func:`transcribe_root` writes
``ROOT/derived/transcripts.parquet`` (docs/tables.md).  The WER names import
nothing heavy; the others load numpy and pyarrow on first use.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dnia.lazy import LazyExports
from dnia.transcribe.wer import (
    HESITATIONS,
    hesitations_in,
    normalise_words,
    pooled_from_counts,
    pooled_wer,
    word_edits,
)
from dnia.vocabulary import PAPER_PROMPT

if TYPE_CHECKING:
    from dnia.transcribe.report import ClipOutcome, TranscribeReport
    from dnia.transcribe.runner import FillRefused, transcribe_root

__all__ = [
    "HESITATIONS",
    "PAPER_PROMPT",
    "ClipOutcome",
    "FillRefused",
    "TranscribeReport",
    "hesitations_in",
    "normalise_words",
    "pooled_from_counts",
    "pooled_wer",
    "transcribe_root",
    "word_edits",
]

_EXPORTS = LazyExports(
    __name__,
    {
        "dnia.transcribe.report": ("ClipOutcome", "TranscribeReport"),
        "dnia.transcribe.runner": ("FillRefused", "transcribe_root"),
    },
)
__getattr__ = _EXPORTS.getattr
__dir__ = _EXPORTS.dir
