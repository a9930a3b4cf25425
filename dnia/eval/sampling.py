"""Scoring without log-probabilities: ``--scoring sample:K`` (:class:`SampleScoring`).

The paper's protocol (``--scoring logprobs``, the default) reads rho from the
next-token log-probabilities of A-E.  A model that does not give them
(OpenAI's gpt-4o audio models refuse ``logprobs``) is scored by asking it
``K`` times at a stated temperature and seed and counting its answers:

* each answer is read by the one strict parser
  (:func:`dnia.eval.answer_parser.parse_answer`) against the options as the
  prompt showed them; what it cannot read is *unparsed*, counted per row
  (``unparsed``) and per mode in the report, and left out of rho;
* rho is the answer counts with add-alpha smoothing,
  ``(count + alpha) / (parsed + 5 alpha)`` with ``alpha = 0.5``
  (:data:`ALPHA`: the Jeffreys prior of a multinomial; it keeps every
  option's rho above zero, so KL(rho || rho*) and the negative
  log-likelihood stay finite, and it pulls a small sample's counts towards
  uniform by half an answer per option, half as much as Laplace's 1);
* the pick is the most frequent answer, the earliest letter on a tie (the
  logprobs path's argmax breaks ties the same way: :func:`numpy.argmax`).

The row keeps ``logprobs`` as the natural log of that smoothed rho per letter
shown, so a rotated prompt's row maps back to the options, and
``--permute`` averages, exactly as for log-probabilities; ``sample_counts``
(per letter shown) and ``unparsed`` beside it.

**Seeds.**  Each item draws from its own seed, derived from the run's seed,
its prompt hash and its audio (:func:`item_seed`), so its answers do not
depend on which items share a scorer call, and an item with the same prompt
gets the same answers.

**The cache.**  The method, ``K``, the temperature, the seed, ``alpha`` and
how the backend answers (:meth:`Scorer.sampling`) are an input of every
sampled row (``scoring``, hashed only where present: rows of the default
``logprobs`` hash as before ``--scoring`` existed), so a re-run with the same
settings scores nothing and another seed or ``K`` scores again.
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dnia.errors import DniaError
from dnia.eval.answer_parser import parse_answer
from dnia.vocabulary import LETTERS

#: The add-alpha smoothing of the answer counts (the Jeffreys prior: module docstring).
ALPHA = 0.5

#: The temperature answers are sampled at unless told.
DEFAULT_TEMPERATURE = 1.0

#: The seed answers are sampled with unless told.
DEFAULT_SEED = 0

#: ``--scoring``'s forms.
SCORING_FORMS: tuple[str, ...] = ("logprobs", "sample:K")

#: ``--scoring``'s help text (eval, eval grid).
SCORING_HELP = (
    "How rho is read from the model.  logprobs: the next-token log-probabilities of A-E (the "
    "paper's protocol).  sample:K: for a model without log-probabilities, draw K answers per "
    "prompt at --sample-temperature with --sample-seed (hf:/hf-audio: one new token among the "
    "five letters; openai:/openai-audio: up to 8 tokens of free text), read each with one "
    "strict parser (a letter, 'A.', 'A:', 'A)', '(A)', 'Answer: A', the 'B: text' echo, or an "
    "option's text alone; anything else is unparsed and reported per mode), and take rho = "
    "the counts with add-0.5 smoothing (the Jeffreys prior: every option stays above zero, so "
    "KL stays finite), the pick = the most frequent answer (the earliest letter on a tie, as "
    "logprobs' argmax).  K, temperature and seed are part of each result's cache key."
)

#: The fields a sampled row has besides the inputs (the counts per letter shown, the unparsed).
SAMPLE_FIELDS: tuple[str, ...] = ("sample_counts", "unparsed")


@dataclass(frozen=True)
class SampleScoring:
    """``--scoring sample:K``: ``k`` answers per prompt at ``temperature`` from ``seed``."""

    k: int
    temperature: float = DEFAULT_TEMPERATURE
    seed: int = DEFAULT_SEED
    alpha: float = ALPHA

    def input(self, how: Mapping[str, Any]) -> dict[str, Any]:
        """The ``scoring`` input of a row: these settings and how the backend answers (``how``)."""
        return {
            "method": "sample",
            "k": self.k,
            "temperature": self.temperature,
            "seed": self.seed,
            "alpha": self.alpha,
            **dict(how),
        }


def parse_scoring(
    text: str,
    temperature: float | None = None,
    seed: int | None = None,
) -> SampleScoring | None:
    """``None`` for ``"logprobs"``, a :class:`SampleScoring` for ``"sample:K"``.

    Raises
    ------
    DniaError
        For another form, K below 1, a negative or non-finite temperature, a
        seed that is not an integer, or a temperature or seed given with
        ``logprobs`` (they would be ignored).
    """
    text = str(text).strip()
    if text == "logprobs":
        if temperature is not None or seed is not None:
            raise DniaError(
                "--sample-temperature and --sample-seed apply to --scoring sample:K only "
                "(logprobs reads the model's distribution, it draws nothing)"
            )
        return None
    head, sep, k_text = text.partition(":")
    if head != "sample" or not sep or not k_text.strip().isdigit() or int(k_text) < 1:
        raise DniaError(
            f"--scoring {text!r}: expected logprobs or sample:K with K a whole number >= 1 "
            "(e.g. sample:20)"
        )
    t = DEFAULT_TEMPERATURE if temperature is None else temperature
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not (math.isfinite(t) and t >= 0):
        raise DniaError(f"--sample-temperature must be a finite number >= 0, got {t!r}")
    s = DEFAULT_SEED if seed is None else seed
    if isinstance(s, bool) or not isinstance(s, int) or s < 0:
        raise DniaError(f"--sample-seed must be a whole number >= 0, got {s!r}")
    return SampleScoring(int(k_text), float(t), int(s))


def item_seed(seed: int, prompt_sha256: str, audio_sha256: str | None = None) -> int:
    """The seed an item's answers are drawn with (below 2**31, as every server takes)."""
    text = f"{seed}:{prompt_sha256}:{audio_sha256 or ''}"
    return int.from_bytes(hashlib.sha256(text.encode()).digest()[:4], "big") >> 1


def count_answers(answers: Sequence[str], choices: Sequence[str]) -> tuple[list[int], int]:
    """``(counts per letter shown, unparsed)`` of ``answers`` read against ``choices``."""
    counts = [0] * len(LETTERS)
    unparsed = 0
    for text in answers:
        k = parse_answer(text, choices)
        if k is None:
            unparsed += 1
        else:
            counts[k] += 1
    return counts, unparsed


def smoothed_logprobs(counts: Sequence[int], alpha: float = ALPHA) -> list[float]:
    """The natural logs of ``(count + alpha) / (total + 5 alpha)``, per letter."""
    total = sum(counts) + alpha * len(counts)
    return [math.log((c + alpha) / total) for c in counts]


def sample_scores(
    scorer: Any,
    items: Sequence[Any],
    seeds: Sequence[int],
    method: SampleScoring,
) -> tuple[list[list[float]], list[dict[str, Any]]]:
    """The smoothed log-rho (per letter shown) and the row fields (:data:`SAMPLE_FIELDS`) of
    ``items`` (:class:`dnia.prompting.item.PromptItem`), ``method.k`` answers each drawn by
    ``scorer.sample`` with ``seeds``.

    Raises
    ------
    DniaError
        When the scorer returns another number of items or of answers than asked.
    """
    answers = scorer.sample(items, method.k, method.temperature, seeds)
    spec = getattr(scorer, "spec", "") or type(scorer).__name__
    if len(answers) != len(items):
        raise DniaError(f"{spec}: returned answers for {len(answers)} of {len(items)} prompts")
    logprobs, fields = [], []
    for item, texts in zip(items, answers):
        if len(texts) != method.k:
            raise DniaError(
                f"{spec}: returned {len(texts)} answers for {item.clip_id} ({item.mode}), "
                f"expected {method.k}"
            )
        counts, unparsed = count_answers(texts, item.choices)
        logprobs.append(smoothed_logprobs(counts, method.alpha))
        fields.append({"sample_counts": counts, "unparsed": unparsed})
    return logprobs, fields
