"""Parity with lm-evaluation-harness: the same prompts and model give the same five
log-probabilities (lm-eval's hf model, the multiple_choice task scripts/bench_eval.py writes and runs)."""

from __future__ import annotations

from pathlib import Path

import pytest

from dnia.eval.scorers import load_scorer
from dnia.sources import read_annotation
from tests.synth import load_script

#: The benchmark's lm-eval task: the same folder the bench times lm-eval on.
BENCH = load_script("bench_eval")
write_task = BENCH.write_task


def lmeval_logprobs(model_folder: Path, task_folder: Path, n: int, batch_size: int = 1):
    """lm-eval's five log-likelihoods per document, in document order (the bench's run)."""
    logprobs, *_timings = BENCH.run_lmeval(str(model_folder), task_folder, n, batch_size, threads=1)
    return logprobs


@pytest.mark.slow
def test_our_logprobs_equal_lm_eval(smollm2_folder, shared_dnia, tmp_path, one_torch_thread):
    pytest.importorskip("lm_eval", reason="lm-eval (pip install 'lm-eval[hf]') is not installed")
    from dnia.prompting.prompts import build_prompts

    records = read_annotation(shared_dnia / "annotation.csv")
    sample = records[3::71]  # 7 clips across LU and VU
    items = build_prompts(sample, "transcript")
    ours = load_scorer(f"hf:{smollm2_folder}", batch_size=4).score(items)
    theirs = lmeval_logprobs(
        smollm2_folder,
        write_task(tmp_path / "task", [i.prompt for i in items], [r.label for r in sample]),
        len(items),
    )
    delta = max(abs(a - b) for x, y in zip(ours, theirs) for a, b in zip(x, y))
    assert delta < 1e-3, f"max |delta log-prob| = {delta}"
    picks = [max(range(5), key=lambda i: lp[i]) for lp in ours]
    assert picks == [max(range(5), key=lambda i: lp[i]) for lp in theirs]
