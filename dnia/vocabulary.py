"""The closed vocabularies of the release: option letters and uncertainty types.

Every module that names the five options or the two uncertainty types takes
them from here, so the order (A..E, LU before VU) is fixed in one place:
class-label indices, report columns and prompt choices all follow it.
"""

from __future__ import annotations

from typing import Literal

Letter = Literal["A", "B", "C", "D", "E"]
"""One of the five next-step options of a clip."""

LETTERS: tuple[Letter, ...] = ("A", "B", "C", "D", "E")
"""The options in release order; ``label`` class index ``i`` is ``LETTERS[i]``."""

Uncertainty = Literal["LU", "VU"]
"""Language uncertainty (``LU``) or vocal-tone uncertainty (``VU``)."""

UNCERTAINTY_TYPES: tuple[Uncertainty, ...] = ("LU", "VU")
"""The uncertainty types in release order; ``uncertainty`` class index ``i`` is ``UNCERTAINTY_TYPES[i]``."""

GROUPS: tuple[str, ...] = ("All", *UNCERTAINTY_TYPES)
"""The groups a report breaks results into: every clip, then each uncertainty type."""

FILLERS: tuple[str, ...] = (
    "um",
    "umm",
    "uhm",
    "uh",
    "uhh",
    "er",
    "err",
    "erm",
    "hmm",
    "hm",
    "mm",
    "ah",
    "ahh",
    "eh",
)
"""Vocalised fillers (hesitation tokens), lowercased, one word each: "err" is the paper's own
spelling ("and, err, take", twice in its examples).  WER removes them from both sides
(:mod:`dnia.transcribe.wer`), the lexicon baseline counts them as hesitation signals
(:mod:`dnia.prompting.lexicon`), and Whisper's kept hesitations are counted by them.  Hedges
and stalling phrases ("maybe", "let me think") are words a speaker said, not fillers: WER keeps
them."""

PAPER_PROMPT = "Umm, let me think like, hmm... Okay, here's what I'm, like, thinking."
"""The paper's initial prompt for Whisper, so that it keeps hesitations and repairs (the
``initial_prompt`` of ``dnia transcribe`` and of the ``whisper-words`` aligner)."""
