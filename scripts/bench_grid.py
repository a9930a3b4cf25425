"""The ``--grid`` half of ``scripts/bench_eval.py``: the paper's whole grid of prompts.

For the clips ``--limit N`` keeps (N per LU/VU group of the real annotation),
every mode of :func:`dnia.eval.run.runner.grid_modes` (22: the three methods, the
cue ablation with and without reasoning, the attack pair, the threshold
study).  The release here has no audio, so each clip's cue blocks are built
from its real transcription: its sub-instructions
(:func:`dnia.cues.subinstructions.split_sub_instructions`) timed at 2.6
words per second, and a loudness and a pitch line drawn from a seeded
generator (a change at a time inside the clip, or none), one draw per
threshold setting of the study; the blocks have the release's lines and
lengths, which is what the token counts and times depend on.  The
reasonings are generated once with ``--generator`` (the paper's generation
prompts, cached in ``--cache-dir``) and shared by both tools, so generation
is not in the ratio.  ``--generator template`` writes them from a template
instead (no model, seconds instead of minutes on a CPU: about
``max_new_tokens`` tokens of text per clip and mode, different for each),
for profiling the scorer where the generated ones are not cached yet; the
prompts then have the grid's shape but not its exact lengths.
"""

from __future__ import annotations

import random
from collections.abc import Sequence
from typing import Any

#: Words per second of the synthetic timings.
WORDS_PER_S = 2.6


def cue_text(record: Any, seed: int) -> str:
    """A cue block for ``record``'s transcription (module docstring)."""
    from dnia.cues.subinstructions import split_sub_instructions
    from dnia.cues.text import duration_line, loudness_line, pitch_line

    rng = random.Random(f"{record.clip_id}-{seed}")
    pieces = split_sub_instructions(record.transcription)
    lines, t = [], 0.0
    spans = []
    for piece in pieces:
        d = max(len(piece.split()), 1) / WORDS_PER_S
        spans.append((piece, t, t + d))
        t += d
    loud = round(rng.uniform(0.5, t), 3) if rng.random() < 0.6 else None
    pitch = round(rng.uniform(0.5, t), 3) if rng.random() < 0.4 else None
    lines.append(loudness_line(loud))
    lines.append(pitch_line(pitch))
    lines += [duration_line(p, a, b) for p, a, b in spans]
    return "\n".join(lines)


def template_reasoning(record: Any, mode: str, max_new_tokens: int) -> str:
    """A stand-in reasoning of about ``max_new_tokens`` tokens for ``record`` in ``mode``."""
    rng = random.Random(f"{record.clip_id}-{mode}")
    words = record.transcription.split() or ["the", "instruction"]
    out = [f"In {mode} the speaker of {record.clip_id}"]
    while sum(len(w) for w in out) < 3.5 * max_new_tokens:
        out.append(rng.choice(["hesitates", "says", "stresses", "then", "so", "maybe"]))
        out.append(rng.choice(words))
    return " ".join(out) + "."


def grid_items(records: Sequence[Any], generator: Any, cache_dir: str, max_new_tokens: int):
    """Every grid mode's prompts of ``records``, reasonings from ``generator`` (cached)."""
    from dnia.eval import attack
    from dnia.eval import reasoning as reasoning_mod
    from dnia.eval.run.runner import grid_modes
    from dnia.prompting.destination import destination
    from dnia.prompting.prompts import build_prompts

    modes = grid_modes()
    items = []
    for mode in modes:
        seed = 0 if mode.thresholds is None else int(1000 * sum(mode.thresholds))
        texts = {r.clip_id: cue_text(r, seed) for r in records} if mode.has_cues else None
        paraphrases = None
        if mode.attack:
            paraphrases = attack.rule_attack(attack.attack_requests(records, texts))
        reasonings = None
        if mode.reasoning and generator is None:
            reasonings = {
                r.clip_id: template_reasoning(r, mode.name, max_new_tokens) for r in records
            }
        elif mode.reasoning:
            found = reasoning_mod.generate_reasonings(
                reasoning_mod.reasoning_requests(records, mode, texts, paraphrases),
                generator,
                goals={r.clip_id: destination(r.transcription) for r in records},
                cache_dir=cache_dir,
                max_new_tokens=max_new_tokens,
                desc=f"reasoning {mode.name}",
            )
            reasonings = {c: x.text for c, x in found.items()}
        items += build_prompts(
            records, [mode], cue_texts=texts, reasonings=reasonings, attack=paraphrases
        )
    return modes, items


def tree_arithmetic(costs, seqs: Sequence[Sequence[int]]) -> tuple[float, float, int]:
    """FLOP of lm-eval (every token of every prompt, logits everywhere) and of dnia's prefix
    tree (each shared run once, logits at the last position), and the tokens dnia computes.

    ``costs``: ``bench_eval.decoder_costs(config)``.
    """
    from dnia.eval.scorers.hf.fast.prefix_tree import build_tree, computed_tokens

    per_token, head, attention = costs
    lm = sum(len(s) * (per_token + head) + attention(0, len(s)) for s in seqs)
    tree = build_tree(seqs)
    ours = 0.0
    for node in tree.walk():
        for i in node.leaves:
            n = len(seqs[i])
            ours += (n - node.depth) * per_token + attention(node.depth, n) + head
        for child in node.children:
            ours += (child.depth - node.depth) * per_token + attention(node.depth, child.depth)
    return lm, ours, computed_tokens(tree, seqs)


def generation_comparison(generator: Any, records: Sequence[Any], max_new_tokens: int) -> str:
    """The reasoning stage's generation, dnia's (batched, the shared prefix cached once)
    against plain transformers ``generate()`` one prompt at a time, on ``records``' prompts
    of the paper's "with cue" generation shape; the line to print."""
    import time

    import torch

    from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT, generation_prompt
    from dnia.eval.scorers.hf.fast.grouped_attention import stock_attention

    prompts = [generation_prompt(r.transcription, cue_block=cue_text(r, 0)) for r in records]
    generator.load()
    generator.forget_generation_prefix()
    t0 = time.perf_counter()
    ours = generator.generate(
        prompts, system=GENERATION_SYSTEM_PROMPT, max_new_tokens=max_new_tokens
    )
    ours_s = time.perf_counter() - t0
    tok, model = generator.tokenizer, generator.model
    plain = []
    t0 = time.perf_counter()
    for p in prompts:
        ids = tok(generator.render(p, GENERATION_SYSTEM_PROMPT), return_tensors="pt")["input_ids"]
        with torch.inference_mode(), stock_attention(model):
            g = model.generate(
                input_ids=ids,
                attention_mask=torch.ones_like(ids),
                do_sample=False,
                max_new_tokens=max_new_tokens,
                pad_token_id=tok.eos_token_id,
            )
        plain.append(tok.decode(g[0, ids.shape[1] :], skip_special_tokens=True).strip())
    plain_s = time.perf_counter() - t0
    same = sum(a == b for a, b in zip(ours, plain))
    return (
        f"generation ({len(prompts)} reasoning prompts, up to {max_new_tokens} new tokens): "
        f"one-at-a-time generate() {plain_s:.1f} s, dnia batched with the shared prefix cached "
        f"{ours_s:.1f} s: {plain_s / ours_s:.2f}x, identical answers {same}/{len(prompts)}"
    )
