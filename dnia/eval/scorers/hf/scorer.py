"""The ``hf:`` backend: a transformers causal LM scores A-E and generates text.

Scoring (:class:`HfScorer`)
---------------------------
For each prompt, the natural-log probabilities of the next tokens
``" A"`` .. ``" E"`` after the prompt: ``log_softmax`` over the whole
vocabulary of the logits at the prompt's last position, computed in float32
whatever the model's dtype.  This is exactly what lm-evaluation-harness
reports as the log-likelihood of the continuation ``" A"`` for a
``multiple_choice`` task with target delimiter ``" "``.

* The letter tokens carry their leading space (as the paper's ids do), so a
  prompt's trailing whitespace is dropped before it is tokenized; each of
  ``" A"`` .. ``" E"`` must be a single token of the tokenizer, else a
  :class:`DniaError` names the model and the letter's tokens.
* The prompt is tokenized as the tokenizer does by default (its own special
  tokens, a BOS where the tokenizer adds one), as lm-eval does.
* Speed: the items of a call are arranged in a prefix tree over their
  *token ids* (not their strings, so a merge across a boundary can never
  change a result), and each run of tokens several items share is computed
  once and its key/value cache reused by all of them: the system prompt by
  every item, a clip's transcription by all its modes, its cue block by its
  cue modes (:mod:`dnia.eval.scorers.hf.fast.tree_passes`).  The rest of each prompt
  is batched (right-padded, positions continuing after the shared run;
  sorted by length and packed into the batches of least cost: on a CPU,
  padding costs as much as real tokens and a pass about 25 tokens more), and
  logits are computed at the last real position of each item only, under
  ``torch.inference_mode``.  The cache of the first shared run (the system
  prompt) is kept between calls, so a runner scoring in chunks pays for it
  once.
* ``verify`` (default on): the first item a scorer sees is also scored by a
  plain full forward pass; if the fast path disagrees (by more than 1e-4 in
  float32, 0.5 in 16-bit types) the scorer logs a warning and scores every
  item by plain full passes from then on.  This guards models whose
  positions or cache do not follow the usual conventions.  The verdict is
  kept on disk per revision of the weights, dtype, device and versions of
  dnia, torch and transformers (:mod:`dnia.eval.scorers.hf.verify_cache`),
  so a later process scoring with the same model runs no verify pass.

Threads come from the environment (``OMP_NUM_THREADS``, torch's default)
unless ``threads=`` is given.

Loading (``from_pretrained``: the tokenizer and config at once, the weights on
the first prompt) is :mod:`dnia.eval.scorers.hf.loading`.

Generation is :mod:`dnia.eval.scorers.hf.generator` (the same loading, the same model).
"""

from __future__ import annotations

import inspect
import logging
from collections.abc import Sequence
from typing import Any

from dnia.errors import DniaError
from dnia.eval.scorers.base import Scorer
from dnia.eval.scorers.hf.deps import import_torch
from dnia.eval.scorers.hf.fast.tree_passes import TreePasses
from dnia.eval.scorers.hf.letter_sampling import LetterSampling
from dnia.eval.scorers.hf.loading import (
    LazyWeights,
    check_batch_size,
    context_length,
    pad_token_id,
)
from dnia.eval.scorers.hf.verify_cache import read_verdict, verdict_key, write_verdict
from dnia.prompting.item import PromptItem
from dnia.vocabulary import LETTERS

log = logging.getLogger(__name__)

#: How far the fast path may be from a plain full forward pass on the first item.
VERIFY_TOLERANCE = {"float32": 1e-4, "bfloat16": 0.5, "float16": 0.5}


def letter_token_ids(tokenizer: Any, model_name: str) -> list[int]:
    """The single token id of each of ``" A"`` .. ``" E"``.

    Raises
    ------
    DniaError
        Naming the model and the letter's tokens when one is not a single token.
    """
    ids = []
    for letter in LETTERS:
        toks = tokenizer.encode(" " + letter, add_special_tokens=False)
        if len(toks) != 1:
            pieces = tokenizer.convert_ids_to_tokens(toks)
            raise DniaError(
                f"hf:{model_name}: the letter {' ' + letter!r} is {len(toks)} tokens "
                f"{pieces} (ids {toks}) in this tokenizer, expected a single token: "
                f"A-E scoring reads one next-token probability per letter"
            )
        ids.append(int(toks[0]))
    if len(set(ids)) != len(ids):
        raise DniaError(f"hf:{model_name}: the letters A-E share token ids {ids}")
    return ids


class HfScorer(LetterSampling, TreePasses, LazyWeights, Scorer):
    """Next-token log-probabilities of ``" A"`` .. ``" E"`` from a causal LM (module docstring).

    Parameters
    ----------
    model, tokenizer:
        A transformers causal LM (in eval mode, on its device) and its tokenizer.
    name:
        The model's name for identity and messages (``smollm2``, a path).
    revision:
        What identifies the weights (:func:`dnia.eval.scorers.hf.models.resolve`).
    dtype:
        The model's dtype (``float32``, ``bfloat16``, ``float16``); default
        read from the model's weights.
    batch_size:
        The most items per forward pass.
    verify:
        Check the fast path against a plain forward pass on the first item.
    attn_implementation:
        The attention kernel the weights were loaded with, where one was
        asked for (it can move the scores in the last digits, so it is part
        of the identity).
    loader, config:
        Instead of ``model`` (``None``): a zero-argument function returning
        the model, called on the first prompt to score, and the model's
        config (for its context length); ``dtype`` is then required.
    """

    def __init__(
        self,
        model: Any,
        tokenizer: Any,
        *,
        name: str,
        revision: str = "",
        dtype: str | None = None,
        batch_size: int = 8,
        verify: bool = True,
        attn_implementation: str | None = None,
        loader: Any = None,
        config: Any = None,
    ) -> None:
        self.tokenizer = tokenizer
        self.name = name
        self.spec = f"hf:{name}"
        self.revision = revision
        self.attn_implementation = attn_implementation
        self.batch_size = check_batch_size(batch_size)
        self.letter_ids = letter_token_ids(tokenizer, name)
        self.verify = bool(verify)
        self._verified = not self.verify
        self._fast = True
        self._init_passes()
        self._pad_id = pad_token_id(tokenizer)
        self.max_tokens: int | None = context_length(config)
        self._init_weights(model, dtype, loader)

    def _bound(self, model: Any) -> None:
        self._keeps_logits = "logits_to_keep" in inspect.signature(model.forward).parameters
        self.max_tokens = context_length(getattr(model, "config", None))

    @classmethod
    def _opened_with(cls, config: Any, attn_implementation: str | None) -> dict[str, Any]:
        """The config (its context length) and the attention kernel, for :meth:`from_pretrained`."""
        return {"config": config, "attn_implementation": attn_implementation}

    def identity(self) -> dict[str, Any]:
        """Backend, model, revision of the weights, dtype, the letter token ids and the
        attention kernel where one was asked for."""
        ident: dict[str, Any] = {
            "backend": "hf",
            "model": self.name,
            "revision": self.revision,
            "dtype": self.dtype,
            "letter_token_ids": list(self.letter_ids),
        }
        if self.attn_implementation:
            ident["attn_implementation"] = self.attn_implementation
        return ident

    # -- tokenization -------------------------------------------------------------------------

    def encode(self, prompt: str) -> list[int]:
        """Token ids of a prompt as scored (trailing whitespace dropped, default special tokens)."""
        text = prompt.rstrip()
        if not text:
            raise DniaError(f"{self.spec}: cannot score an empty prompt")
        return [int(i) for i in self.tokenizer(text)["input_ids"]]

    # -- scoring ------------------------------------------------------------------------------

    def last_logits(self, prompts: Sequence[str], prefixes: Sequence[str] | None = None) -> Any:
        """Float32 next-token logits after each prompt, shape ``(len(prompts), vocab)``.

        ``prefixes`` is accepted for callers of earlier versions and not
        needed: the prefix tree finds every shared run of tokens itself.  The raw logits let a caller
        apply its own bias (the openai test server does).
        """
        torch = import_torch()
        encoded = [self.encode(p) for p in prompts]
        if encoded:
            self.load()
        self._check_lengths(encoded, [f"prompt {i}" for i in range(len(encoded))])
        if prefixes is not None and len(prefixes) != len(encoded):
            raise ValueError("prefixes must be one per prompt")
        out: list[Any] = [None] * len(encoded)
        with torch.inference_mode():
            for index, row in self._iter_logits(encoded):
                out[index] = row
        return torch.stack(out) if out else torch.empty((0, 0))

    def _iter_logits(self, encoded: list[list[int]]):
        """Yield ``(index, logits row)`` for every encoded prompt: the prefix tree, or plain
        passes where ``verify`` found the fast path off."""
        if not self._fast:
            for i, ids in enumerate(encoded):
                yield i, self._plain_logits(ids)
            return
        yield from self._tree_logits(encoded)

    def _check_lengths(self, encoded: Sequence[Sequence[int]], names: Sequence[str]) -> None:
        """A clear error for a prompt longer than the model's context."""
        if self.max_tokens is None:
            return
        for ids, name in zip(encoded, names):
            if len(ids) > self.max_tokens:
                raise DniaError(
                    f"{self.spec}: the prompt of {name} is {len(ids)} tokens, longer than "
                    f"the model's context of {self.max_tokens} tokens"
                )

    def _verify(self, first: list[list[int]]) -> None:
        """The verdict on the fast path: kept on disk for this model and software
        (:mod:`dnia.eval.scorers.hf.verify_cache`), else :meth:`_check_fast_path` (kept then)."""
        key = verdict_key(
            revision=self.revision,
            dtype=self.dtype,
            device=self.device.type,
            attn_implementation=self.attn_implementation,
            tolerance=VERIFY_TOLERANCE[self.dtype],
        )
        kept = read_verdict(key)
        if kept is not None:
            self._verified, self._fast = True, kept
            if not kept:
                log.warning(
                    "%s: prefix reuse and batching failed verify for this model before (a "
                    "kept verdict); scoring with plain passes (slower)",
                    self.spec,
                )
            return
        diff = self._check_fast_path(first)
        write_verdict(key, self._fast, diff)

    def _check_fast_path(self, first: list[list[int]]) -> float:
        """Compare the fast path with a plain pass on the first item (``verify``); the
        largest |d log-prob| of the letters.

        ``first`` holds the token ids of up to two items: two exercise both the
        shared prefix and the padding of a batch.
        """
        torch = import_torch()
        self._verified = True
        with torch.inference_mode():
            fast = dict(self._iter_logits(first))[0]
            plain = self._plain_logits(first[0])
        a = torch.log_softmax(fast, -1)[self.letter_ids]
        b = torch.log_softmax(plain, -1)[self.letter_ids]
        diff = float((a - b).abs().max())
        if not diff <= VERIFY_TOLERANCE[self.dtype]:
            log.warning(
                "%s: prefix reuse and batching moved log-probs by %.3g against a plain forward "
                "pass; scoring with plain passes (slower) from now on",
                self.spec,
                diff,
            )
            self._fast = False
        return diff

    def score(self, items: Sequence[PromptItem]) -> list[list[float]]:
        """Five natural-log probabilities (A..E) per item, in order."""
        torch = import_torch()
        if not items:
            return []
        encoded = [self.encode(item.prompt) for item in items]
        self.load()
        self._check_lengths(encoded, [f"{item.clip_id} ({item.mode})" for item in items])
        if not self._verified:
            self._verify(encoded[:2])
        letters = torch.tensor(self.letter_ids, device=self.device)
        out: list[list[float]] = [[]] * len(items)
        with torch.inference_mode():
            for index, row in self._iter_logits(encoded):
                lp = torch.log_softmax(row, -1)[letters]
                values = [float(x) for x in lp.cpu()]
                if not all(v == v and v != float("inf") for v in values):
                    raise DniaError(
                        f"{self.spec}: non-finite log-probabilities {values} for "
                        f"{items[index].clip_id} ({items[index].mode}); the model or dtype "
                        f"{self.dtype} overflowed"
                    )
                out[index] = values
        return out
