"""Cut a transcription into sub-instructions, as the paper's cue blocks do.

The paper ("Beyond Text", appendix "Example Prompts and LLM Outputs" and
"Adversarial Attack Example") shows the exact cuts of three transcripts; the
rule below reproduces all three, piece for piece:

1. The text is cut on whitespace into words (the release words of
   :func:`dnia.align.base.release_words`), so every piece is a run of whole
   words and the word alignment maps onto pieces exactly.
2. A piece ends after a word that ends in a clause mark: ``,`` ``.`` ``;``
   ``:`` ``!`` ``?`` (closing quotes or brackets after the mark are allowed:
   ``left.")`` ends a piece).
3. A new piece starts before a coordinating conjunction: ``and``, ``or``,
   ``but`` (any case, punctuation ignored), unless the word already starts a
   piece.  The paper's pieces start with "and", "And" and, in its duration
   example, "or the second right".
4. A piece made only of conjunctions, fillers and discourse markers
   (:data:`FILLER_WORDS`: "and", "err", "um", "so", "well", ...) is not a
   sub-instruction of its own: it joins the piece after it (the last piece
   of a text joins the one before).  The paper's in-context example keeps
   "and err, take the second left" as one piece.

Joining the pieces with single spaces gives back the text with its
whitespace normalised (``" ".join(text.split())``).
"""

from __future__ import annotations

#: Words before which a new sub-instruction starts (compared lowercased, punctuation stripped).
CONJUNCTIONS: frozenset[str] = frozenset({"and", "or", "but"})

#: Words that cannot make a sub-instruction on their own (rule 4).
FILLER_WORDS: frozenset[str] = CONJUNCTIONS | frozenset(
    {
        "ah",
        "eh",
        "er",
        "erm",
        "err",
        "hm",
        "hmm",
        "mm",
        "uh",
        "uhm",
        "um",
        "umm",
        "oh",
        "ok",
        "okay",
        "so",
        "then",
        "well",
        "yeah",
    }
)

#: Marks after which a sub-instruction ends.
CLAUSE_MARKS = ",.;:!?"

_CLOSERS = "\"')]}»”’"
_STRIP = "\"'()[]{}«»“”‘’,.;:!?-–—…"


def _bare(word: str) -> str:
    return word.strip(_STRIP).lower()


def _ends_clause(word: str) -> bool:
    core = word.rstrip(_CLOSERS)
    return bool(core) and core[-1] in CLAUSE_MARKS


def sub_instruction_spans(text: str) -> list[tuple[int, int]]:
    """Word index ranges ``[start, stop)`` of the sub-instructions of ``text``.

    Parameters
    ----------
    text:
        A transcription.

    Returns
    -------
    list of (int, int)
        One ``(first_word, last_word + 1)`` pair per sub-instruction, indexing
        the whitespace tokens of ``text``; consecutive and covering every word.
        Empty for a text without words.
    """
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, not {type(text).__name__}")
    words = text.split()
    spans: list[tuple[int, int]] = []
    start = 0
    for i, word in enumerate(words):
        if i > start and _bare(word) in CONJUNCTIONS:
            spans.append((start, i))
            start = i
        if _ends_clause(word):
            spans.append((start, i + 1))
            start = i + 1
    if start < len(words):
        spans.append((start, len(words)))
    return _merge_fillers(words, spans)


def _merge_fillers(words: list[str], spans: list[tuple[int, int]]) -> list[tuple[int, int]]:
    def is_filler(span: tuple[int, int]) -> bool:
        return all(_bare(w) in FILLER_WORDS or not _bare(w) for w in words[span[0] : span[1]])

    merged: list[tuple[int, int]] = []
    pending: int | None = None  # start of filler pieces waiting for the next piece
    for span in spans:
        if is_filler(span):
            if pending is None:
                pending = span[0]
            continue
        merged.append((pending if pending is not None else span[0], span[1]))
        pending = None
    if pending is not None:
        if merged:
            merged[-1] = (merged[-1][0], len(words))
        else:  # nothing but fillers: one piece
            merged.append((pending, len(words)))
    return merged


def split_sub_instructions(text: str) -> list[str]:
    """The sub-instructions of ``text`` (see the module docstring for the rule).

    Examples
    --------
    >>> split_sub_instructions("Go straight, and err, take the second left")
    ['Go straight,', 'and err, take the second left']
    >>> split_sub_instructions("turn left or the second right")
    ['turn left', 'or the second right']
    """
    words = text.split() if isinstance(text, str) else None
    if words is None:
        raise TypeError(f"text must be a str, not {type(text).__name__}")
    return [" ".join(words[a:b]) for a, b in sub_instruction_spans(text)]
