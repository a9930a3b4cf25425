"""A lexicon of the textual uncertainty cues of spoken directions, with matching functions.

The paper (section "Semantic Uncertainty Quantification") names three kinds of
language uncertainty; this module lists the words and phrases of each, plus a
fourth list of discourse words that carry no uncertainty but are removed by
the rule-based paraphraser of the adversarial attack (:mod:`dnia.eval.attack`):

``hedge``
    Textual uncertainty: "maybe", "probably", "I think", "I guess", "not
    sure", ...  The modal verbs "should", "may", "might", "could" are hedges
    too (the paper's attack prompt removes "should"), but *weak* ones: in DNIA
    "should" occurs in 90 of the 285 LU transcriptions and in 55 of the 215 VU
    ones ("the cafeteria should be on your right"), so :func:`is_hedged`
    ignores weak hedges unless asked.
``filler``
    Hesitation signals: vocalised fillers ("uh", "um", "err", "hmm", ...),
    a trailing-off ellipsis ("take the... maybe"), stalling phrases ("let me
    think", "let's see"), and "like" used as a filler (directly before a
    comma: "it's like, go straight"; "looks like the lab" is not matched).
``repair``
    Speech-repair markers: "no" used as an interjection, "I mean", "sorry",
    "I'm sorry", "oh no", "actually", "wait", "or rather", "let's do it
    again".  "no" is a repair marker unless it is the determiner of a noun
    phrase: it is not matched after "there is", "there's", "is", "are",
    "have", "has", "with", "of" or "by", nor before "longer", "more", "need",
    "matter", "problem" or "way" ("there is no door" is not a repair).
``discourse``
    Discourse words with no uncertainty ("so", "well", "okay", "just",
    "yeah"), matched only as whole words.

Matching is case-insensitive, on whole words (a term never matches inside a
longer word: "umbrella" holds no "um"), with typographic apostrophes treated
as ``'``.  Overlapping matches are resolved longest first, then leftmost, so
"I'm not sure" is one hedge, not "not sure" plus nothing.

Measured on the full release (``annotation.csv``, 500 rows): "maybe" occurs
in 118 LU / 13 VU transcriptions, "probably" 59 / 1, "I think" 64 / 12,
"sorry" 19 / 0, "no" (as a repair) about 30 / 3.
"""

from __future__ import annotations

import re
from collections.abc import Iterable
from dataclasses import dataclass

from dnia.vocabulary import FILLERS as VOCAL_FILLERS

#: The kinds of marker, in the order the paper lists them (plus discourse words).
MARKER_KINDS: tuple[str, ...] = ("hedge", "filler", "repair", "discourse")

#: Textual uncertainty (strong hedges).
HEDGES: tuple[str, ...] = (
    "maybe",
    "probably",
    "possibly",
    "perhaps",
    "presumably",
    "likely",
    "i think",
    "i guess",
    "i believe",
    "i suppose",
    "i assume",
    "i'm not sure",
    "i am not sure",
    "not sure",
    "i'm not certain",
    "not certain",
    "not 100%",
    "not 100",
    "i don't know",
    "i do not know",
    "i don't remember",
    "if i remember correctly",
    "if i remember",
    "if i recall",
    "i'm pretty sure",
    "pretty sure",
    "kind of",
    "sort of",
    "seems",
    "it seems",
)

#: Modal verbs that hedge ("you should turn left"), weak evidence of uncertainty.
WEAK_HEDGES: tuple[str, ...] = ("should", "may", "might", "could")

#: Hesitation signals: the vocalised fillers of :data:`dnia.vocabulary.FILLERS` and stalling
#: phrases.  ``...`` and "like," are handled by dedicated patterns.
FILLERS: tuple[str, ...] = (
    *VOCAL_FILLERS,
    "you know",
    "let me think",
    "let me see",
    "let's see",
)

#: Speech-repair markers.  "no" is handled by a dedicated pattern (see the module doc).
REPAIRS: tuple[str, ...] = (
    "i mean",
    "i'm sorry",
    "i am sorry",
    "sorry",
    "oh no",
    "actually",
    "wait",
    "or rather",
    "rather",
    "scratch that",
    "let's do it again",
    "let me rephrase",
)

#: Discourse words (no uncertainty; removed by the rule-based paraphraser).
DISCOURSE: tuple[str, ...] = ("so", "well", "okay", "ok", "alright", "just", "yeah", "oh")

_NO_DETERMINER_BEFORE = ("there is", "there's", "is", "are", "have", "has", "with", "of", "by")
_NO_DETERMINER_AFTER = ("longer", "more", "need", "matter", "problem", "way")


@dataclass(frozen=True)
class Marker:
    """One matched uncertainty (or discourse) marker in a text.

    Attributes
    ----------
    kind:
        ``"hedge"``, ``"filler"``, ``"repair"`` or ``"discourse"``.
    term:
        The lexicon entry that matched, lower case (``"i think"``, ``"no"``,
        ``"..."``, ``"like,"``).
    start, end:
        Character offsets of the match in the text (``text[start:end]``).
    text:
        The matched text as written.
    weak:
        True for the weak hedges (modal verbs).
    """

    kind: str
    term: str
    start: int
    end: int
    text: str
    weak: bool = False


def _phrase_pattern(term: str) -> str:
    words = [re.escape(w).replace("'", "['\u2019]") for w in term.split()]
    body = r"\s+".join(words)
    # Whole words: no letter, digit or apostrophe on either side.  A term that
    # ends in a non-word character (e.g. "100%") needs no right boundary.
    right = r"(?![\w'\u2019])" if re.match(r"\w", term[-1]) else ""
    return r"(?<![\w'\u2019])" + body + right


def _compile(terms: Iterable[str]) -> re.Pattern[str]:
    ordered = sorted(set(terms), key=len, reverse=True)
    return re.compile("|".join(_phrase_pattern(t) for t in ordered), re.IGNORECASE)


_PATTERNS: dict[str, re.Pattern[str]] = {
    "hedge": _compile(HEDGES),
    "weak": _compile(WEAK_HEDGES),
    "filler": _compile(FILLERS),
    "repair": _compile(REPAIRS),
    "discourse": _compile(DISCOURSE),
}
_ELLIPSIS = re.compile(r"\.\.\.+|\u2026")
_LIKE_FILLER = re.compile(r"(?<![\w'\u2019])like(?=\s*,)", re.IGNORECASE)
_NO = re.compile(r"(?<![\w'\u2019])no(?![\w'\u2019])", re.IGNORECASE)
_NO_BEFORE = re.compile(
    r"(?:"
    + "|".join(re.escape(w).replace("'", "['\u2019]") for w in _NO_DETERMINER_BEFORE)
    + r")\s*$",
    re.IGNORECASE,
)
_NO_AFTER = re.compile(r"\s+(?:" + "|".join(_NO_DETERMINER_AFTER) + r")\b", re.IGNORECASE)


def _canonical(text: str) -> str:
    return " ".join(text.lower().replace("\u2019", "'").split())


def _no_markers(text: str) -> list[Marker]:
    out = []
    for m in _NO.finditer(text):
        before = text[max(0, m.start() - 12) : m.start()]
        # "there is no door": a determiner, unless punctuation separates it ("is, no,").
        if _NO_BEFORE.search(before) and not re.search(r"[,.;!?]\s*$", before):
            continue
        if _NO_AFTER.match(text, m.end()):
            continue
        out.append(Marker("repair", "no", m.start(), m.end(), m.group(0)))
    return out


def _all_candidates(text: str, kinds: Iterable[str]) -> list[Marker]:
    found: list[Marker] = []
    kinds = set(kinds)
    for kind in kinds:
        for m in _PATTERNS[kind].finditer(text):
            found.append(Marker(kind, _canonical(m.group(0)), m.start(), m.end(), m.group(0)))
    if "hedge" in kinds:
        for m in _PATTERNS["weak"].finditer(text):
            term = _canonical(m.group(0))
            found.append(Marker("hedge", term, m.start(), m.end(), m.group(0), weak=True))
    if "filler" in kinds:
        for m in _ELLIPSIS.finditer(text):
            found.append(Marker("filler", "...", m.start(), m.end(), m.group(0)))
        for m in _LIKE_FILLER.finditer(text):
            found.append(Marker("filler", "like,", m.start(), m.end(), m.group(0)))
    if "repair" in kinds:
        found.extend(_no_markers(text))
    return found


def find_markers(text: str, kinds: Iterable[str] | None = None) -> list[Marker]:
    """Every marker of the given kinds in ``text``, in text order, without overlaps.

    Parameters
    ----------
    text:
        A transcription (any case, any punctuation).
    kinds:
        A subset of :data:`MARKER_KINDS`; default all of them.

    Returns
    -------
    list of Marker
        Sorted by ``start``.  Where two candidates overlap the longer one is
        kept (then the one that starts first; then the kind listed first in
        :data:`MARKER_KINDS`), so "oh no" is one repair and "I'm sorry" one repair.

    Raises
    ------
    ValueError
        For a kind that is not in :data:`MARKER_KINDS`.
    """
    if not isinstance(text, str):
        raise TypeError(f"text must be a str, got {type(text).__name__}")
    kinds = tuple(MARKER_KINDS if kinds is None else kinds)
    unknown = [k for k in kinds if k not in MARKER_KINDS]
    if unknown:
        raise ValueError(f"unknown marker kind(s) {unknown}; expected some of {list(MARKER_KINDS)}")
    candidates = _all_candidates(text, kinds)
    candidates.sort(key=lambda m: (-(m.end - m.start), m.start, MARKER_KINDS.index(m.kind)))
    taken: list[Marker] = []
    for c in candidates:
        if all(c.end <= t.start or c.start >= t.end for t in taken):
            taken.append(c)
    return sorted(taken, key=lambda m: m.start)


def find_hedges(text: str, *, include_weak: bool = True) -> list[Marker]:
    """The hedges of ``text`` (textual uncertainty); weak modal hedges unless excluded."""
    return [m for m in find_markers(text, ("hedge",)) if include_weak or not m.weak]


def find_fillers(text: str) -> list[Marker]:
    """The hesitation signals of ``text`` ("uh", "um", "err", "...", "let me think", ...)."""
    return find_markers(text, ("filler",))


def find_repairs(text: str) -> list[Marker]:
    """The speech-repair markers of ``text`` ("no,", "I mean", "sorry", "actually", ...)."""
    return find_markers(text, ("repair",))


def uncertainty_markers(text: str, *, include_weak: bool = False) -> list[Marker]:
    """Hedges, fillers and repairs of ``text`` (no discourse words), in text order."""
    return [
        m for m in find_markers(text, ("hedge", "filler", "repair")) if include_weak or not m.weak
    ]


def is_hedged(text: str, *, include_weak: bool = False) -> bool:
    """True when ``text`` shows language uncertainty: a hedge, a filler or a repair.

    Weak hedges (the modal verbs "should", "may", "might", "could") count
    only with ``include_weak=True``: "the lab should be on your left" is
    common in DNIA's VU clips, whose text is meant to be certain.
    """
    return bool(uncertainty_markers(text, include_weak=include_weak))


def marker_counts(text: str, *, include_weak: bool = False) -> dict[str, int]:
    """Number of markers per kind (``hedge``, ``filler``, ``repair``, ``discourse``)."""
    counts = dict.fromkeys(MARKER_KINDS, 0)
    for m in find_markers(text):
        if m.weak and not include_weak:
            continue
        counts[m.kind] += 1
    return counts
