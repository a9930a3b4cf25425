"""The interfaces of scorers (A-E log-probabilities) and generators (free text).

A :class:`Scorer` turns prompts into the next-token log-probabilities of the
five letters ``" A"`` .. ``" E"``; rho is their normalised distribution and
the pick its argmax (the paper's section "Scoring Choices by Polling LLMs").
A :class:`Generator` writes text: the reasoning stage and the LLM paraphraser
of the adversarial attack use one.

Specs name a backend and a model: ``hf:PATH_OR_NAME``, ``openai:MODEL``,
``baseline:NAME``; :func:`dnia.eval.scorers.load_scorer` and
:func:`dnia.eval.scorers.load_generator` resolve them.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Mapping, Sequence
from typing import Any

from dnia.errors import DniaError
from dnia.prompting.item import PromptItem


class Scorer(ABC):
    """Scores prompts by the next-token log-probabilities of A..E.

    ``scores_depend_on_item`` is true for a scorer whose answer depends on the
    item's clip id and mode as well as on its prompt (``baseline:random``):
    the runner then never copies its scores from one item to another with the
    same prompt.

    ``hears_audio`` is true for a scorer that takes the clip's audio
    (:attr:`PromptItem.audio`): only such a scorer is given items of audio
    modes; it scores text modes' items (no audio) too.
    """

    spec: str = ""
    scores_depend_on_item: bool = False
    hears_audio: bool = False

    @abstractmethod
    def identity(self) -> dict[str, Any]:
        """What identifies the scorer's outputs for the cache: backend, model, revision, dtype."""

    @abstractmethod
    def score(self, items: Sequence[PromptItem]) -> list[list[float]]:
        """Five natural-log probabilities (A..E) per item, in order.

        Raises :class:`dnia.errors.DniaError` when the backend cannot give
        usable log-probabilities (never chance-level filler).
        """

    def sampling(self) -> dict[str, Any]:
        """How :meth:`sample` answers (``--scoring sample:K``), for the cache key of its rows."""
        raise DniaError(
            f"{self.spec or type(self).__name__}: this scorer cannot sample answers, so "
            "--scoring sample:K does not apply to it (hf:, hf-audio:, openai: and "
            "openai-audio: can); use --scoring logprobs"
        )

    def sample(
        self, items: Sequence[PromptItem], k: int, temperature: float, seeds: Sequence[int]
    ) -> list[list[str]]:
        """``k`` answers (texts) per item, drawn at ``temperature`` with the item's seed.

        For ``--scoring sample:K`` (:mod:`dnia.eval.sampling`); a scorer that
        cannot sample raises :class:`DniaError` naming itself.
        """
        self.sampling()  # raises for a scorer that cannot
        raise NotImplementedError

    def close(self) -> None:  # noqa: B027 - optional hook
        """Release resources (threads, sessions)."""


class Generator(ABC):
    """Generates text (reasoning, paraphrases) deterministically (temperature 0)."""

    spec: str = ""

    @abstractmethod
    def identity(self) -> dict[str, Any]:
        """Backend, model and settings, for the reasoning cache key."""

    @abstractmethod
    def generate(
        self, prompts: Sequence[str], *, system: str | None = None, max_new_tokens: int = 256
    ) -> list[str]:
        """One completion per prompt, greedy."""

    def json_decoder(self) -> dict[str, Any]:
        """What constrains :meth:`generate_json`'s answers (library and settings), for cache keys."""
        return {"json_decoder": None}

    def generate_json(
        self,
        prompts: Sequence[str],
        *,
        system: str | None = None,
        schema: Mapping[str, Any],
        max_new_tokens: int = 512,
        temperature: float = 0.0,
        seed: int = 0,
    ) -> list[str]:
        """One completion per prompt, constrained to the JSON ``schema``.

        Greedy at ``temperature`` 0, else sampled at that temperature with
        ``seed``.  A generator without constrained decoding raises
        :class:`DniaError` naming itself.
        """
        raise DniaError(
            f"{self.spec or type(self).__name__}: this generator cannot constrain its answer "
            f"to a JSON schema; use an hf: or openai: generator"
        )


#: The schema's name where a server asks for one (OpenAI's ``json_schema.name``).
SCHEMA_NAME = "dnia_next_steps"


def check_decoding(temperature: float, seed: int) -> None:
    """Raise :class:`DniaError` for a negative temperature or a seed that is not an int."""
    if not isinstance(temperature, (int, float)) or isinstance(temperature, bool):
        raise DniaError(f"temperature must be a number, got {temperature!r}")
    if not temperature >= 0:
        raise DniaError(f"temperature must be 0 (greedy) or positive, got {temperature!r}")
    if not isinstance(seed, int) or isinstance(seed, bool):
        raise DniaError(f"seed must be an integer, got {seed!r}")
