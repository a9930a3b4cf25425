"""``--scoring sample:K`` for ``hf:`` and ``hf-audio:``: one new token among the five letters.

:class:`LetterSampling` draws each answer as one new token after the prompt,
restricted to the five letter tokens ``" A"`` .. ``" E"`` (every other token's
logit set to minus infinity, as a ``transformers`` logits processor that
allows only those ids does), at the temperature asked: the restricted
distribution is ``softmax(logprobs / temperature)`` over the five letters'
log-probabilities the scorer computes anyway, so the prompt's tokens are
computed once (the prefix tree) whatever ``K``.  ``K`` tokens are drawn
with replacement by :func:`torch.multinomial` from a :class:`torch.Generator`
seeded with the item's seed; temperature 0 is greedy (``K`` times the
argmax).  Each token is decoded to its text (``" A"``) and read by the
strict parser like any answer.

What this measures is exactly the logprobs path's rho, seen through ``K``
draws: ``tests/eval/test_sample_scoring.py`` checks the counts against that
distribution with a goodness-of-fit test.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from dnia.eval.scorers.hf.deps import import_torch
from dnia.prompting.item import PromptItem


class LetterSampling:
    """The ``sample``/``sampling`` methods of a scorer with ``letter_ids``, ``tokenizer``, ``score``."""

    letter_ids: Sequence[int]
    tokenizer: Any
    score: Any  # the scorer's: five log-probabilities (A..E) per item

    def sampling(self) -> dict[str, Any]:
        """How the answers are drawn: one new token among the five letters."""
        return {"answers": "one new token among the five letter tokens", "max_new_tokens": 1}

    def sample(
        self, items: Sequence[PromptItem], k: int, temperature: float, seeds: Sequence[int]
    ) -> list[list[str]]:
        """``k`` one-token answers per item (texts such as ``" A"``), item ``i`` drawn with ``seeds[i]``."""
        torch = import_torch()
        texts = [self.tokenizer.decode([int(i)]) for i in self.letter_ids]
        out: list[list[str]] = []
        for lp, seed in zip(self.score(items), seeds):
            logp = torch.tensor(lp, dtype=torch.float64)
            if temperature == 0:
                drawn = [int(torch.argmax(logp))] * k
            else:
                probs = torch.softmax(logp / temperature, -1)
                gen = torch.Generator().manual_seed(int(seed))
                drawn = torch.multinomial(probs, k, replacement=True, generator=gen).tolist()
            out.append([texts[j] for j in drawn])
        return out
