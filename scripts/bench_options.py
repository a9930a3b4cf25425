"""Benchmark stage 1 (``dnia options``): seconds a clip, beside plain greedy generation, in one run.

Usage::

    python scripts/bench_options.py [--clips 4] [--generator hf:smollm2] [--shape cue]

On the first ``--clips`` clips of the embedded sample (one batch of 4 by
default, as ``dnia options`` batches them), the paper's generation prompt
(with the clip's cue block for ``--shape cue``) is answered twice by the same
loaded model, interleaved:

``dnia``    :meth:`HfGenerator.generate_json`: greedy, constrained to the
            options' JSON schema (lm-format-enforcer), batched, the token cap
            of ``dnia options``; what the greedy attempt of ``dnia options``
            runs for every clip;
``plain``   the obvious alternative, :meth:`HfGenerator.generate`: the same
            model, prompts and batch, greedy with no constraint, capped at the
            tokens dnia's answers took (so both write about as much).

Printed: seconds a clip of each, new tokens a clip, and the ratio dnia / plain
(what the JSON constraint costs per clip); the README's "about 20 s a clip"
is the first figure.  A failed check's sampled retries (one clip at a time)
are not timed here.  The machine is shared: timings are noisy.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from dnia.eval.options.generate import clip_requests  # noqa: E402
from dnia.eval.options.schema import options_schema, token_budget  # noqa: E402
from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT  # noqa: E402
from dnia.eval.scorers import load_generator  # noqa: E402
from dnia.paths import sample_root  # noqa: E402
from dnia.root import open_root  # noqa: E402


def _new_tokens(generator, texts: list[str]) -> int:
    return sum(len(generator.tokenizer(t, add_special_tokens=False)["input_ids"]) for t in texts)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=4)
    ap.add_argument("--generator", default="hf:smollm2")
    ap.add_argument("--shape", choices=("cue", "no-cue"), default="cue")
    args = ap.parse_args()
    root = open_root(sample_root())
    records = root.records()[: args.clips]
    prompts = [p for _, p in clip_requests(root, records, args.shape)]
    schema = options_schema()
    generator = load_generator(args.generator)
    generator.load()
    t0 = time.perf_counter()
    answers = generator.generate_json(
        prompts, system=GENERATION_SYSTEM_PROMPT, schema=schema, max_new_tokens=token_budget(schema)
    )
    dnia_s = time.perf_counter() - t0
    cap = max(len(generator.tokenizer(a, add_special_tokens=False)["input_ids"]) for a in answers)
    t0 = time.perf_counter()
    plain = generator.generate(prompts, system=GENERATION_SYSTEM_PROMPT, max_new_tokens=cap)
    plain_s = time.perf_counter() - t0
    n = len(prompts)
    print(
        f"{args.generator}, {n} sample clips ({args.shape} prompt), batch {generator.batch_size}, "
        f"{os.cpu_count()} CPUs"
    )
    print(
        f"dnia (constrained JSON) {dnia_s / n:.1f} s a clip, "
        f"{_new_tokens(generator, answers) / n:.0f} new tokens a clip"
    )
    print(
        f"plain greedy generate   {plain_s / n:.1f} s a clip, "
        f"{_new_tokens(generator, plain) / n:.0f} new tokens a clip (cap {cap})"
    )
    print(f"dnia / plain: {dnia_s / plain_s:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
