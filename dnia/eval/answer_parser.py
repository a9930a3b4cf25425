"""The one strict parser of a sampled answer (``--scoring sample:K``): which option it names.

A model scored without log-probabilities answers in text; :func:`parse_answer`
reads the option it names, or ``None`` (unparsed).  Only the answer's first
non-empty line is read (a model that goes on after its answer, as a free
generation of a few tokens does, is judged by the answer line); within it,
surrounding whitespace is ignored and nothing else is forgiven.  Accepted:

* a letter A-E (upper case) alone: ``A``, ``A.``, ``A:``, ``A)``, ``(A)``;
* the same after ``Answer:`` (any case): ``Answer: A``, ``answer: (B)``;
* the echo the prompt's own layout invites (``B: text``, also ``B. text``,
  ``B) text``, ``(B) text``, with or without ``Answer:``): the text must be
  the option's text or the start of it, whole words (an echo cut short by
  the token cap), after normalisation;
* an option's text alone, equal to exactly one option's text after
  normalisation.

Normalisation: lower case, every run of characters that are not letters or
digits becomes one space, and the ends are stripped ("Turn right, then
left." equals "turn right then left").

A letter and an echoed text that disagree (``B: <a text that is not the start
of option B's>``), a lower-case letter alone, two letters, a sentence about
an option, and anything else: unparsed.  No guessing: a parser that read
"I'd go with A" as A would also read "A is wrong" as A.

Standard library only.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

from dnia.vocabulary import LETTERS

_LETTER = "[" + "".join(LETTERS) + "]"
#: The answer prefix the prompt's ``Answer:`` line invites a model to repeat.
_ANSWER = r"(?:answer\s*:\s*)?"
#: A letter alone: ``A``, ``A.``, ``A:``, ``A)``, ``(A)``.
_ALONE = re.compile(rf"(?i:{_ANSWER})(?:\(({_LETTER})\)|({_LETTER})[.:)]?)")
#: A letter and an echo: ``B: text``, ``B. text``, ``B) text``, ``(B) text``.
_ECHO = re.compile(rf"(?i:{_ANSWER})(?:\(({_LETTER})\)|({_LETTER})[.:)])\s+(.+)", re.DOTALL)
_NOT_WORD = re.compile(r"[^0-9a-z]+")


def normalise(text: str) -> str:
    """``text`` in lower case, each run of non-alphanumeric characters one space, ends stripped."""
    return _NOT_WORD.sub(" ", text.lower()).strip()


def _first_line(text: str) -> str:
    for line in text.splitlines():
        if line.strip():
            return line.strip()
    return ""


def _is_word_prefix(head: str, whole: str) -> bool:
    """Whether normalised ``head`` is ``whole`` or its start, cut between words."""
    return bool(head) and (whole == head or whole.startswith(head + " "))


def parse_answer(text: str, choices: Sequence[str]) -> int | None:
    """The option (0 = A) that the answer ``text`` names, or ``None`` when unparsed.

    Parameters
    ----------
    text:
        The model's answer, as generated.
    choices:
        The five option texts in the order the prompt showed them (a rotated
        prompt's choices as shown), so a letter and an echo are read against
        what the model saw.
    """
    line = _first_line(text)
    if not line:
        return None
    m = _ALONE.fullmatch(line)
    if m:
        return LETTERS.index(m.group(1) or m.group(2))
    m = _ECHO.fullmatch(line)
    if m:
        k = LETTERS.index(m.group(1) or m.group(2))
        echo = normalise(m.group(3))
        if k < len(choices) and _is_word_prefix(echo, normalise(choices[k])):
            return k
        return None  # the letter and the text disagree, or the text is no option's
    said = normalise(line)
    same = [i for i, c in enumerate(choices) if said and normalise(c) == said]
    return same[0] if len(same) == 1 else None
