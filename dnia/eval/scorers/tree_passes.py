"""The forward passes of the ``hf:`` scorer: a prefix tree of prompts, each shared run once.

:class:`TreePasses` is the half of :class:`dnia.eval.scorers.hf.HfScorer`
that runs the model.  The prompts of one call are arranged in a prefix tree
over their token ids (:func:`dnia.eval.scorers.prefix_tree.build_tree`);
the tree is walked depth first:

* a node's leaves (the prompts scored from its key/value cache) are batched:
  right-padded, sorted by length, a batch closed early rather than pad more
  than :data:`MAX_PADDING` of its tokens, positions continuing after the
  node's tokens, logits at the last real position of each item only;
* a node's children extend its cache by their own shared run: up to
  ``batch_size`` children at a time in one batched pass, each child's
  cache sliced from it (its padding dropped), then each child's subtree
  walked before the next children are extended;
* the first shared run of a call (the system prompt) comes from a small
  least-recently-used cache kept between calls (:data:`PREFIX_CACHE_SIZE`),
  so a runner scoring in chunks computes it once.

Memory: the walk holds the caches of the path from the root to the current
node and at most ``batch_size`` caches of the children being walked at each
level, so at most ``batch_size x depth`` caches of at most the longest prompt
each (SmolLM2-135M: 46 kB per token, so 8 caches of 800 tokens are about
300 MB per level).  The result of every item is its own prompt's, exactly:
the cache of a shared run is what a pass over that item alone computes, up
to float32 rounding (the tests hold every log-probability within 1e-4 of a
plain pass, and ``verify`` checks the first items of a run).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator, Sequence
from typing import Any

from dnia.eval.scorers.hf_loading import import_torch
from dnia.eval.scorers.prefix_tree import Node, build_tree

#: A batch is closed before its padding exceeds this fraction of its real tokens.
MAX_PADDING = 0.05

#: Prefix key/value caches kept between calls (the least recently used is dropped).
PREFIX_CACHE_SIZE = 4


def pack_batches(
    lengths: Sequence[int], batch_size: int, max_padding: float = MAX_PADDING
) -> list[list[int]]:
    """Positions of ``lengths`` (sorted longest first) grouped into batches.

    A batch holds at most ``batch_size`` items and is closed early when
    adding the next item would make its padding more than ``max_padding`` of
    its real tokens (the first item of a batch is its longest).

    Returns
    -------
    list of list of int
        Consecutive positions into ``lengths``, every position exactly once.
    """
    batches: list[list[int]] = []
    current: list[int] = []
    real = 0
    for pos, n in enumerate(lengths):
        if current:
            width = lengths[current[0]]
            padding = width * (len(current) + 1) - (real + n)
            if len(current) >= batch_size or padding > max_padding * (real + n):
                batches.append(current)
                current, real = [], 0
        current.append(pos)
        real += n
    if current:
        batches.append(current)
    return batches


Legacy = tuple[tuple[Any, Any], ...]


class TreePasses:
    """The forward passes of a causal LM over a prefix tree of prompts (module docstring).

    The scorer provides ``model`` (in eval mode), ``batch_size``, ``_pad_id``
    and ``_keeps_logits`` (whether ``forward`` takes ``logits_to_keep``).
    """

    model: Any
    batch_size: int
    _pad_id: int
    _keeps_logits: bool

    def _init_passes(self) -> None:
        self._prefix_cache: OrderedDict[tuple[int, ...], Legacy] = OrderedDict()

    def forget_prefixes(self) -> None:
        """Drop the key/value caches kept between calls (the next call computes every token)."""
        self._prefix_cache.clear()

    @property
    def device(self) -> Any:
        return next(self.model.parameters()).device

    def _prefix_kv(self, prefix: tuple[int, ...]) -> Legacy:
        """The legacy (key, value) tuples of a prefix, from the small LRU or one forward pass."""
        torch = import_torch()
        if prefix in self._prefix_cache:
            self._prefix_cache.move_to_end(prefix)
            return self._prefix_cache[prefix]
        ids = torch.tensor([prefix], dtype=torch.long, device=self.device)
        kwargs: dict[str, Any] = {"input_ids": ids, "use_cache": True}
        if self._keeps_logits:
            kwargs["logits_to_keep"] = 1
        legacy = legacy_cache(self.model(**kwargs).past_key_values)
        self._prefix_cache[prefix] = legacy
        while len(self._prefix_cache) > PREFIX_CACHE_SIZE:
            self._prefix_cache.popitem(last=False)
        return legacy

    def _forward(
        self,
        kv: Legacy | None,
        n_pre: int,
        suffixes: Sequence[Sequence[int]],
        keep: list[int] | None,
    ) -> Any:
        """One batched pass of ``suffixes`` after a shared cache of ``n_pre`` tokens.

        ``keep``: the positions (within the suffixes) whose logits to compute,
        where the model takes ``logits_to_keep``; ``None`` for the cache only.
        """
        torch = import_torch()
        dev = self.device
        width = max(len(s) for s in suffixes)
        batch = len(suffixes)
        input_ids = torch.full((batch, width), self._pad_id, dtype=torch.long, device=dev)
        mask = torch.zeros((batch, n_pre + width), dtype=torch.long, device=dev)
        mask[:, :n_pre] = 1
        for row, s in enumerate(suffixes):
            input_ids[row, : len(s)] = torch.tensor(s, dtype=torch.long, device=dev)
            mask[row, n_pre : n_pre + len(s)] = 1
        positions = torch.arange(n_pre, n_pre + width, device=dev).unsqueeze(0).expand(batch, -1)
        kwargs: dict[str, Any] = {
            "input_ids": input_ids,
            "attention_mask": mask,
            "position_ids": positions,
            "use_cache": n_pre > 0 or keep is None,
        }
        if kv is not None and n_pre:
            kwargs["past_key_values"] = expanded_cache(kv, batch)
        if self._keeps_logits:
            kwargs["logits_to_keep"] = (
                1 if keep is None else torch.tensor(keep, dtype=torch.long, device=dev)
            )
        return self.model(**kwargs)

    def _batch_logits(
        self, kv: Legacy | None, n_pre: int, suffixes: Sequence[Sequence[int]]
    ) -> Any:
        """Float32 next-token logits (B, V) after the cache and each suffix."""
        torch = import_torch()
        last = [len(s) - 1 for s in suffixes]
        keep = sorted(set(last))
        logits = self._forward(kv, n_pre, suffixes, keep).logits
        cols = [keep.index(i) for i in last] if self._keeps_logits else last
        rows = torch.arange(len(suffixes), device=logits.device)
        return logits[rows, torch.tensor(cols, device=logits.device)].float()

    def _extend(self, kv: Legacy, n_pre: int, segments: Sequence[Sequence[int]]) -> list[Legacy]:
        """The cache of each segment after the shared cache: one batched pass, sliced per row."""
        out = self._forward(kv, n_pre, segments, None)
        full = legacy_cache(out.past_key_values)
        return [
            tuple(
                (
                    k[row : row + 1, :, : n_pre + len(s)].clone(),
                    v[row : row + 1, :, : n_pre + len(s)].clone(),
                )
                for k, v in full
            )
            for row, s in enumerate(segments)
        ]

    def _plain_logits(self, ids: Sequence[int]) -> Any:
        """Float32 next-token logits (V,) of one full prompt by a plain forward pass."""
        torch = import_torch()
        t = torch.tensor([list(ids)], dtype=torch.long, device=self.device)
        kwargs: dict[str, Any] = {"input_ids": t, "use_cache": False}
        if self._keeps_logits:
            kwargs["logits_to_keep"] = 1
        return self.model(**kwargs).logits[0, -1].float()

    def _tree_logits(self, encoded: Sequence[Sequence[int]]) -> Iterator[tuple[int, Any]]:
        """``(index, logits row)`` of every encoded prompt, over their prefix tree."""
        if encoded:
            yield from self._walk(build_tree(encoded), encoded, None)

    def _walk(self, node: Node, encoded: Sequence[Sequence[int]], kv: Legacy | None):
        order = sorted(node.leaves, key=lambda i: len(encoded[i]), reverse=True)
        lengths = [len(encoded[i]) - node.depth for i in order]
        for chunk in pack_batches(lengths, self.batch_size):
            rows = [order[j] for j in chunk]
            logits = self._batch_logits(kv, node.depth, [encoded[i][node.depth :] for i in rows])
            yield from zip(rows, logits)
        kids = sorted(node.children, key=lambda c: c.depth, reverse=True)
        for chunk in pack_batches([c.depth - node.depth for c in kids], self.batch_size):
            group = [kids[j] for j in chunk]
            if kv is None:  # a first shared run: the LRU kept between calls
                caches = [self._prefix_kv(tuple(encoded[c.first][: c.depth])) for c in group]
            else:
                segments = [encoded[c.first][node.depth : c.depth] for c in group]
                caches = self._extend(kv, node.depth, segments)
            for child, cache in zip(group, caches):
                yield from self._walk(child, encoded, cache)


def legacy_cache(pkv: Any) -> Legacy:
    """A model's cache as legacy (key, value) tuples per layer."""
    return pkv.to_legacy_cache() if hasattr(pkv, "to_legacy_cache") else tuple(pkv)


def expanded_cache(legacy: Legacy, batch: int) -> Any:
    """A ``DynamicCache`` of a one-row ``legacy`` cache seen ``batch`` times (views, no copy)."""
    from transformers import DynamicCache  # deferred: transformers

    return DynamicCache.from_legacy_cache(
        tuple((k.expand(batch, *k.shape[1:]), v.expand(batch, *v.shape[1:])) for k, v in legacy)
    )
