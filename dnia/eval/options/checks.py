"""Stage 1's answer read and checked: a reasoning and five next-step options.

:func:`parse_answer` reads the JSON of :func:`dnia.eval.options.schema.options_schema`
(``{"Reasoning": ..., "Answer": {"A": ..., ..., "E": ...}}``) from a
generator's answer; :func:`check_options` applies the mechanical checks the
paper's system prompt states and the release's options all pass:

* five options A..E, each a non-empty string (whitespace collapsed);
* the five distinct (compared case-insensitively, whitespace collapsed,
  final ``.``, ``!``, ``;`` or ``,`` ignored);
* E exactly :data:`dnia.sources.FALLBACK_OPTION`, "Ask another person near
  you for direction".  One final period is removed before the comparison
  (and from the stored E): the paper's system prompt itself quotes E with
  one ('must be "Ask another person near you for direction."') while the
  release writes it without, so a generator that copies the prompt is not
  failed for it.  Case and every other character must match.

What the paper asks but a program cannot decide is a warning, stored with
the options and never enforced (:func:`option_warnings`): A sharing few of
its words with the transcription (A should paraphrase the instruction), an
option A-D that is the fallback again, options copied from the prompt's
in-context example, a field cut at the schema's ``maxLength``, an empty
reasoning.

A caller may add stricter checks (``extra_checks``): functions of the
:class:`OptionSet` returning a reason to refuse it, or ``None``.
"""

from __future__ import annotations

import json
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from dnia.eval.reasoning import EXAMPLE_NO_CUE
from dnia.ingest.recordings import format_choices
from dnia.sources import FALLBACK_OPTION, is_fallback_option
from dnia.vocabulary import LETTERS

#: Below this share of A's words found in the transcription, A gets a warning.
MIN_A_OVERLAP = 0.5

#: Words left out of the overlap of A with the transcription (function words, hesitations).
_STOP_TEXT = (
    "a an the and or but to of at on in into by for from with then there here it is are be "
    "you your i me my we um uh umm uhh uhm hmm hm mm er erm ah eh like so just maybe think"
)
_STOP_WORDS = frozenset(_STOP_TEXT.split())

_WORD_RE = re.compile(r"[a-z0-9']+")

#: Options A-D of the prompt's in-context example (the "toilet" request).
EXAMPLE_OPTIONS: tuple[str, ...] = tuple(re.findall(r'"[A-D]": "([^"]*)"', EXAMPLE_NO_CUE))


@dataclass(frozen=True)
class OptionSet:
    """A parsed answer: the reasoning and the five options A..E (whitespace collapsed)."""

    reasoning: str
    choices: tuple[str, ...]


class AnswerRejected(ValueError):
    """An answer that is not the schema's JSON, or fails a mechanical check; ``str`` says why."""


#: A stricter check: the reason to refuse a set, or ``None`` to accept it.
ExtraCheck = Callable[[OptionSet], "str | None"]


def _collapse(text: str) -> str:
    return " ".join(text.split())


def _first_object(text: str) -> object:
    """The JSON value starting at the answer's first ``{`` (text around it is ignored)."""
    start = text.find("{")
    if start < 0:
        raise AnswerRejected("not JSON: no '{' in the answer")
    try:
        value, _ = json.JSONDecoder().raw_decode(text, start)
    except ValueError as exc:
        raise AnswerRejected(f"not valid JSON ({exc.msg} at character {exc.pos})") from None
    return value


def parse_answer(text: str) -> OptionSet:
    """The reasoning and the five options of a generator's JSON answer.

    Raises
    ------
    AnswerRejected
        When the answer has no JSON object, or it lacks a string
        ``Reasoning``, an ``Answer`` object, or a string for each of A..E.
    """
    obj = _first_object(text)
    if not isinstance(obj, dict):
        raise AnswerRejected(f"the JSON is a {type(obj).__name__}, expected an object")
    reasoning = obj.get("Reasoning")
    if not isinstance(reasoning, str):
        raise AnswerRejected('the JSON has no "Reasoning" string')
    answer = obj.get("Answer")
    if not isinstance(answer, dict):
        raise AnswerRejected('the JSON has no "Answer" object')
    missing = [x for x in LETTERS if not isinstance(answer.get(x), str)]
    if missing:
        raise AnswerRejected(f'"Answer" has no string for {", ".join(missing)}')
    return OptionSet(_collapse(reasoning), tuple(_collapse(answer[x]) for x in LETTERS))


def normalise_fallback(option: str) -> str:
    """E with one final period (and surrounding whitespace) removed; see the module docstring."""
    text = _collapse(option)
    return text[:-1].rstrip() if text.endswith(".") else text


def _distinct_key(option: str) -> str:
    return _collapse(option).casefold().rstrip(".!;,").rstrip()


def check_options(options: OptionSet, extra_checks: Sequence[ExtraCheck] = ()) -> OptionSet:
    """The set as stored (E normalised) if it passes the mechanical checks.

    Raises
    ------
    AnswerRejected
        Naming the first check the set fails: an empty option, two equal
        options (by letter), E not the fallback, or an ``extra_checks`` reason.
    """
    choices = options.choices
    if len(choices) != len(LETTERS):
        raise AnswerRejected(f"expected five options A-E, got {len(choices)}")
    empty = [x for x, c in zip(LETTERS, choices) if not c]
    if empty:
        raise AnswerRejected(f"option {', '.join(empty)} is empty")
    seen: dict[str, str] = {}
    for letter, c in zip(LETTERS, choices):
        key = _distinct_key(c)
        if key in seen:
            raise AnswerRejected(f"options {seen[key]} and {letter} are the same ({c!r})")
        seen[key] = letter
    e = normalise_fallback(choices[-1])
    if e != FALLBACK_OPTION:
        raise AnswerRejected(f"option E is {choices[-1]!r}, expected {FALLBACK_OPTION!r}")
    checked = OptionSet(options.reasoning, (*choices[:-1], e))
    for check in extra_checks:
        reason = check(checked)
        if reason:
            raise AnswerRejected(reason)
    return checked


def _words(text: str) -> list[str]:
    return [w for w in _WORD_RE.findall(text.lower()) if w not in _STOP_WORDS]


def a_overlap(option_a: str, transcription: str) -> float:
    """The share of A's words (function words and hesitations left out) in the transcription."""
    words = _words(option_a)
    if not words:
        return 0.0
    heard = set(_words(transcription))
    return sum(w in heard for w in words) / len(words)


def option_warnings(
    options: OptionSet, transcription: str, *, max_chars: tuple[int, int] | None = None
) -> list[str]:
    """What the paper asks and the checks do not enforce, one sentence each.

    Parameters
    ----------
    options:
        A set that passed :func:`check_options`.
    transcription:
        The clip's transcription (what A should paraphrase).
    max_chars:
        ``(reasoning, option)`` ``maxLength`` of the schema, in characters:
        a field that long was probably cut by the decoder.
    """
    out: list[str] = []
    overlap = a_overlap(options.choices[0], transcription)
    if overlap < MIN_A_OVERLAP:
        out.append(
            f"A shares {overlap:.0%} of its words with the transcription (under "
            f"{MIN_A_OVERLAP:.0%}): it may not paraphrase the instruction"
        )
    for letter, c in zip(LETTERS[:-1], options.choices[:-1]):
        if is_fallback_option(c):
            out.append(f"{letter} is the fallback option again")
    copied = [x for x, c in zip(LETTERS, options.choices) if c in EXAMPLE_OPTIONS]
    if copied:
        out.append(f"{', '.join(copied)} copy the prompt's in-context example (the toilet request)")
    if not options.reasoning:
        out.append("the reasoning is empty")
    if max_chars is not None:
        r_max, o_max = max_chars
        if len(options.reasoning) >= r_max:
            out.append(f"the reasoning reached the schema's {r_max} characters: probably cut")
        for letter, c in zip(LETTERS, options.choices):
            if len(c) >= o_max:
                out.append(f"{letter} reached the schema's {o_max} characters: probably cut")
    return out


def check_answer(output: str, extra_checks: Sequence[ExtraCheck] = ()) -> OptionSet:
    """A generator's answer parsed and put through the mechanical checks.

    Beside :func:`dnia.eval.options.checks.check_options`, each option must
    read back from an annotation's ``choices`` field unchanged
    (:func:`dnia.ingest.recordings.format_choices`).

    Raises
    ------
    AnswerRejected
        Saying why the answer is refused.
    """
    checked = check_options(parse_answer(output), extra_checks)
    try:
        format_choices(checked.choices)
    except ValueError as exc:
        raise AnswerRejected(f"an option would not read back from a choices field: {exc}") from None
    return checked
