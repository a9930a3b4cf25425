"""Grouped-query attention without copying keys and values per query head.

The reference is transformers' own SDPA attention function (which copies
the keys and values per head); the inputs are random tensors of SmolLM2's
shapes (9 query heads over 3 key/value heads, head size 64), with the masks
a padded batch after a cache has.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

torch = pytest.importorskip(
    "torch", reason="the hf: backend needs torch (pip install 'dnia[eval]')"
)
pytest.importorskip("transformers", reason="the hf: backend needs transformers")

from transformers.integrations.sdpa_attention import sdpa_attention_forward  # noqa: E402

from dnia.eval.scorers.hf.fast import grouped_attention  # noqa: E402
from dnia.eval.scorers.hf.fast.grouped_attention import (  # noqa: E402
    NAME,
    QUERY_BLOCK,
    grouped_sdpa,
    stock_attention,
    use_grouped_attention,
)

GQA = SimpleNamespace(num_key_value_groups=3, is_causal=True, training=False)


def _inputs(batch: int, queries: int, cached: int, seed: int = 0):
    g = torch.Generator().manual_seed(seed)
    q = torch.randn(batch, 9, queries, 64, generator=g)
    k = torch.randn(batch, 3, cached + queries, 64, generator=g)
    v = torch.randn(batch, 3, cached + queries, 64, generator=g)
    # causal after the cache; row 1 left-padded by 5 cache slots, every row right-padded by 2
    keys = torch.arange(cached + queries)
    mask = keys[None, :] <= (cached + torch.arange(queries))[:, None]
    mask = mask[None, None].repeat(batch, 1, 1, 1)
    if batch > 1:
        mask[1, :, :, :5] = False
    return q, k, v, mask


@pytest.mark.parametrize(("queries", "cached"), [(1, 40), (17, 40), (23, 0), (300, 40), (300, 0)])
def test_grouped_attention_equals_transformers_sdpa(queries: int, cached: int) -> None:
    q, k, v, mask = _inputs(3, queries, cached)
    want, _ = sdpa_attention_forward(GQA, q, k, v, mask, scaling=0.125)
    got, _ = grouped_sdpa(GQA, q, k, v, mask, scaling=0.125)
    assert got.shape == want.shape == (3, queries, 9, 64)
    assert float((got - want).abs().max()) < 1e-5


def test_long_passes_meet_only_the_keys_before_each_block_of_queries() -> None:
    q, k, _, mask = _inputs(3, 300, 40)
    blocks = grouped_attention._blocks(mask, q, k, 3)
    ends = [*range(QUERY_BLOCK, 300, QUERY_BLOCK), 300]
    assert [(s, e) for s, e, _, _ in blocks] == list(zip([0, *ends[:-1]], ends))
    # causal after 40 cached keys: queries before `end` see keys 0..40 + end - 1
    assert [keys for _, _, keys, _ in blocks] == [40 + e for e in ends]
    assert blocks[0][3].shape == (3, 1, 3 * QUERY_BLOCK, 40 + QUERY_BLOCK)  # a row per head
    open_row = mask.clone()
    open_row[2, 0, 5, :] = True  # one query of the first block sees every key
    assert grouped_attention._blocks(open_row, q, k, 3)[0][2] == 340


def test_a_mask_is_prepared_once_and_again_when_it_changes() -> None:
    q, k, v, mask = _inputs(2, 200, 10)
    grouped_sdpa(GQA, q, k, v, mask, scaling=0.125)
    first = grouped_attention._blocks(mask, q, k, 3)
    assert grouped_attention._blocks(mask, q, k, 3) is first  # every layer of a pass
    mask[0, 0, 150:, 100:] = False  # the same tensor changed in place
    want, _ = sdpa_attention_forward(GQA, q, k, v, mask, scaling=0.125)
    got, _ = grouped_sdpa(GQA, q, k, v, mask, scaling=0.125)
    assert grouped_attention._blocks(mask, q, k, 3) is not first
    assert float((got - want).abs().max()) < 1e-5
    held = len(grouped_attention._plans)
    del mask
    assert len(grouped_attention._plans) == held - 1  # dropped with its mask


def test_cases_it_does_not_cover_go_to_transformers_own_function() -> None:
    q, k, v, mask = _inputs(2, 11, 0)
    plain = SimpleNamespace(num_key_value_groups=1, is_causal=True, training=False)
    kv9 = (k.repeat_interleave(3, 1), v.repeat_interleave(3, 1))
    for module, key, value, m in [
        (plain, *kv9, mask),  # no grouping
        (GQA, k, v, None),  # several queries, no mask: causal, as SDPA's is_causal
        (GQA, k, v, mask.repeat(1, 9, 1, 1)),  # a mask per head
    ]:
        want, _ = sdpa_attention_forward(module, q, key, value, m)
        got, _ = grouped_sdpa(module, q, key, value, m)
        assert torch.equal(got, want)


def test_models_switched_only_where_they_group_heads_on_sdpa(smollm2_folder, tiny_lm) -> None:
    from transformers import AutoModelForCausalLM

    smol = AutoModelForCausalLM.from_pretrained(smollm2_folder, dtype=torch.float32)
    assert use_grouped_attention(smol)
    assert smol.config._attn_implementation == NAME
    with stock_attention(smol):
        assert smol.config._attn_implementation == "sdpa"
    assert smol.config._attn_implementation == NAME

    eager = AutoModelForCausalLM.from_pretrained(
        smollm2_folder, dtype=torch.float32, attn_implementation="eager"
    )
    assert not use_grouped_attention(eager)  # another kernel asked for is kept
    assert eager.config._attn_implementation == "eager"
    gpt2, _ = tiny_lm
    assert not use_grouped_attention(gpt2)  # one key/value head per query head


@pytest.mark.slow
def test_smollm2_padded_batch_after_a_cache_equals_stock_attention(
    smollm2_folder, one_torch_thread
) -> None:
    """A real model on the grouped path: next-token logits of a right-padded batch after a
    shared cache equal those of the same pass on transformers' own attention."""
    from dnia.eval.scorers.hf.scorer import HfScorer

    scorer = HfScorer.from_pretrained(str(smollm2_folder), dtype="float32", batch_size=4)
    scorer.load()
    assert scorer.model.config._attn_implementation == NAME
    prompts = [
        "Human Response: go left at the second door, then wait. Answer:",
        "Human Response: go left at the second door, um, no, the third. Answer:",
        "Human Response: go left at the stairs. Answer:",
    ]
    grouped = scorer.last_logits(prompts)
    scorer.forget_prefixes()
    with stock_attention(scorer.model):
        stock = scorer.last_logits(prompts)
    assert float((torch.log_softmax(grouped, -1) - torch.log_softmax(stock, -1)).abs().max()) < 1e-4
