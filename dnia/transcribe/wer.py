"""The word error rate of a transcript against the annotation: dnia's one definition.

``dnia transcribe``, its tests and the benchmarks all measure WER with these
functions, so a number from one is comparable with a number from another.

Normalisation (:func:`normalise_words`)
    The text is lowercased; every character that is not a letter, a digit,
    an apostrophe or whitespace becomes a space (punctuation, hyphens and
    symbols split words: ``"left-hand"`` is two words); apostrophes at the
    edges of a word are stripped (``'cause`` -> ``cause``, ``don't`` stays);
    the hesitation tokens of :data:`HESITATIONS` are removed.  The release's
    transcriptions mostly omit hesitations, and the paper's prompt
    (:data:`dnia.vocabulary.PAPER_PROMPT`) exists to make Whisper keep them, so counting them
    as insertions would penalise the very thing the prompt asks for.
Edit distance (:func:`word_edits`)
    Levenshtein distance over the normalised words: substitutions, deletions
    and insertions each cost one, counted by ``jiwer.process_words`` with
    the normalisation above as its transform (:func:`jiwer_transform`), so
    the number is jiwer's WER of dnia's words.
Pooling (:func:`pooled_wer`)
    A corpus WER is the sum of the clips' edits over the sum of their
    reference words (not the mean of per-clip rates), so a long clip weighs
    as much as its words.

The normalisation is pure Python; the alignment is jiwer's (imported on first use).
"""

from __future__ import annotations

import functools
from collections.abc import Iterable
from typing import Any

from dnia.vocabulary import FILLERS

__all__ = [
    "HESITATIONS",
    "hesitations_in",
    "jiwer_transform",
    "normalise_words",
    "pooled_from_counts",
    "pooled_wer",
    "word_edits",
]

#: Hesitation tokens (:data:`dnia.vocabulary.FILLERS`): removed from both sides before WER,
#: counted by :func:`hesitations_in`.
HESITATIONS: frozenset[str] = frozenset(FILLERS)


def _tokens(text: str) -> list[str]:
    """Lowercased words of ``text``, punctuation removed, hesitations kept."""
    cleaned = "".join(
        ch if ch.isalnum() or ch == "'" or ch.isspace() else " " for ch in text.lower()
    )
    words = (w.strip("'") for w in cleaned.split())
    return [w for w in words if w]


def normalise_words(text: str) -> list[str]:
    """The words of ``text`` as WER compares them (see the module docstring).

    Parameters
    ----------
    text:
        A transcription or a transcript.

    Returns
    -------
    list of str
        Lowercased words without punctuation and without hesitation tokens,
        in order.

    Examples
    --------
    >>> normalise_words("Umm, go LEFT-hand... 'til the lab's door, uh, okay?")
    ['go', 'left', 'hand', 'til', 'the', "lab's", 'door', 'okay']
    """
    return [w for w in _tokens(text) if w not in HESITATIONS]


def hesitations_in(text: str) -> list[str]:
    """The hesitation tokens of ``text`` (:data:`HESITATIONS`), lowercased, in order.

    Words are split as :func:`normalise_words` splits them, so ``"Um,"`` and
    ``"hmm..."`` count and ``"umbrella"`` does not.

    Examples
    --------
    >>> hesitations_in("Um, turn left, uh... Hmm, no, right.")
    ['um', 'uh', 'hmm']
    """
    return [w for w in _tokens(text) if w in HESITATIONS]


@functools.cache
def jiwer_transform() -> Any:
    """:func:`normalise_words` as a jiwer transform (a ``jiwer.Compose``), for jiwer's measures.

    Examples
    --------
    >>> import jiwer
    >>> t = jiwer_transform()
    >>> jiwer.wer("Um, turn LEFT.", "turn right", reference_transform=t, hypothesis_transform=t)
    0.5
    """
    import jiwer  # deferred: jiwer and rapidfuzz cost about 0.17 s at import

    class DniaWords(jiwer.AbstractTransform):  # type: ignore[misc]
        """dnia's normalisation of one string: its words joined by single spaces."""

        def process_string(self, s: str) -> str:
            return " ".join(normalise_words(s))

    return jiwer.Compose([DniaWords(), jiwer.ReduceToListOfListOfWords()])


def word_edits(reference: str, hypothesis: str) -> tuple[int, int]:
    """Word-level edits from ``reference`` to ``hypothesis``, after normalisation.

    Parameters
    ----------
    reference:
        The annotation's transcription.
    hypothesis:
        The transcript to score.

    Returns
    -------
    tuple of int
        ``(edits, reference_words)``: substitutions + deletions + insertions,
        and the number of normalised reference words (may be 0).  The clip's
        WER is ``edits / reference_words``.

    Examples
    --------
    >>> word_edits("Turn left at the lab.", "um turn right at lab")
    (2, 5)
    """
    ref, hyp = normalise_words(reference), normalise_words(hypothesis)
    if not ref or not hyp:  # jiwer 3 refuses an empty side; the distance is the other's length
        return len(ref) + len(hyp), len(ref)
    import jiwer  # deferred: jiwer and rapidfuzz cost about 0.17 s at import

    t = jiwer_transform()
    out = jiwer.process_words(reference, hypothesis, reference_transform=t, hypothesis_transform=t)
    return out.substitutions + out.deletions + out.insertions, len(ref)


def pooled_from_counts(counts: Iterable[tuple[int, int]]) -> float:
    """The corpus WER of per-clip ``(edits, reference_words)`` counts (:func:`word_edits`).

    Raises
    ------
    ValueError
        When the counts hold no reference word at all (the WER is undefined).

    Examples
    --------
    >>> pooled_from_counts([(1, 2), (0, 4)])
    0.16666666666666666
    """
    edits = words = 0
    for e, n in counts:
        edits += e
        words += n
    if words == 0:
        raise ValueError("pooled WER: the references hold no word (after normalisation)")
    return edits / words


def pooled_wer(pairs: Iterable[tuple[str, str]]) -> float:
    """The corpus WER of ``(reference, hypothesis)`` pairs: sum of edits / sum of reference words.

    Raises
    ------
    ValueError
        When the references hold no word at all (the WER is undefined).

    Examples
    --------
    >>> pooled_wer([("turn left", "turn right"), ("go straight ahead now", "go straight ahead now")])
    0.16666666666666666
    """
    return pooled_from_counts(word_edits(r, h) for r, h in pairs)
