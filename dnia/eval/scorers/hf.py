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
  cue modes (:mod:`dnia.eval.scorers.tree_passes`).  The rest of each prompt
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
  positions or cache do not follow the usual conventions.

Threads come from the environment (``OMP_NUM_THREADS``, torch's default)
unless ``threads=`` is given.

Loading (``from_pretrained``: the tokenizer and config at once, the weights on
the first prompt) is :mod:`dnia.eval.scorers.hf_loading`.

Generation (:class:`HfGenerator`)
---------------------------------
Greedy decoding (temperature 0); ``generate_json`` constrains the text to a
JSON schema (:mod:`dnia.eval.json_decoding`), greedy or sampled with a seed.
Where the tokenizer has a chat template the prompt is the user message (and
``system`` the system message) of that template with the generation prompt
added; otherwise the text is ``system``, a blank line, and the prompt.
Batches are left-padded, the prompts of a call batched longest first (so a
batch pads little) and the answers returned in the callers' order.  The
tokens every prompt of a call shares (the reasoning prompts' system prompt
and in-context example) are computed once and their cache kept for the next
call; the rest of each prompt follows them, and the cache grows into room
reserved for the batch (:mod:`dnia.eval.scorers.reserved_cache`) instead of
being copied at every new token.  Greedy answers are generated in rounds of
32 tokens, and an answer that ended leaves the batch between rounds (the
others go on from their cache), so a short answer does not keep its row
computing padding until the longest one ends.  A model with grouped-query
attention runs its attention without copying keys and values per query head
(:mod:`dnia.eval.scorers.grouped_attention`).  None of this changes an
answer: they equal plain ``generate()`` one prompt at a time (tested).

The module is over 500 lines because the scorer (its prefix cache and
batching) and the generator (its chat template) work on the same loaded model
side by side; loading a model is in :mod:`dnia.eval.scorers.hf_loading`.
"""

from __future__ import annotations

import hashlib
import inspect
import logging
from collections.abc import Mapping, Sequence
from typing import Any

from dnia.errors import DniaError
from dnia.eval.json_decoding import (
    DECODER_REVISION,
    ENFORCER_PACKAGE,
    MAX_CONSECUTIVE_WHITESPACES,
    JsonConstraint,
    check_decoding,
    enforcer_version,
)
from dnia.eval.scorers.base import Generator, Scorer
from dnia.eval.scorers.hf_loading import (
    LazyWeights,
    check_batch_size,
    context_length,
    import_torch,
    pad_token_id,
)
from dnia.eval.scorers.prefix_tree import common_prefix
from dnia.eval.scorers.reserved_cache import reserved_cache
from dnia.eval.scorers.tree_passes import TreePasses, legacy_cache
from dnia.prompting.item import PromptItem
from dnia.vocabulary import LETTERS

log = logging.getLogger(__name__)

#: Shared tokens below which a generator's batch is not split at a cached prefix.
MIN_SHARED_PREFIX = 16

#: New tokens per ``generate`` round of the generator; answers that ended leave the batch
#: between rounds.
ROUND_TOKENS = 32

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


class HfScorer(TreePasses, LazyWeights, Scorer):
    """Next-token log-probabilities of ``" A"`` .. ``" E"`` from a causal LM (module docstring).

    Parameters
    ----------
    model, tokenizer:
        A transformers causal LM (in eval mode, on its device) and its tokenizer.
    name:
        The model's name for identity and messages (``smollm2``, a path).
    revision:
        What identifies the weights (:func:`dnia.eval.models.resolve`).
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

    def _check_fast_path(self, first: list[list[int]]) -> None:
        """Compare the fast path with a plain pass on the first item (``verify``).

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

    def score(self, items: Sequence[PromptItem]) -> list[list[float]]:
        """Five natural-log probabilities (A..E) per item, in order."""
        torch = import_torch()
        if not items:
            return []
        encoded = [self.encode(item.prompt) for item in items]
        self.load()
        self._check_lengths(encoded, [f"{item.clip_id} ({item.mode})" for item in items])
        if not self._verified:
            self._check_fast_path(encoded[:2])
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


class HfGenerator(LazyWeights, Generator):
    """Greedy text generation from a causal LM (module docstring).

    Parameters
    ----------
    model, tokenizer:
        A transformers causal LM and its tokenizer.
    name, revision, dtype:
        As for :class:`HfScorer`.
    batch_size:
        Prompts per ``generate`` call (left-padded); default 8, as the
        scorer's (SmolLM2: 46 kB of cache per token and prompt, so 8
        reasoning prompts of 1,300 tokens hold about 480 MB).
    loader:
        Instead of ``model`` (``None``): a zero-argument function returning
        the model, called on the first prompt to generate for; ``dtype`` is
        then required.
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
        loader: Any = None,
    ) -> None:
        self.tokenizer = tokenizer
        self.name = name
        self.spec = f"hf:{name}"
        self.revision = revision
        self.batch_size = check_batch_size(batch_size)
        self._json: JsonConstraint | None = None
        self._gen_prefix: tuple[tuple[int, ...], Any] | None = None
        self._init_weights(model, dtype, loader)

    @property
    def chat_template(self) -> str | None:
        return getattr(self.tokenizer, "chat_template", None) or None

    def identity(self) -> dict[str, Any]:
        """Backend, model, revision, dtype, decoding and the chat template's hash."""
        template = self.chat_template
        return {
            "backend": "hf",
            "model": self.name,
            "revision": self.revision,
            "dtype": self.dtype,
            "decoding": "greedy",
            "chat_template_sha256": hashlib.sha256(template.encode()).hexdigest()
            if template
            else None,
        }

    def render(self, prompt: str, system: str | None = None) -> str:
        """The text the model continues: the chat template if any, else system + blank line + prompt."""
        if self.chat_template:
            messages = []
            if system:
                messages.append({"role": "system", "content": system})
            messages.append({"role": "user", "content": prompt})
            return self.tokenizer.apply_chat_template(
                messages, tokenize=False, add_generation_prompt=True
            )
        return f"{system}\n\n{prompt}" if system else prompt

    def generate(
        self, prompts: Sequence[str], *, system: str | None = None, max_new_tokens: int = 256
    ) -> list[str]:
        """One greedy completion per prompt (new text only, special tokens removed, stripped)."""
        greedy = {"do_sample": False, "temperature": None, "top_p": None, "top_k": None}
        return self._generate(prompts, system, max_new_tokens, greedy, self.batch_size)

    def json_decoder(self) -> dict[str, Any]:
        """The constrained decoder of :meth:`generate_json`: lm-format-enforcer and its settings."""
        return {
            "json_decoder": ENFORCER_PACKAGE,
            "version": enforcer_version(),
            "max_consecutive_whitespaces": MAX_CONSECUTIVE_WHITESPACES,
            "field_order": "required",
            "dnia_revision": DECODER_REVISION,
        }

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
        """One completion per prompt, constrained to the JSON ``schema`` (lm-format-enforcer).

        Greedy and batched at ``temperature`` 0; otherwise plain temperature
        sampling (no top-k or top-p), one prompt at a time with the torch
        generator seeded with ``seed`` before each, so a prompt's answer does
        not depend on the others in the call (:mod:`dnia.eval.json_decoding`).
        """
        torch = import_torch()
        check_decoding(temperature, seed)
        if self._json is None:
            self._json = JsonConstraint(self.tokenizer)
        if temperature == 0:
            opts = {"do_sample": False, "temperature": None, "top_p": None, "top_k": None}
            return self._generate(
                prompts, system, max_new_tokens, opts, self.batch_size, schema=schema
            )
        opts = {"do_sample": True, "temperature": float(temperature), "top_p": 1.0, "top_k": 0}
        out: list[str] = []
        for prompt in prompts:
            with torch.random.fork_rng(devices=[]):
                torch.manual_seed(seed)
                out += self._generate([prompt], system, max_new_tokens, opts, 1, schema=schema)
        return out

    def forget_generation_prefix(self) -> None:
        """Drop the shared prefix's cache kept between calls (the next call computes it)."""
        self._gen_prefix = None

    def _shared_prefix(self, texts: Sequence[str], special: Mapping[str, Any]) -> Any:
        """``(prefix ids, its key/value cache, each text's ids)``: the tokens all ``texts``
        start with, their cache computed once and kept for the next call (the reasoning
        prompts' system prompt and in-context example); ``None`` where the texts share fewer
        than :data:`MIN_SHARED_PREFIX` tokens."""
        torch = import_torch()
        ids = [self.tokenizer(t, **special)["input_ids"] for t in texts]
        n = min(common_prefix(ids), min(len(x) for x in ids) - 1)
        first = ids[0]
        if n < MIN_SHARED_PREFIX:
            return None
        prefix = tuple(first[:n])
        if self._gen_prefix is None or self._gen_prefix[0] != prefix:
            with torch.inference_mode():
                t = torch.tensor([prefix], dtype=torch.long, device=self.model.device)
                pkv = self.model(input_ids=t, use_cache=True).past_key_values
            self._gen_prefix = (prefix, legacy_cache(pkv))
        return (*self._gen_prefix, ids)

    def _after_prefix(
        self, shared: Any, rows: Sequence[int], pad_id: int, max_new_tokens: int
    ) -> dict[str, Any]:
        """``generate`` inputs for the texts at ``rows`` after the shared prefix: its cache
        (room reserved for the rest and ``max_new_tokens``), and the rest of each prompt
        left-padded after it (the mask and the positions skip the padding)."""
        torch = import_torch()
        prefix, legacy, all_ids = shared
        n = len(prefix)
        rests = [all_ids[i][n:] for i in rows]
        width = max(len(r) for r in rests)
        batch = len(rests)
        dev = self.model.device
        ids = torch.full((batch, n + width), pad_id, dtype=torch.long, device=dev)
        mask = torch.zeros((batch, n + width), dtype=torch.long, device=dev)
        ids[:, :n] = torch.tensor(prefix, dtype=torch.long, device=dev)
        mask[:, :n] = 1
        for row, rest in enumerate(rests):
            ids[row, n + width - len(rest) :] = torch.tensor(rest, dtype=torch.long, device=dev)
            mask[row, n + width - len(rest) :] = 1
        cache = reserved_cache(legacy, batch, width + max_new_tokens)
        return {"input_ids": ids, "attention_mask": mask, "past_key_values": cache}

    def _rounds(
        self,
        enc: dict[str, Any],
        decoding: Mapping[str, Any],
        max_new_tokens: int,
        pad_id: int,
        eos: Any,
    ) -> list[list[int]]:
        """The new tokens of each row of ``enc``: ``generate`` in rounds of
        :data:`ROUND_TOKENS`, the rows that produced an end-of-sequence token leaving the
        batch between rounds and the others going on from their cache, so a finished
        answer costs no more passes."""
        torch = import_torch()
        ids, mask, cache = enc["input_ids"], enc["attention_mask"], enc["past_key_values"]
        stops = set(eos) if isinstance(eos, (list, tuple)) else {eos}
        alive = list(range(ids.shape[0]))
        new: list[list[int]] = [[] for _ in alive]
        left = max_new_tokens
        while alive and left > 0:
            step = min(ROUND_TOKENS, left)
            left -= step
            with torch.inference_mode():
                gen = self.model.generate(
                    input_ids=ids,
                    attention_mask=mask,
                    past_key_values=cache,
                    **decoding,
                    max_new_tokens=step,
                    pad_token_id=pad_id,
                    eos_token_id=eos,
                )
            added = gen[:, ids.shape[1] :].tolist()
            keep = []
            for pos, row in enumerate(alive):
                cut = next((j for j, t in enumerate(added[pos]) if t in stops), None)
                new[row] += added[pos] if cut is None else added[pos][: cut + 1]
                if cut is None:
                    keep.append(pos)
            if not keep or left <= 0:
                break
            mask = torch.cat([mask, mask.new_ones((mask.shape[0], gen.shape[1] - ids.shape[1]))], 1)
            if len(keep) < len(alive):
                index = torch.tensor(keep, dtype=torch.long, device=gen.device)
                cache.batch_select_indices(index)
                gen, mask = gen[index], mask[index]
            ids = gen
            alive = [alive[pos] for pos in keep]
        return new

    def _generate(
        self,
        prompts: Sequence[str],
        system: str | None,
        max_new_tokens: int,
        decoding: Mapping[str, Any],
        batch_size: int,
        schema: Mapping[str, Any] | None = None,
    ) -> list[str]:
        """Completions of ``prompts`` in left-padded batches, constrained to ``schema`` if given."""
        torch = import_torch()
        if not isinstance(max_new_tokens, int) or max_new_tokens < 1:
            raise DniaError(f"max_new_tokens must be a positive integer, got {max_new_tokens!r}")
        if not prompts:
            return []
        tok = self.tokenizer
        texts = [self.render(p, system) for p in prompts]
        pad_id = tok.pad_token_id if tok.pad_token_id is not None else tok.eos_token_id
        gen_cfg = getattr(self.model, "generation_config", None)
        eos = getattr(gen_cfg, "eos_token_id", None) or tok.eos_token_id
        if pad_id is None:
            pad_id = eos if isinstance(eos, int) else 0
        special = {"add_special_tokens": False} if self.chat_template else {}
        old_side = tok.padding_side
        tok.padding_side = "left"
        old_pad = tok.pad_token_id
        if tok.pad_token_id is None:
            tok.pad_token_id = pad_id
        shared = None if schema else self._shared_prefix(texts, special)
        ids = shared[2] if shared else [tok(t, **special)["input_ids"] for t in texts]
        order = sorted(range(len(texts)), key=lambda i: -len(ids[i]))  # longest first
        answers_at: dict[int, str] = {}
        try:
            for start in range(0, len(texts), batch_size):
                rows = order[start : start + batch_size]
                if shared is not None:
                    enc = self._after_prefix(shared, rows, pad_id, max_new_tokens)
                else:
                    # the ids tokenized once above, left-padded; no token types (all zero
                    # for a decoder's prompt, and GPT-2 would add token 0's embedding)
                    enc = tok.pad({"input_ids": [ids[i] for i in rows]}, return_tensors="pt")
                    enc = dict(enc.to(next(self.model.parameters()).device))
                    enc["past_key_values"] = reserved_cache(None, len(rows), max_new_tokens)
                if schema:
                    with torch.inference_mode():
                        gen = self.model.generate(
                            **enc,
                            **decoding,
                            prefix_allowed_tokens_fn=self._json.prefix_fn(schema),
                            max_new_tokens=max_new_tokens,
                            pad_token_id=pad_id,
                            eos_token_id=eos,
                        )
                    new = gen[:, enc["input_ids"].shape[1] :]
                else:
                    new = self._rounds(enc, decoding, max_new_tokens, pad_id, eos)
                # A constrained answer is returned as the decoder checked it (no clean-up of
                # the spaces before punctuation).
                clean = {"clean_up_tokenization_spaces": False} if schema else {}
                answers = tok.batch_decode(new, skip_special_tokens=True, **clean)
                answers_at.update((i, t.strip()) for i, t in zip(rows, answers))
        finally:
            tok.padding_side = old_side
            if old_pad is None:
                tok.pad_token_id = None
        return [answers_at[i] for i in range(len(texts))]
