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

:func:`use_grouped_attention` switches a loaded model that runs on
``sdpa`` to it; a model loaded with another attention kernel is left as it
is.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

#: The name the function is registered under in transformers' attention interface.
NAME = "dnia_grouped_sdpa"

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
    stacked = query.reshape(b, key.shape[1], groups * q, d)
    if mask is not None:
        mask = mask[:, :, :, : key.shape[-2]]
        if q > 1:  # one row of the mask per query, repeated for each head of the group
            mask = mask.expand(b, 1, q, mask.shape[-1]).repeat(1, 1, groups, 1)
    out = torch.nn.functional.scaled_dot_product_attention(
        stacked, key, value, attn_mask=mask, dropout_p=dropout, scale=scaling
    )
    return out.reshape(b, heads, q, d).transpose(1, 2).contiguous(), None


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
