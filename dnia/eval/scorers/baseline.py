"""Baselines: scorers that need no language model (``baseline:NAME``).

They answer the question "how well does a trivial rule do?" and give the
runner and the report something to compare a model with.  Every baseline
returns, like a model, five natural-log probabilities (A..E) per item: the log
of a distribution over the letters.  A letter the rule gives no mass gets the
small floor probability :data:`FLOOR` (``1e-6``) instead of zero, so every
log-probability is finite (no ``-inf`` in the results, and rho stays strictly
positive for the confidence measure); the other letters share the rest.

Names
-----
``always-A`` .. ``always-E``
    Always the same letter.
``prior``
    The label prior of the labelled records it is given (``records=``): the
    relative frequency of each human label.  **It uses the labels** of the
    records it is given, so on the same clips it is not a fair competitor; it
    shows what knowing the label distribution alone buys.  Every item gets the
    same distribution, so its pick is the most frequent label.
``random``
    A uniformly random pick per item, seeded (``seed=``, default 0).  The pick
    depends only on the seed, the clip and the mode (a hash of the three), not
    on the order or batching of the items, so a resumed run draws the same.
``keyword``
    Reads the transcript: when it shows language uncertainty by the lexicon
    of :mod:`dnia.prompting.lexicon` (:func:`dnia.prompting.lexicon.is_hedged`: a strong
    hedge such as "maybe" or "I think", a filler such as "um", or a speech
    repair such as "sorry"; whole words, case-insensitive; the weak modal
    hedges "should", "may", "might", "could" do not count), the pick is the
    help-seeking option, else option A (the transcription without hedges,
    the paper's construction).  The help-seeking option is the
    first of B, C, D whose text asks someone (:data:`HELP_SEEKING`: "ask",
    "help", "guidance", "someone", "another person", ...), which is a partial
    plan plus asking; if none of them does, option E (always "Ask another
    person near you for direction" in the release).
"""

from __future__ import annotations

import hashlib
import math
import re
from collections import Counter
from collections.abc import Iterable, Sequence
from typing import Any

from dnia.errors import DniaError
from dnia.eval.scorers.base import Scorer
from dnia.prompting import lexicon
from dnia.prompting.item import PromptItem
from dnia.vocabulary import LETTERS

#: The probability a baseline gives a letter its rule does not pick.
FLOOR = 1e-6

#: Words and phrases that make an option help-seeking (whole words, case-insensitive).
HELP_SEEKING: tuple[str, ...] = (
    "ask",
    "asking",
    "help",
    "guidance",
    "assistance",
    "someone",
    "somebody",
    "another person",
    "other people",
    "other person",
    "further instruction",
    "further instructions",
    "further direction",
    "further directions",
)

NAMES: tuple[str, ...] = (
    *(f"always-{letter}" for letter in LETTERS),
    "prior",
    "random",
    "keyword",
)


def _phrase_pattern(phrases: Iterable[str]) -> re.Pattern[str]:
    """One case-insensitive regex matching any phrase as whole words."""
    alternatives = sorted({p.strip().lower() for p in phrases if p.strip()}, key=len, reverse=True)
    body = "|".join(r"\s+".join(re.escape(w) for w in p.split()) for p in alternatives)
    return re.compile(rf"(?<![\w'])(?:{body})(?![\w'])", re.IGNORECASE)


_HELP_RE = _phrase_pattern(HELP_SEEKING)


def log_distribution(probs: Sequence[float], floor: float = FLOOR) -> list[float]:
    """Natural logs of ``probs`` after raising every entry to ``floor`` and renormalising.

    Parameters
    ----------
    probs:
        Five non-negative weights (A..E), not all zero.
    floor:
        The smallest probability any letter gets, in ``(0, 0.2)``.

    Returns
    -------
    list of float
        Five finite log-probabilities whose exponentials sum to 1.
    """
    if len(probs) != len(LETTERS):
        raise ValueError(f"expected {len(LETTERS)} weights, got {len(probs)}")
    if not 0 < floor < 1 / len(LETTERS):
        raise ValueError(f"floor must be in (0, {1 / len(LETTERS)}), got {floor}")
    total = float(sum(probs))
    if total <= 0 or any(p < 0 for p in probs):
        raise ValueError(f"weights must be non-negative and not all zero, got {list(probs)}")
    p = [float(x) / total for x in probs]
    # Give every letter below the floor exactly the floor; scale the others to fill the rest.
    low = [x < floor for x in p]
    rest = 1.0 - floor * sum(low)
    high_total = sum(x for x, is_low in zip(p, low) if not is_low)
    out = [floor if is_low else x / high_total * rest for x, is_low in zip(p, low)]
    return [math.log(x) for x in out]


def one_hot(letter_index: int, floor: float = FLOOR) -> list[float]:
    """Log-probabilities of a distribution that puts ``1 - 4*floor`` on one letter."""
    weights = [0.0] * len(LETTERS)
    weights[letter_index] = 1.0
    return log_distribution(weights, floor)


def help_seeking_index(choices: Sequence[str]) -> int:
    """The index of the help-seeking option (see the module docstring): first of B-D that asks, else E."""
    for index in (1, 2, 3):
        if index < len(choices) and _HELP_RE.search(choices[index] or ""):
            return index
    return 4


class BaselineScorer(Scorer):
    """A rule that scores without a model; see the module docstring for the names.

    Parameters
    ----------
    name:
        One of :data:`NAMES`.
    seed:
        The seed of ``random`` (ignored by the others).
    records:
        Labelled records (:class:`dnia.sources.ClipRecord` or anything with a
        letter ``answer``); required by ``prior``, ignored by the others.
    floor:
        The probability of a letter the rule does not pick.
    """

    def __init__(
        self,
        name: str,
        *,
        seed: int = 0,
        records: Iterable[Any] | None = None,
        floor: float = FLOOR,
    ) -> None:
        if name not in NAMES:
            raise DniaError(
                f"unknown baseline {name!r}: expected one of {', '.join(NAMES)} (as baseline:NAME)"
            )
        if not isinstance(seed, int) or isinstance(seed, bool):
            raise DniaError(f"baseline:{name}: seed must be an integer, got {seed!r}")
        if not 0 < floor < 1 / len(LETTERS):
            raise DniaError(f"baseline:{name}: floor must be in (0, 0.2), got {floor!r}")
        self.name = name
        self.spec = f"baseline:{name}"
        self.scores_depend_on_item = name == "random"
        self.seed = seed
        self.floor = floor
        self._prior: list[int] | None = None
        self._lexicon_sha256 = ""
        if name == "prior":
            self._prior = self._label_counts(records)
        if name == "keyword":
            self._lexicon_sha256 = _lexicon_sha256()

    def _label_counts(self, records: Iterable[Any] | None) -> list[int]:
        if records is None:
            raise DniaError(
                "baseline:prior needs the labelled records of the run (records=...): "
                "it is the human label distribution of those records"
            )
        counts: Counter[str] = Counter()
        for record in records:
            answer = getattr(record, "answer", record)
            if answer not in LETTERS:
                raise DniaError(
                    f"baseline:prior: a record has answer {answer!r}, expected one of A-E"
                )
            counts[answer] += 1
        if not counts:
            raise DniaError("baseline:prior: no labelled records given, so there is no prior")
        return [counts[letter] for letter in LETTERS]

    def identity(self) -> dict[str, Any]:
        """Backend, baseline name and every parameter that changes its output."""
        ident: dict[str, Any] = {"backend": "baseline", "model": self.name, "floor": self.floor}
        if self.name == "random":
            ident["seed"] = self.seed
        if self.name == "prior":
            ident["prior_counts"] = dict(zip(LETTERS, self._prior or []))
            ident["uses_labels"] = True
        if self.name == "keyword":
            ident["lexicon_sha256"] = self._lexicon_sha256
        return ident

    def _random_index(self, item: PromptItem) -> int:
        key = f"{self.seed}\x1f{item.clip_id}\x1f{item.mode}".encode()
        return int.from_bytes(hashlib.sha256(key).digest()[:8], "big") % len(LETTERS)

    def _keyword_index(self, item: PromptItem) -> int:
        if not item.transcription:
            raise DniaError(
                f"baseline:keyword: item {item.clip_id} ({item.mode}) has no transcription to read"
            )
        if len(item.choices) != len(LETTERS):
            raise DniaError(
                f"baseline:keyword: item {item.clip_id} ({item.mode}) has "
                f"{len(item.choices)} choices, expected {len(LETTERS)}"
            )
        if lexicon.is_hedged(item.transcription):
            return help_seeking_index(item.choices)
        return 0

    def score(self, items: Sequence[PromptItem]) -> list[list[float]]:
        """Five log-probabilities (A..E) per item, in order (see the module docstring)."""
        if self.name.startswith("always-"):
            fixed = one_hot(LETTERS.index(self.name[-1]), self.floor)
            return [list(fixed) for _ in items]
        if self.name == "prior":
            prior = log_distribution([float(c) for c in self._prior or []], self.floor)
            return [list(prior) for _ in items]
        if self.name == "random":
            return [one_hot(self._random_index(item), self.floor) for item in items]
        return [one_hot(self._keyword_index(item), self.floor) for item in items]


def _lexicon_sha256() -> str:
    """A sha256 of the lexicon's word lists, so a changed lexicon changes the cache key."""
    lists = [getattr(lexicon, name, ()) for name in ("HEDGES", "WEAK_HEDGES", "FILLERS", "REPAIRS")]
    text = "\n\n".join("\n".join(sorted(words)) for words in lists)
    return hashlib.sha256(text.encode()).hexdigest()
