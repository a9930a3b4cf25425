"""The destination named by a navigation instruction, for the prompts' goal sentence.

The paper's choice-selection prompt says "Your goal is to find the direction
to the Cafeteria" and its generation prompt "Task: Find the direction to Lab
B"; the release has no destination column, so it is read from the text.

The rule (:func:`destination`):

1. Look for these patterns, case-insensitively, anywhere in the text:

   * arrival: "(you) will/'ll/can/should/may see|find|reach|arrive at|get to NP",
     and "reach|arrive at|get to NP" alone;
   * location: "NP is|will be|should be|would be on your left/right/at the
     end/next to/opposite/in front/there" (NP starting with "the" or naming a
     lab: "Lab B", "lab A");
   * goal: "to get to|to find|to reach|the way to|direction(s) to NP" and
     "to/find your destination".

2. Keep the match that ends last in the text (a destination closes a route;
   landmarks passed on the way come earlier).  "When you see the washroom,
   turn right. You will see the lab is on your right." gives "the lab".
3. The noun phrase NP: a named place (a word and a single capital letter,
   "Lab B", or an ASR slip of it such as "left B"), else at most four words
   from the pattern on, cut at the first word that cannot be part of it
   ("is", "on", "and", "then", "at", "maybe", ...) or punctuation.  A
   leading determiner is kept in lower case ("the", "your"; "a"/"this"
   become "the"), so the goal sentence reads "find the direction to the
   cafeteria"; a bare name is kept bare ("Lab B").  Matches whose NP is a
   route feature or a person rather than a place ("the end", "a right
   turn", "the corner", "the hallway", "someone", ...) are skipped; "the
   destination" (the speaker's own words) counts as no name.
4. No match: the neutral fallback :data:`FALLBACK` ("the destination").

The text is returned as written (DNIA transcriptions carry ASR slips such as
"left B" for "Lab B"; they are kept, since the model reads the same text).
On the full release this rule finds a destination in most transcriptions
(``tests/eval/test_prompts.py`` measures it).
"""

from __future__ import annotations

import re

#: The neutral destination when none is found in the text.
FALLBACK = "the destination"

#: Words that end a destination noun phrase.
_STOP_WORDS = frozenset(
    [
        "is",
        "are",
        "was",
        "will",
        "would",
        "should",
        "be",
        "on",
        "in",
        "at",
        "to",
        "of",
        "and",
        "then",
        "when",
        "which",
        "that's",
        "thats",
        "where",
        "there",
        "here",
        "after",
        "before",
        "by",
        "from",
        "for",
        "with",
        "into",
        "onto",
        "if",
        "or",
        "but",
        "so",
        "you",
        "your's",
        "it",
        "it's",
        "its",
        "left",
        "right",
        "straight",
        "ahead",
        "again",
        "first",
        "second",
        "third",
        "next",
        "opposite",
        "near",
        "beside",
        "behind",
        "around",
        "down",
        "up",
        "through",
        "past",
        "until",
        "once",
        "as",
        "across",
        "maybe",
        "probably",
        "i",
        "think",
        "thank",
        "thanks",
        "yes",
        "okay",
        "ok",
        "just",
        "also",
    ]
)

#: Heads of noun phrases that are route features, not destinations.
_NOT_PLACES = frozenset(
    [
        "end",
        "turn",
        "left",
        "right",
        "corner",
        "intersection",
        "crossing",
        "hallway",
        "hall",
        "road",
        "way",
        "street",
        "block",
        "sign",
        "door",
        "stairs",
        "floor",
        "direction",
        "directions",
        "path",
        "corridor",
        "side",
        "straight",
        "middle",
        "first",
        "second",
        "third",
        "fourth",
        "fifth",
        "next",
        "last",
        "other",
        "one",
        "someone",
        "somebody",
        "anyone",
        "people",
        "person",
        "somewhere",
    ]
)

_DETERMINERS = ("the", "your", "a", "an", "this", "that")

_WORD = r"[A-Za-z0-9][\w'\u2019-]*"
_NP = rf"(?P<np>{_WORD}(?:\s+{_WORD}){{0,5}})"
#: A named place: a word and a single capital letter ("Lab B", and ASR slips such as "left B").
_NAMED = r"\b[A-Za-z]+\s*(?-i:[A-Z])\b"
_NAMED_RE = re.compile(r"^(?:the\s+)?[A-Za-z]+\s*[A-Z]$")

_PATTERNS: tuple[re.Pattern[str], ...] = (
    re.compile(
        r"\b(?:will|'ll|\u2019ll|can|could|should|may|might|would)\s+"
        r"(?:(?:be\s+able\s+to|then|just|finally|probably|definitely)\s+)?"
        r"(?:see|find|reach|arrive\s+at|get\s+to|get\s+into|come\s+to|be\s+at)\s+" + _NP,
        re.IGNORECASE,
    ),
    re.compile(r"\b(?:reach|arrive\s+at|get\s+to)\s+" + _NP, re.IGNORECASE),
    re.compile(
        r"\b(?:to\s+get\s+to|to\s+find|to\s+reach|the\s+way\s+to|directions?\s+to)\s+" + _NP,
        re.IGNORECASE,
    ),
    re.compile(
        r"(?P<np>\b(?:the|your)\s+"
        + _WORD
        + r"(?:\s+"
        + _WORD
        + r")?|"
        + _NAMED
        + r"|\bdestination)"
        r"\s+(?:is|will\s+be|should\s+be|would\s+be|must\s+be|may\s+be)\s+"
        r"(?:just\s+|right\s+|located\s+|going\s+to\s+be\s+)?"
        r"(?:on|at|in|next|opposite|in\s+front|there|right\s+there|across|beside|behind|near)\b",
        re.IGNORECASE,
    ),
    re.compile(
        r"\bto\s+(?P<np>the\s+" + _WORD + r"(?:\s+" + _WORD + r")?)\s*[.!]?\s*$", re.IGNORECASE
    ),
)

_DESTINATION_WORD = re.compile(r"\b(?:to|find|reach)\s+(?:your|the)\s+destination\b", re.IGNORECASE)


def _clean_np(raw: str) -> str | None:
    words = [w.strip(".,;:!?\"'") for w in raw.split()]
    # A named place first: "Lab B", "the lab B", and ASR slips such as "left B".
    for n in (3, 2):
        named = " ".join(words[:n])
        if len(words) >= n and _NAMED_RE.match(named):
            return re.sub(r"^the\b", "the", named, flags=re.IGNORECASE)
    words = raw.split()
    kept: list[str] = []
    for i, w in enumerate(words):
        bare = w.strip(".,;:!?\"'").lower()
        if not bare:
            break
        if i == 0 and bare in _DETERMINERS:
            kept.append(w.strip(".,;:!?\"'"))
            continue
        if bare in _STOP_WORDS:
            break
        kept.append(w.strip(".,;:!?\"'"))
        if w[-1:] in ".,;:!?":
            break
        if len([k for k in kept if k.lower() not in _DETERMINERS]) >= 4:
            break
    content = [k for k in kept if k.lower() not in _DETERMINERS]
    if not content:
        return None
    if content[-1].lower() in _NOT_PLACES or content[0].lower() in _NOT_PLACES:
        return None
    if kept[0].lower() in _DETERMINERS:
        kept[0] = "the" if kept[0].lower() in ("a", "an", "this", "that") else kept[0].lower()
    if [k.lower() for k in kept] == ["destination"]:
        return FALLBACK
    return " ".join(kept)


def destination_matches(text: str) -> list[tuple[int, str]]:
    """Every destination candidate of ``text`` as ``(end offset, noun phrase)``, in text order."""
    out: list[tuple[int, str]] = []
    for pattern in _PATTERNS:
        for m in pattern.finditer(text):
            np = _clean_np(m.group("np"))
            if np:
                out.append((m.end("np"), np))
    for m in _DESTINATION_WORD.finditer(text):
        out.append((m.end(), FALLBACK))
    return sorted(out)


def destination(text: str, fallback: str = FALLBACK) -> str:
    """The destination of an instruction (see the module docstring for the rule).

    Parameters
    ----------
    text:
        A transcription.
    fallback:
        What to return when the text names no destination.

    Returns
    -------
    str
        A noun phrase such as ``"the cafeteria"`` or ``"Lab B"``, or ``fallback``.
    """
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    found = destination_matches(text)
    return found[-1][1] if found else fallback
