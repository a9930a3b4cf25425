"""The hf: scoring path on a tiny random GPT-2: exactness of prefix reuse and batching,
the single-token check, dtypes, generation."""

from __future__ import annotations

import logging
import math
from itertools import combinations, pairwise

import pytest

from dnia.errors import DniaError
from dnia.eval.scorers import load_generator, load_scorer
from dnia.eval.scorers.hf.generator import HfGenerator
from dnia.eval.scorers.hf.scorer import HfScorer
from dnia.prompting.item import PromptItem
from tests.eval.conftest import build_tiny_gpt2, train_tokenizer

torch = pytest.importorskip("torch", reason="the hf: backend needs torch")

PREFIX = (
    "You are a robot exploring a building. Choose the next step from the options.\n"
    "Example: go straight and turn left at the library. Answer: B\n\n"
)
SUFFIXES = [
    "Human: go straight. Options A: go B: ask C: left D: right E: ask another person. Answer:",
    "Human: um maybe turn left at the hall, I think. Answer:",
    "Human: take the stairs. Answer:",
    "Human: go go go straight and then the locker room and pass the lab and then right. Answer:",
    "Answer:",
    "Human: uh like you will see the door? Answer:",
    "Human: first left, second right, then the elevator near the library. Answer:",
]


def _items(prefix=PREFIX, suffixes=SUFFIXES, mode="transcript"):
    return [
        PromptItem(clip_id=f"LU_{i:03d}", mode=mode, prompt=prefix + s, prefix=prefix)
        for i, s in enumerate(suffixes)
    ]


def _flat(rows):
    return [x for row in rows for x in row]


def _plain(model, tokenizer, prompt):
    """The reference: one full forward pass, log-softmax at the last position."""
    ids = tokenizer(prompt.rstrip(), return_tensors="pt")["input_ids"]
    letters = [tokenizer.encode(" " + c, add_special_tokens=False)[0] for c in "ABCDE"]
    with torch.no_grad():
        logits = model(ids).logits[0, -1].double()
    return torch.log_softmax(logits, -1)[letters].tolist()


@pytest.mark.parametrize("batch_size", [1, 3, 8])
def test_prefix_reuse_and_batching_equal_plain_forward_passes(tiny_lm, batch_size):
    model, tokenizer = tiny_lm
    scorer = HfScorer(model, tokenizer, name="tiny", batch_size=batch_size, verify=False)
    items = _items()
    got = scorer.score(items)
    assert len(got) == len(items)
    for item, lp in zip(items, got):
        ref = _plain(model, tokenizer, item.prompt)
        assert lp == pytest.approx(ref, abs=1e-5)
        assert all(math.isfinite(x) for x in lp)
    # The outputs differ between prompts: a test that could not fail would not.
    assert max(abs(a - b) for a, b in zip(got[0], got[2])) > 1e-3


def test_mixed_prefixes_and_a_prefix_ending_inside_a_word(tiny_lm):
    model, tokenizer = tiny_lm
    scorer = HfScorer(model, tokenizer, name="tiny", batch_size=4, verify=False)
    # A declared prefix ending mid-word ("...go str" + "aight"): the tokens merge across the
    # boundary, so only the shared *tokens* may be reused.
    cut = "Human: go str"
    items = _items()[:3] + [
        PromptItem(clip_id=f"VU_{i}", mode="cues", prompt=cut + rest, prefix=cut)
        for i, rest in enumerate(["aight. Answer:", "aight and left. Answer:", "ange. Answer:"])
    ]
    got = scorer.score(items)
    for item, lp in zip(items, got):
        assert lp == pytest.approx(_plain(model, tokenizer, item.prompt), abs=1e-5)


def test_chunks_reuse_the_prefix_cache_and_equal_one_call(tiny_lm):
    model, tokenizer = tiny_lm
    scorer = HfScorer(model, tokenizer, name="tiny", batch_size=2)
    items = _items()
    whole = scorer.score(items)
    parts = scorer.score(items[:3]) + scorer.score(items[3:5]) + scorer.score(items[5:])
    assert _flat(parts) == pytest.approx(_flat(whole), abs=1e-5)
    assert len(scorer._prefix_cache) >= 1


def test_trailing_whitespace_is_dropped_so_the_letter_carries_the_space(tiny_lm):
    model, tokenizer = tiny_lm
    scorer = HfScorer(model, tokenizer, name="tiny", verify=False)
    assert scorer.encode(PREFIX + "Answer: \n") == scorer.encode(PREFIX + "Answer:")
    a, b = scorer.score(
        [
            PromptItem("LU_001", "t", PREFIX + "Answer:"),
            PromptItem("LU_001", "t", PREFIX + "Answer: \n"),
        ]
    )
    # The same tokens; rows of one batch may differ in the last float32 bits.
    assert a == pytest.approx(b, abs=1e-5)


def test_verify_catches_a_model_with_unusual_positions(tiny_lm, caplog):
    """A model whose positions restart inside a cached call: the fast path would be wrong,
    the verify check sees it and the scorer falls back to plain passes (correct results)."""
    _, tokenizer = tiny_lm
    model = build_tiny_gpt2(tokenizer)
    forward = model.forward

    def restarting_positions(*args, position_ids=None, **kwargs):
        if position_ids is not None:
            position_ids = position_ids - position_ids[:, :1]
        return forward(*args, position_ids=position_ids, **kwargs)

    model.forward = restarting_positions
    scorer = HfScorer(model, tokenizer, name="odd", batch_size=4)
    items = _items()
    with caplog.at_level(logging.WARNING, logger="dnia.eval.scorers.hf.scorer"):
        got = scorer.score(items)
    assert any("plain passes" in r.message for r in caplog.records)
    assert scorer._fast is False
    for item, lp in zip(items, got):
        assert lp == pytest.approx(_plain(model, tokenizer, item.prompt), abs=1e-5)


def test_good_model_passes_verify(tiny_lm):
    model, tokenizer = tiny_lm
    scorer = HfScorer(model, tokenizer, name="tiny")
    scorer.score(_items())
    assert scorer._verified and scorer._fast


def test_letters_that_are_not_single_tokens_are_a_clear_error():
    tokenizer = train_tokenizer(vocab_size=257)  # the byte alphabet only: " A" is two tokens
    model = build_tiny_gpt2(tokenizer)
    with pytest.raises(DniaError, match=r"hf:bytes-only: the letter ' A' is 2 tokens") as info:
        HfScorer(model, tokenizer, name="bytes-only")
    assert "single token" in str(info.value) and "\n" not in str(info.value)


def test_load_from_folder_with_dtypes(tiny_lm_folder, tiny_lm):
    ref = load_scorer(f"hf:{tiny_lm_folder}", dtype="float32")
    ident = ref.identity()
    assert ident["backend"] == "hf" and ident["dtype"] == "float32"
    assert ident["revision"].startswith("fingerprint:")
    assert len(ident["letter_token_ids"]) == 5
    items = _items()
    fp32 = ref.score(items)
    model, tokenizer = tiny_lm
    assert _flat(fp32) == pytest.approx(
        _flat([_plain(model, tokenizer, i.prompt) for i in items]), abs=1e-5
    )
    bf16 = load_scorer(f"hf:{tiny_lm_folder}", dtype="bfloat16", batch_size=4)
    assert next(bf16.model.parameters()).dtype == torch.bfloat16
    assert bf16.identity()["dtype"] == "bfloat16"
    low = bf16.score(items)
    assert all(math.isfinite(x) for lp in low for x in lp)
    assert max(abs(a - b) for x, y in zip(fp32, low) for a, b in zip(x, y)) < 0.5
    with pytest.raises(DniaError, match="dtype must be one of"):
        load_scorer(f"hf:{tiny_lm_folder}", dtype="int8")
    with pytest.raises(DniaError, match="batch_size"):
        load_scorer(f"hf:{tiny_lm_folder}", batch_size=0)


def test_weights_load_on_the_first_prompt_only(tiny_lm_folder, tiny_lm):
    scorer = load_scorer(f"hf:{tiny_lm_folder}")
    ident = scorer.identity()
    assert not scorer.loaded  # the identity (results cache key) needs no weights
    assert scorer.score([]) == [] and not scorer.loaded
    got = scorer.score(_items()[:2])
    assert scorer.loaded and ident == scorer.identity()
    model, tokenizer = tiny_lm
    assert _flat(got) == pytest.approx(
        _flat([_plain(model, tokenizer, i.prompt) for i in _items()[:2]]), abs=1e-5
    )
    gen = load_generator(f"hf:{tiny_lm_folder}")
    assert gen.identity()["dtype"] == "float32" and not gen.loaded
    assert gen.generate([]) == [] and not gen.loaded
    assert gen.generate(["go straight and"], max_new_tokens=2) and gen.loaded


def test_a_model_that_is_not_a_causal_lm_fails_before_loading(tiny_lm_folder, tmp_path):
    import json
    import shutil

    folder = tmp_path / "not-causal"
    shutil.copytree(tiny_lm_folder, folder)
    config = json.loads((folder / "config.json").read_text())
    config["model_type"] = "vit"
    config.pop("architectures", None)
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(DniaError, match=r"'vit' model is not a causal language model") as info:
        load_scorer(f"hf:{folder}")
    assert "\n" not in str(info.value)


def test_missing_models_are_one_line_errors(tmp_path):
    with pytest.raises(DniaError, match="no such model folder"):
        load_scorer(f"hf:{tmp_path / 'nope'}")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DniaError, match=r"has no config\.json"):
        load_scorer(f"hf:{tmp_path / 'empty'}")
    # HF_HUB_OFFLINE=1 (tests/conftest.py): the Hub is not asked (tests/eval/scorers/test_hub_name.py)
    with pytest.raises(DniaError, match=r"no model folder .* is not in the local cache") as info:
        load_scorer("hf:nobody/no-such-model-here")
    assert "\n" not in str(info.value)


def test_cuda_asked_without_cuda_is_a_clear_error(tiny_lm_folder):
    if torch.cuda.is_available():
        pytest.skip("a CUDA device is present")
    with pytest.raises(DniaError, match="no CUDA device"):
        load_scorer(f"hf:{tiny_lm_folder}", device="cuda")


def test_generator_is_greedy_deterministic_and_batch_independent(tiny_lm_folder):
    gen = load_generator(f"hf:{tiny_lm_folder}", batch_size=3)
    assert isinstance(gen, HfGenerator)
    prompts = ["go straight and", "turn left at the library then", "um maybe"]
    a = gen.generate(prompts, system="You are a robot.", max_new_tokens=8)
    b = gen.generate(prompts, system="You are a robot.", max_new_tokens=8)
    assert a == b and len(a) == 3 and all(isinstance(t, str) and t for t in a)
    one_by_one = [
        gen.generate([p], system="You are a robot.", max_new_tokens=8)[0] for p in prompts
    ]
    assert one_by_one == a
    # Greedy: a shorter budget gives a prefix of the longer answer.
    short = gen.generate(prompts, system="You are a robot.", max_new_tokens=3)
    for s, full in zip(short, a):
        assert full.startswith(s.rstrip("\ufffd")) and len(s) < len(full)
    assert gen.identity()["decoding"] == "greedy"


def test_generator_takes_more_prompts_than_one_batch(tiny_lm_folder):
    """Seven prompts in batches of three: every prompt answered, in order, as alone."""
    gen = load_generator(f"hf:{tiny_lm_folder}", batch_size=3)
    prompts = [f"go straight {i} and then" if i % 2 else f"turn left {i}" for i in range(7)]
    got = gen.generate(prompts, max_new_tokens=6)
    assert len(got) == 7
    assert got == [gen.generate([p], max_new_tokens=6)[0] for p in prompts]


def test_generator_uses_the_chat_template(tiny_lm_folder):
    gen = load_generator(f"hf:{tiny_lm_folder}")
    assert gen.render("hi", "sys") == "sys\n\nhi"
    gen.tokenizer.chat_template = (
        "{% for m in messages %}<{{ m['role'] }}>{{ m['content'] }}\n{% endfor %}"
        "{% if add_generation_prompt %}<assistant>{% endif %}"
    )
    try:
        assert gen.render("hi", "sys") == "<system>sys\n<user>hi\n<assistant>"
        assert gen.identity()["chat_template_sha256"]
        assert len(gen.generate(["hi"], system="sys", max_new_tokens=4)) == 1
    finally:
        gen.tokenizer.chat_template = None


def test_a_prompt_longer_than_the_context_is_a_clear_error(tiny_lm):
    model, tokenizer = tiny_lm
    scorer = HfScorer(model, tokenizer, name="tiny")
    long = PromptItem("LU_009", "transcript", "go straight " * 3000 + "Answer:")
    with pytest.raises(DniaError, match=r"prompt of LU_009 \(transcript\) is \d+ tokens, longer"):
        scorer.score([long])


def test_batches_are_packed_at_the_least_cost_of_padding_and_passes():
    from dnia.eval.scorers.hf.fast.tree_passes import pack_batches

    def cost(batches, lengths, pass_tokens):
        return sum(pass_tokens + lengths[b[0]] * len(b) for b in batches)

    lengths = [300, 299, 298, 250, 249, 100, 100, 100, 100, 100, 99, 40, 12]
    for pass_tokens in (0, 25, 200):
        batches = pack_batches(lengths, batch_size=4, pass_tokens=pass_tokens)
        assert [p for b in batches for p in b] == list(range(len(lengths)))
        assert all(len(b) <= 4 for b in batches)
        splits = (  # every split of the sorted items into consecutive batches
            _split(len(lengths), cuts)
            for k in range(len(lengths))
            for cuts in combinations(range(1, len(lengths)), k)
        )
        cheapest = min(
            cost(split, lengths, pass_tokens) for split in splits if all(len(b) <= 4 for b in split)
        )
        assert cost(batches, lengths, pass_tokens) == cheapest
    free = pack_batches(lengths, batch_size=4, pass_tokens=0)  # passes free: no padding
    assert all(len({lengths[p] for p in b}) == 1 for b in free)
    assert pack_batches([100, 100, 100, 100, 99], batch_size=4) == [[0, 1, 2, 3], [4]]
    assert pack_batches([5, 5, 5], batch_size=1) == [[0], [1], [2]]
    assert pack_batches([5, 5, 5], batch_size=8) == [[0, 1, 2]]
    assert pack_batches([], batch_size=8) == []


def _split(n: int, cuts: tuple[int, ...]) -> list[list[int]]:
    edges = [0, *cuts, n]
    return [list(range(a, b)) for a, b in pairwise(edges)]


def _reasoning_prompts(n: int) -> list[str]:
    """The paper's generation prompts (system prompt apart) for the sample's first clips."""
    from dnia.eval.reasoning import generation_prompt
    from dnia.paths import sample_root
    from dnia.root import open_root

    records = open_root(sample_root()).records()[:n]
    return [generation_prompt(r.transcription) for r in records]


def _plain_generate(gen, prompts, system, max_new_tokens):
    """transformers ``generate()`` one prompt at a time, greedy, nothing of dnia's (its own
    SDPA attention, its own cache)."""
    import torch

    from dnia.eval.scorers.hf.fast.grouped_attention import stock_attention

    out = []
    for p in prompts:
        ids = gen.tokenizer(gen.render(p, system), return_tensors="pt")["input_ids"]
        with torch.inference_mode(), stock_attention(gen.model):
            g = gen.model.generate(
                input_ids=ids,
                attention_mask=torch.ones_like(ids),
                do_sample=False,
                max_new_tokens=max_new_tokens,
                pad_token_id=gen.tokenizer.eos_token_id,
            )
        out.append(gen.tokenizer.decode(g[0, ids.shape[1] :], skip_special_tokens=True).strip())
    return out


def test_generation_after_a_cached_prefix_equals_plain_generate(tiny_lm_folder):
    """The reasoning prompts share their system prompt and example: computed once, and the
    answers are those of plain generate() one prompt at a time."""
    from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT

    gen = load_generator(f"hf:{tiny_lm_folder}", batch_size=4)
    prompts = _reasoning_prompts(7)
    got = gen.generate(prompts, system=GENERATION_SYSTEM_PROMPT, max_new_tokens=12)
    assert got == _plain_generate(gen, prompts, GENERATION_SYSTEM_PROMPT, 12)
    prefix, _ = gen._gen_prefix
    assert len(prefix) > 100  # the system prompt and the in-context example


@pytest.mark.slow
def test_smollm2_reasonings_after_a_cached_prefix_equal_plain_generate(
    smollm2_folder, one_torch_thread
):
    from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT

    gen = load_generator(f"hf:{smollm2_folder}", batch_size=4)
    prompts = _reasoning_prompts(5)
    assert gen.generate(
        prompts, system=GENERATION_SYSTEM_PROMPT, max_new_tokens=24
    ) == _plain_generate(gen, prompts, GENERATION_SYSTEM_PROMPT, 24)


def test_answers_that_end_leave_the_batch_and_the_rest_equal_plain_generate(
    tiny_lm_folder, monkeypatch
):
    """Rounds of a few tokens: the rows whose answer ended leave the batch, the others go on
    from their cache, and every answer is plain generate()'s one prompt at a time."""
    from collections import Counter

    import torch

    from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT
    from dnia.eval.scorers.hf import generator as hf

    gen = load_generator(f"hf:{tiny_lm_folder}", batch_size=4)
    prompts = _reasoning_prompts(7)
    gen.load()
    tok = gen.tokenizer
    first = []
    for p in prompts:  # the random model's own tokens: one of them is made its end token
        ids = tok(gen.render(p, GENERATION_SYSTEM_PROMPT), return_tensors="pt")["input_ids"]
        with torch.inference_mode():
            g = gen.model.generate(input_ids=ids, do_sample=False, max_new_tokens=30)
        first.append(g[0, ids.shape[1] :].tolist())
    counts = Counter(t for row in first for t in set(row))
    stop = next(t for t, n in counts.most_common() if 1 < n < len(prompts))
    ends = [row.index(stop) if stop in row else None for row in first]
    assert len({e for e in ends if e is not None}) > 1  # answers end at different tokens
    gen.model.generation_config.eos_token_id = stop
    monkeypatch.setattr(hf, "ROUND_TOKENS", 4)
    rows = []
    real = gen.model.generate

    def counted(**kwargs):
        rows.append(kwargs["input_ids"].shape[0])
        return real(**kwargs)

    monkeypatch.setattr(gen.model, "generate", counted)
    got = gen.generate(prompts, system=GENERATION_SYSTEM_PROMPT, max_new_tokens=30)
    monkeypatch.undo()
    assert got == _plain_generate(gen, prompts, GENERATION_SYSTEM_PROMPT, 30)
    assert rows[0] == 4 and min(rows) < 4  # rows left the first batch between rounds


def _tokens_run(model):
    """A list that grows by the number of input tokens of every forward pass of ``model``."""
    seen: list[int] = []

    def hook(_module, args, kwargs):
        ids = kwargs.get("input_ids", args[0] if args else None)
        seen.append(int(ids.numel()))

    model.register_forward_pre_hook(hook, with_kwargs=True)
    return seen


def test_a_remembered_prefix_is_not_computed_again_for_a_lone_prompt(tiny_lm):
    """A prompt alone in its call (a decider's one new clip) starts after a kept run of tokens
    it begins with: only its own tokens are computed, and its log-probs equal a plain pass."""
    model, tokenizer = tiny_lm
    scorer = HfScorer(model, tokenizer, name="tiny", verify=False)
    prefix_ids = scorer.encode(PREFIX.rstrip())
    scorer.remember_prefix(prefix_ids)
    seen = _tokens_run(model)
    for item in _items()[:4]:
        seen.clear()
        (got,) = scorer.score([item])
        assert sum(seen) == len(scorer.encode(item.prompt)) - len(prefix_ids)
        assert got == pytest.approx(_plain(model, tokenizer, item.prompt), abs=1e-5)
    # A call's shared run that extends the kept one is computed from where the kept one ends.
    seen.clear()
    pair = _items(suffixes=["Human: go left. Answer:", "Human: go right. Answer:"])
    got = scorer.score(pair)
    whole = sum(len(scorer.encode(i.prompt)) for i in pair)
    assert sum(seen) < whole - 2 * len(prefix_ids) + 10
    for item, lp in zip(pair, got):
        assert lp == pytest.approx(_plain(model, tokenizer, item.prompt), abs=1e-5)
    # Forgotten, the lone prompt is computed whole again.
    scorer.forget_prefixes()
    seen.clear()
    scorer.score(_items()[:1])
    assert sum(seen) == len(scorer.encode(_items()[0].prompt))


def test_a_batch_of_prompts_prints_no_tokenizer_notice(tiny_lm_folder):
    """Generating in batches pads ids the fast tokenizer made, deliberately: transformers'
    "You're using a ...TokenizerFast ... the `__call__` method is faster" notice must not
    reach a user's terminal (it did, once per process, on `dnia options`).  In a process
    of its own: transformers' log handler keeps the stderr it first saw."""
    import subprocess
    import sys

    code = (
        "import sys\n"
        "from dnia.eval.scorers import load_generator\n"
        f"gen = load_generator({f'hf:{tiny_lm_folder}'!r}, batch_size=3)\n"
        "assert type(gen.tokenizer).__name__.endswith('Fast')\n"
        "gen.generate(['go straight and', 'turn left at the library then'], max_new_tokens=4)\n"
        "print('generated', file=sys.stderr)\n"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0 and "generated" in res.stderr, res.stderr
    assert "You're using a" not in res.stderr and "__call__" not in res.stderr, res.stderr
