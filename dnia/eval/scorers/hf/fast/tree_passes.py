"""The forward passes of the ``hf:`` scorer: a prefix tree of prompts, each shared run once.

:class:`TreePasses` is the half of :class:`dnia.eval.scorers.hf.scorer.HfScorer`
that runs the model.  The prompts of one call are arranged in a prefix tree
over their token ids (:func:`dnia.eval.scorers.hf.fast.prefix_tree.build_tree`);
the tree is walked in waves of up to ``batch_size`` nodes (a node's cache
covers the tokens its items share), depth first from wave to wave:

* every row of a wave is a run of tokens after one of its nodes' caches:
  each leaf's rest (the item scored from that node) and the shared run of
  each of the first ``batch_size`` children; rows of different nodes (the
  same mode of different clips, say) go into the same batched pass, their
  caches left-padded to the longest and the padding masked, positions
  continuing after each row's own cache (rows of one node see its cache as
  one view, no copy);
* rows are right-padded, sorted by length and packed into the batches that
  cost least (:func:`pack_batches`, padding weighed against passes);
  logits at the last real position of each leaf only; each child's cache
  sliced from the batch;
* the children so extended are the next wave, walked before the next
  ``batch_size`` children are extended;
* the first shared run of a call (the system prompt) comes from a small
  least-recently-used cache kept between calls (:data:`PREFIX_CACHE_SIZE`),
  so a runner scoring in chunks computes it once; a run not kept is computed
  after the longest kept run it starts with, and a prompt that shares no run
  with the others of its call is too (:meth:`TreePasses.remember_prefix`
  keeps a run ahead of time: a decider's system prompt).

A grid run's tree branches only a few times per clip (the transcription,
then the cue blocks), so a walk node by node runs many small passes; waves
fill them (6 clips of the grid: 58 passes against 87).  On this 2-core CPU
that leaves the time as it was (an A/B on 4 clips: 79.9 and 78.7 s against
81.4 and 77.4 s), where a pass is bound by its arithmetic; on a GPU, where a
small pass costs its launches, fewer passes is what counts.

Memory: each wave holds the caches of its at most ``batch_size`` nodes
until their rows ran, and the walk holds one wave per level of the tree, so
at most ``batch_size x (depth + 1)`` caches of at most the longest prompt
each, plus one batch's padded copy (SmolLM2-135M: 46 kB per token, so 8
caches of 800 tokens are about 300 MB per level).  The result of every item
is its own prompt's: the cache of a shared run is what a pass over that
item alone computes, up to float32 rounding (the tests hold every
log-probability within 1e-4 of a plain pass, and ``verify`` checks the
first items of a run).
"""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

from dnia.eval.scorers.hf.deps import import_torch
from dnia.eval.scorers.hf.fast.prefix_tree import Node, build_tree

#: What one forward pass costs beyond its tokens, in token computations (packing batches).
PASS_TOKENS = 25

#: Prefix key/value caches kept between calls (the least recently used is dropped).
PREFIX_CACHE_SIZE = 4


def pack_batches(
    lengths: Sequence[int], batch_size: int, pass_tokens: float = PASS_TOKENS
) -> list[list[int]]:
    """Positions of ``lengths`` (sorted longest first) grouped into batches of least cost.

    A batch holds at most ``batch_size`` consecutive items and computes its
    longest item's length for each of them (the rest is padding); its cost
    is those token computations plus ``pass_tokens`` for the pass itself
    (reading the weights, the small kernels: about 50 ms on a 2-core CPU,
    where a token of SmolLM2-135M costs about 2 ms).  The partition of
    least total cost is found by dynamic programming over the sorted items.

    Returns
    -------
    list of list of int
        Consecutive positions into ``lengths``, every position exactly once.
    """
    n = len(lengths)
    best = [0.0] + [float("inf")] * n  # least cost of packing the first i items
    start = [0] * (n + 1)  # where the last batch of that packing starts
    for i in range(1, n + 1):
        for j in range(max(0, i - batch_size), i):
            cost = best[j] + pass_tokens + lengths[j] * (i - j)
            if cost < best[i]:
                best[i], start[i] = cost, j
    batches: list[list[int]] = []
    while n:
        batches.append(list(range(start[n], n)))
        n = start[n]
    return batches[::-1]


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

    def remember_prefix(self, ids: Sequence[int]) -> None:
        """Compute and keep the key/value cache of ``ids``, a token run later prompts start with.

        A prompt of a later call starting with a kept run computes only its
        tokens after it (the system prompt every decision of :class:`dnia.Decider`
        shares, say), within float32 rounding of a plain pass.
        """
        if ids:
            self._prefix_kv(tuple(ids))

    def _longest_kept(self, ids: Sequence[int]) -> tuple[int, ...] | None:
        """The longest kept run that is a proper prefix of ``ids``, or None."""
        best: tuple[int, ...] | None = None
        for key in self._prefix_cache:
            n = len(key)
            if n < len(ids) and (best is None or n > len(best)) and tuple(ids[:n]) == key:
                best = key
        return best

    def _prefix_kv(self, prefix: tuple[int, ...]) -> Legacy:
        """The legacy (key, value) tuples of a prefix, from the small LRU or a forward pass
        (over its tokens after the longest kept run it starts with, if any)."""
        torch = import_torch()
        if prefix in self._prefix_cache:
            self._prefix_cache.move_to_end(prefix)
            return self._prefix_cache[prefix]
        kept = self._longest_kept(prefix)
        if kept is not None:
            row = _Row(self._prefix_cache[kept], len(kept), prefix[len(kept) :])
            legacy = legacy_cache(self._forward([row], None, True).past_key_values)
        else:
            ids = torch.tensor([prefix], dtype=torch.long, device=self.device)
            kwargs: dict[str, Any] = {"input_ids": ids, "use_cache": True}
            if self._keeps_logits:
                kwargs["logits_to_keep"] = 1
            legacy = legacy_cache(self.model(**kwargs).past_key_values)
        self._prefix_cache[prefix] = legacy
        while len(self._prefix_cache) > PREFIX_CACHE_SIZE:
            self._prefix_cache.popitem(last=False)
        return legacy

    def _forward(self, rows: Sequence[_Row], keep: list[int] | None, caches: bool) -> Any:
        """One batched pass of each row's segment after its own cache (rows may differ).

        Rows after the same cache see it as one expanded view; rows after
        different caches get them left-padded to the longest, the padding
        masked, so every row's segment starts at the same slot while its
        positions continue after its own cache.  ``keep``: the positions
        (within the segments) whose logits to compute, where the model takes
        ``logits_to_keep`` (``None``: none needed); ``caches``: whether the
        pass returns the rows' caches.
        """
        torch = import_torch()
        dev = self.device
        n_pre = max(r.n_pre for r in rows)
        width = max(len(r.tokens) for r in rows)
        batch = len(rows)
        input_ids = torch.full((batch, width), self._pad_id, dtype=torch.long, device=dev)
        mask = torch.zeros((batch, n_pre + width), dtype=torch.long, device=dev)
        positions = torch.empty((batch, width), dtype=torch.long, device=dev)
        for i, r in enumerate(rows):
            input_ids[i, : len(r.tokens)] = torch.tensor(r.tokens, dtype=torch.long, device=dev)
            mask[i, n_pre - r.n_pre : n_pre + len(r.tokens)] = 1
            positions[i] = torch.arange(r.n_pre, r.n_pre + width, device=dev)
        kwargs: dict[str, Any] = {
            "input_ids": input_ids,
            "attention_mask": mask,
            "position_ids": positions,
            "use_cache": caches or n_pre > 0,
        }
        if n_pre:
            kwargs["past_key_values"] = _batch_cache(rows, n_pre)
        if self._keeps_logits:
            kwargs["logits_to_keep"] = (
                1 if keep is None else torch.tensor(keep, dtype=torch.long, device=dev)
            )
        return self.model(**kwargs)

    def _pass(self, rows: Sequence[_Row]) -> tuple[list[Any], list[Legacy | None]]:
        """Float32 next-token logits of the rows that are leaves, and the cache of each row
        that extends a node (sliced from the batch, its padding dropped)."""
        torch = import_torch()
        leaves = [i for i, r in enumerate(rows) if r.leaf is not None]
        last = [len(rows[i].tokens) - 1 for i in leaves]
        keep = sorted(set(last)) if leaves else None
        extends = any(r.child is not None for r in rows)
        out = self._forward(rows, keep, extends)
        logits: list[Any] = []
        if leaves:
            full = out.logits
            cols = [keep.index(i) for i in last] if self._keeps_logits else last
            picked = full[
                torch.tensor(leaves, device=full.device), torch.tensor(cols, device=full.device)
            ].float()
            logits = list(picked)
        caches: list[Legacy | None] = [None] * len(rows)
        if extends:
            n_pre = max(r.n_pre for r in rows)
            kv = legacy_cache(out.past_key_values)
            for i, r in enumerate(rows):
                if r.child is not None:
                    lo, hi = n_pre - r.n_pre, n_pre + len(r.tokens)
                    caches[i] = tuple(
                        (k[i : i + 1, :, lo:hi].clone(), v[i : i + 1, :, lo:hi].clone())
                        for k, v in kv
                    )
        return logits, caches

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
        if not encoded:
            return
        root = build_tree(encoded)
        if root.leaves:  # prompts that share no run with any other: after a kept run, if any
            alone, after = [], []
            for i in root.leaves:
                kept = self._longest_kept(encoded[i])
                if kept is None:
                    alone.append(_Row(None, 0, encoded[i], leaf=i))
                else:
                    self._prefix_cache.move_to_end(kept)
                    after.append(
                        _Row(self._prefix_cache[kept], len(kept), encoded[i][len(kept) :], leaf=i)
                    )
            yield from self._run_rows(alone)
            yield from self._run_rows(after)
        kids = root.children
        for start in range(0, len(kids), self.batch_size):  # first shared runs: the LRU
            group = kids[start : start + self.batch_size]
            wave = [(c, self._prefix_kv(tuple(encoded[c.first][: c.depth]))) for c in group]
            yield from self._wave(wave, encoded)

    def _wave(
        self, wave: list[tuple[Node, Legacy]], encoded: Sequence[Sequence[int]]
    ) -> Iterator[tuple[int, Any]]:
        """Every item below the nodes of ``wave`` (each with its cache), depth first by waves.

        The leaves of all the wave's nodes and the first ``batch_size`` of their
        children are batched together; those children form the next wave,
        walked before the next ``batch_size`` children are extended.
        """
        leaves = [
            _Row(kv, node.depth, encoded[i][node.depth :], leaf=i)
            for node, kv in wave
            for i in node.leaves
        ]
        children = [
            _Row(kv, node.depth, encoded[c.first][node.depth : c.depth], child=c)
            for node, kv in wave
            for c in node.children
        ]
        wave.clear()  # the rows hold the caches they need; each is dropped once its rows ran
        first = True
        while first or children:
            group, children = children[: self.batch_size], children[self.batch_size :]
            rows, leaves = leaves + group, []
            found: list[tuple[Node, Legacy]] = []
            yield from self._run_rows(rows, found)
            del rows, group
            first = False
            if found:
                yield from self._wave(found, encoded)

    def _run_rows(
        self, rows: list[_Row], found: list[tuple[Node, Legacy]] | None = None
    ) -> Iterator[tuple[int, Any]]:
        """Run ``rows`` in batches (longest first, :func:`pack_batches`): the leaves' logits
        yielded, the extended children appended to ``found`` with their caches."""
        rows.sort(key=lambda r: len(r.tokens), reverse=True)
        for chunk in pack_batches([len(r.tokens) for r in rows], self.batch_size):
            batch = [rows[j] for j in chunk]
            logits, caches = self._pass(batch)
            yield from zip((r.leaf for r in batch if r.leaf is not None), logits)
            if found is not None:
                found += [(r.child, c) for r, c in zip(batch, caches) if r.child is not None]


@dataclass
class _Row:
    """One row of a batched pass: a segment of tokens after a cache of ``n_pre`` tokens,
    scored (``leaf``: the item's index) or extending a node (``child``)."""

    kv: Legacy | None
    n_pre: int
    tokens: Sequence[int]
    leaf: int | None = None
    child: Node | None = None


def _batch_cache(rows: Sequence[_Row], n_pre: int) -> Any:
    """The rows' caches as one ``DynamicCache``: one view where every row has the same cache,
    else each row's left-padded to ``n_pre`` (the padding masked by the caller)."""
    first = rows[0].kv
    if all(r.kv is first for r in rows):
        return expanded_cache(first, len(rows))
    from transformers import DynamicCache  # deferred: transformers

    layers = []
    for li, (k0, v0) in enumerate(first):
        shape = (len(rows), k0.shape[1], n_pre, k0.shape[3])
        k = k0.new_zeros(shape)
        v = v0.new_zeros((len(rows), v0.shape[1], n_pre, v0.shape[3]))
        for i, r in enumerate(rows):
            rk, rv = r.kv[li]
            k[i, :, n_pre - r.n_pre :] = rk[0]
            v[i, :, n_pre - r.n_pre :] = rv[0]
        layers.append((k, v))
    return DynamicCache.from_legacy_cache(tuple(layers))


def legacy_cache(pkv: Any) -> Legacy:
    """A model's cache as legacy (key, value) tuples per layer."""
    return pkv.to_legacy_cache() if hasattr(pkv, "to_legacy_cache") else tuple(pkv)


def expanded_cache(legacy: Legacy, batch: int) -> Any:
    """A ``DynamicCache`` of a one-row ``legacy`` cache seen ``batch`` times (views, no copy)."""
    from transformers import DynamicCache  # deferred: transformers

    return DynamicCache.from_legacy_cache(
        tuple((k.expand(batch, *k.shape[1:]), v.expand(batch, *v.shape[1:])) for k, v in legacy)
    )
