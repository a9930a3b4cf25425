"""The arithmetic ``scripts/bench_eval.py`` prints, against torch's own FLOP counter.

The README quotes the bench's operation counts (lm-eval against dnia) and the
bound they put on the speedup; here they are checked on a tiny random Llama,
the architecture of SmolLM2, by counting the operations of real forward passes.
"""

from __future__ import annotations

import pytest

from tests.synth import load_script

torch = pytest.importorskip("torch")
transformers = pytest.importorskip("transformers")


@pytest.fixture(scope="module")
def bench():
    """``scripts/bench_eval.py`` as a module, executed once for these tests."""
    return load_script("bench_eval")


@pytest.fixture(scope="module")
def llama():
    from transformers import LlamaConfig, LlamaForCausalLM

    torch.manual_seed(0)
    config = LlamaConfig(
        hidden_size=64,
        intermediate_size=160,
        num_hidden_layers=3,
        num_attention_heads=4,
        num_key_value_heads=2,
        vocab_size=500,
        tie_word_embeddings=True,
    )
    return LlamaForCausalLM(config).eval()


def _counted(model, ids, **kwargs) -> int:
    from torch.utils.flop_counter import FlopCounterMode

    with torch.inference_mode(), FlopCounterMode(display=False) as counter:
        model(input_ids=ids, **kwargs)
    return counter.get_total_flops()


def _uncounted(config, n: int) -> float:
    """What torch counts and the bench leaves out, for a prompt of ``n`` tokens.

    The masked half of every attention score matrix (the bench counts causal
    pairs only) and the outer product that builds the rotary table (2 * head
    dim / 2 * n, a few thousand operations against millions).
    """
    heads, hd = config.num_attention_heads, config.hidden_size // config.num_attention_heads
    return 4 * config.num_hidden_layers * heads * hd * (n * n - n * (n + 1) / 2) + hd * n


@pytest.mark.parametrize("n", [1, 7, 40])
def test_arithmetic_matches_torch_flop_counter(bench, llama, n):
    config = llama.config
    ids = torch.randint(0, config.vocab_size, (1, n))
    lm_eval, ours = bench.arithmetic(config, [n], 0)
    # lm-eval: logits at every position; dnia: at the last position only.
    assert lm_eval == pytest.approx(_counted(llama, ids) - _uncounted(config, n), rel=1e-12)
    assert ours == pytest.approx(
        _counted(llama, ids, logits_to_keep=1) - _uncounted(config, n), rel=1e-12
    )


def test_shared_prefix_is_counted_once(bench, llama):
    config = llama.config
    lengths, shared = [30, 25, 40], 12
    lm_eval, ours = bench.arithmetic(config, lengths, shared)
    assert lm_eval == sum(bench.arithmetic(config, [n], 0)[0] for n in lengths)
    # Each prompt alone costs its tokens after the prefix; the prefix is paid once.
    alone = sum(bench.arithmetic(config, [n], 0)[1] for n in lengths)
    prefix = bench.arithmetic(config, [shared], 0)[1] - 2 * config.hidden_size * config.vocab_size
    assert ours == pytest.approx(alone - 2 * prefix, rel=1e-12)
    assert ours < lm_eval


def test_common_prefix(bench):
    assert bench.common_prefix([[1, 2, 3], [1, 2, 4], [1, 2]]) == 2
    assert bench.common_prefix([[5], [6]]) == 0
    assert bench.common_prefix([[1, 2, 3]]) == 3


def test_the_grid_bound_counts_each_shared_run_once(bench, llama) -> None:
    """``--grid``'s arithmetic: lm-eval's is the single-mode count; the tree's equals the
    single-mode count where the only shared run is one common prefix."""
    grid = load_script("bench_grid")
    config = llama.config
    head = list(range(1, 61))
    seqs = [head + [100 + i] * (5 + i) for i in range(4)]  # 60 shared tokens, then their own
    lm, ours, computed = grid.tree_arithmetic(bench.decoder_costs(config), seqs)
    lengths = [len(s) for s in seqs]
    lm_single, ours_single = bench.arithmetic(config, lengths, 60)
    assert lm == pytest.approx(lm_single) and ours == pytest.approx(ours_single)
    assert computed == 60 + sum(n - 60 for n in lengths)
    # A second level of sharing: the tree counts less than one common prefix would.
    deeper = [head + [7] * 40 + [200 + i] for i in range(3)] + [[*head, 8, 9]]
    _, tree_flop, _ = grid.tree_arithmetic(bench.decoder_costs(config), deeper)
    _, flat_flop = bench.arithmetic(config, [len(s) for s in deeper], 60)
    assert tree_flop < flat_flop


def test_grid_cue_blocks_have_the_release_lines(bench) -> None:
    from dnia.cue_kinds import prefix
    from dnia.sources import ClipRecord

    grid = load_script("bench_grid")
    rec = ClipRecord(
        "LU_009",
        "LU_009.wav",
        "LU",
        "Go straight, and um, take the second left.",
        ("a",) * 5,
        "B",
        2,
    )
    text = grid.cue_text(rec, 0)
    lines = text.splitlines()
    assert lines[0].startswith(prefix("loudness")) and lines[1].startswith(prefix("pitch"))
    assert all(line.startswith(prefix("duration")) for line in lines[2:]) and len(lines) > 3
    assert grid.cue_text(rec, 0) == text  # seeded: the same block every run
