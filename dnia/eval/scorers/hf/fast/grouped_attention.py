"""Grouped-query attention without copying the keys and values per query head.

A model with grouped-query attention (SmolLM2: 9 query heads share 3
key/value heads) gives each key/value head to a group of query heads.
transformers' SDPA path copies the keys and values once per query head of
the group before calling torch's ``scaled_dot_product_attention``
(``repeat_kv``) whenever a mask is passed, which it always is for a padded
batch or a batch after a cached prefix: at a decoding step of 8 prompts of
1,000 tokens that is about 1 GB written and read per step for SmolLM2,
twice what reading the weights costs.

:func:`grouped_sdpa` instead stacks each group's query heads along the
query axis (``(batch, kv_heads, group x queries, head_dim)``), repeats the
mask's rows to match, and calls SDPA once against the key/value heads as
they are: every query meets the same keys with the same scale and mask, so
each output row is the same dot products and softmax as transformers'
path (the tests hold scores within 1e-5 of it and greedy answers equal).
Where that does not apply (no grouping, a per-head mask, no mask with
several queries, which SDPA then treats as causal) it calls transformers'
own SDPA function.

Two more savings, both exact up to float32 rounding:

* The mask is prepared once per forward pass, not once per layer (every
  layer gets the same mask tensor): the boolean mask turned into the
  additive float mask SDPA applies, its rows repeated per head of a group.
  A prepared mask is kept beside a copy of the mask it was made from (a
  mask changed in place is prepared again) and dropped when transformers
  frees the mask.  A decoding step's one-query mask goes to SDPA as it
  is, broadcast over the heads of a group.
* torch's CPU kernel computes every query against every key it is given
  when a mask is passed, the masked ones included.  A pass of many queries
  (a prompt's rest after a cached prefix) is cut into blocks of
  :data:`QUERY_BLOCK` queries, each given only the keys up to the last one
  any of its queries may see: for causal attention about half of the
  query-key pairs of the pass's own tokens are never computed.  Keys left
  out are masked for every query of the block, so no result changes.

:func:`use_grouped_attention` switches a loaded model that runs on
``sdpa`` to it; a model loaded with another attention kernel is left as it
is.
"""

from __future__ import annotations

import weakref
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

#: The name the function is registered under in transformers' attention interface.
NAME = "dnia_grouped_sdpa"

#: Queries per SDPA call in a long masked pass (each block meets only the keys it may see).
QUERY_BLOCK = 128

_registered = False


def grouped_sdpa(
    module: Any,
    query: Any,
    key: Any,
    value: Any,
    attention_mask: Any,
    dropout: float = 0.0,
    scaling: float | None = None,
    is_causal: bool | None = None,
    **kwargs: Any,
) -> tuple[Any, None]:
    """transformers' attention-function signature; output ``(batch, queries, heads, head_dim)``."""
    import torch  # deferred: torch
    from transformers.integrations.sdpa_attention import (  # deferred: transformers
        sdpa_attention_forward,
    )

    groups = int(getattr(module, "num_key_value_groups", 1) or 1)
    mask = attention_mask
    b, heads, q, d = query.shape
    plain = (
        groups == 1
        or kwargs.get("output_attentions")
        or kwargs.get("head_mask") is not None
        or (mask is None and q > 1)
        or (mask is not None and (mask.ndim != 4 or mask.shape[1] != 1))
        or key.shape[1] * groups != heads
    )
    if plain:
        return sdpa_attention_forward(
            module, query, key, value, attention_mask, dropout, scaling, is_causal, **kwargs
        )
    kv_heads = key.shape[1]
    if mask is None or q == 1:  # one query (a decoding step): its mask row serves every head
        blocks = [(0, q, key.shape[-2], None if mask is None else mask[..., : key.shape[-2]])]
    else:
        blocks = _blocks(mask, query, key, groups)
    out = query.new_empty(b, q, heads, d)
    for start, end, keys, block_mask in blocks:
        stacked = query[:, :, start:end].reshape(b, kv_heads, groups * (end - start), d)
        part = torch.nn.functional.scaled_dot_product_attention(
            stacked,
            key[:, :, :keys],
            value[:, :, :keys],
            attn_mask=block_mask,
            dropout_p=dropout,
            scale=scaling,
        )
        out[:, start:end] = part.reshape(b, heads, end - start, d).transpose(1, 2)
    return out, None


Block = tuple[int, int, int, Any]

#: Prepared masks by ``(id(mask), keys, groups)``, each with a copy of the mask it was made
#: from (a mask changed in place is prepared again); dropped when the mask is freed.
_plans: dict[tuple[int, int, int], tuple[Any, list[Block]]] = {}


def _blocks(mask: Any, query: Any, key: Any, groups: int) -> list[Block]:
    """The query blocks of ``mask``, prepared once per mask (every layer gets the same one).

    Each block is ``(start, end, keys, mask)``: queries ``start..end-1`` meet
    the first ``keys`` keys, those after being masked for every query of
    the block (so leaving them out changes no result), under an additive
    float mask with one row per query and head of a group.
    """
    import torch  # deferred: torch

    slot = (id(mask), key.shape[-2], groups)
    m = mask[:, :, :, : key.shape[-2]]
    found = _plans.get(slot)
    if found is not None and torch.equal(found[0], m):  # False on another shape too
        return found[1]
    q = m.shape[2]
    blocks: list[Block] = []
    if m.dtype != torch.bool:  # an additive mask: used as it is, on every key
        blocks = [(0, q, m.shape[-1], m.repeat(1, 1, groups, 1))]
    else:
        additive = torch.zeros(m.shape, dtype=query.dtype, device=m.device)
        additive.masked_fill_(~m, float("-inf"))
        for start in range(0, q, QUERY_BLOCK):
            end = min(q, start + QUERY_BLOCK)
            seen = m[:, :, start:end].any(dim=2).any(dim=0).any(dim=0).nonzero()
            keys = int(seen.max()) + 1 if len(seen) else m.shape[-1]
            block = additive[:, :, start:end, :keys].repeat(1, 1, groups, 1)  # rows per head
            blocks.append((start, end, keys, block))
    if found is None:
        weakref.finalize(mask, _plans.pop, slot, None)
    _plans[slot] = (m.clone(), blocks)
    return blocks


def _register() -> None:
    global _registered
    if _registered:
        return
    from transformers import AttentionInterface  # deferred: transformers
    from transformers.masking_utils import (  # deferred: transformers
        AttentionMaskInterface,
        sdpa_mask,
    )

    AttentionInterface.register(NAME, grouped_sdpa)
    AttentionMaskInterface.register(NAME, sdpa_mask)
    _registered = True


def use_grouped_attention(model: Any) -> bool:
    """Switch ``model`` from ``sdpa`` to :func:`grouped_sdpa` where it groups its query heads.

    Returns whether it was switched (a model on another kernel, or without
    grouped heads, keeps its own).
    """
    config = getattr(model, "config", None)
    text = config.get_text_config() if hasattr(config, "get_text_config") else config
    heads = getattr(text, "num_attention_heads", None)
    kv_heads = getattr(text, "num_key_value_heads", None) or heads
    if not heads or kv_heads == heads:
        return False
    if getattr(config, "_attn_implementation", None) != "sdpa":
        return False
    if not hasattr(model, "set_attn_implementation"):
        return False
    _register()
    try:
        model.set_attn_implementation(NAME)
    except (ValueError, TypeError):  # a model transformers cannot switch keeps its kernel
        return False
    return True


@contextmanager
def stock_attention(model: Any) -> Iterator[Any]:
    """``model`` on transformers' own SDPA path inside the block (a baseline to compare with)."""
    switched = getattr(model.config, "_attn_implementation", None) == NAME
    if switched:
        model.set_attn_implementation("sdpa")
    try:
        yield model
    finally:
        if switched:
            model.set_attn_implementation(NAME)
