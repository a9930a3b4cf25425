"""The ``hf:`` generator (:class:`HfGenerator`): text from a transformers causal LM.

Greedy decoding (temperature 0); ``generate_json`` constrains the text to a
JSON schema (:mod:`dnia.eval.scorers.hf.json_decoder`), greedy or sampled with a seed.
Where the tokenizer has a chat template the prompt is the user message (and
``system`` the system message) of that template with the generation prompt
added; otherwise the text is ``system``, a blank line, and the prompt.
Batches are left-padded, the prompts of a call batched longest first (so a
batch pads little) and the answers returned in the callers' order.  The
tokens every prompt of a call shares (the reasoning prompts' system prompt
and in-context example) are computed once and their cache kept for the next
call; the rest of each prompt follows them, and the cache grows into room
reserved for the batch (:mod:`dnia.eval.scorers.hf.fast.reserved_cache`) instead of
being copied at every new token.  Greedy answers are generated in rounds of
32 tokens, and an answer that ended leaves the batch between rounds (the
others go on from their cache), so a short answer does not keep its row
computing padding until the longest one ends.  A model with grouped-query
attention runs its attention without copying keys and values per query head
(:mod:`dnia.eval.scorers.hf.fast.grouped_attention`).  None of this changes an
answer: they equal plain ``generate()`` one prompt at a time (tested).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from typing import Any

from dnia.errors import DniaError
from dnia.eval.scorers.base import Generator, check_decoding
from dnia.eval.scorers.hf.deps import import_torch
from dnia.eval.scorers.hf.fast.prefix_tree import common_prefix
from dnia.eval.scorers.hf.fast.reserved_cache import reserved_cache
from dnia.eval.scorers.hf.fast.tree_passes import legacy_cache
from dnia.eval.scorers.hf.json_decoder import (
    DECODER_REVISION,
    ENFORCER_PACKAGE,
    MAX_CONSECUTIVE_WHITESPACES,
    JsonConstraint,
    enforcer_version,
)
from dnia.eval.scorers.hf.loading import (
    LazyWeights,
    check_batch_size,
)

#: Shared tokens below which a generator's batch is not split at a cached prefix.
MIN_SHARED_PREFIX = 16

#: New tokens per ``generate`` round of the generator; answers that ended leave the batch
#: between rounds.
ROUND_TOKENS = 32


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
        # The batches pad ids the tokenizer made once, deliberately: no "use __call__" notice.
        notices = getattr(tokenizer, "deprecation_warnings", None)
        if isinstance(notices, dict):
            notices["Asking-to-pad-a-fast-tokenizer"] = True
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
        not depend on the others in the call (:mod:`dnia.eval.scorers.hf.json_decoder`).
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
