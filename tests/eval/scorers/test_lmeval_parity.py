"""Parity with lm-evaluation-harness: the same prompts and model give the same five
log-probabilities (lm-eval's hf model, a multiple_choice task written here)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from dnia.eval.scorers import load_scorer
from dnia.sources import read_annotation
from dnia.vocabulary import LETTERS

TASK = "dnia_parity"


def write_task(folder: Path, prompts: list[str], labels: list[int]) -> Path:
    """An lm-eval task folder: a JSONL of prompts and a YAML multiple_choice task over A..E.

    context = the prompt, choices ``A``..``E``, target delimiter ``" "``: lm-eval
    scores the continuation ``" A"`` .. ``" E"`` after the prompt.
    """
    folder.mkdir(parents=True, exist_ok=True)
    data = folder / "items.jsonl"
    with data.open("w", encoding="utf-8") as fh:
        for prompt, label in zip(prompts, labels):
            fh.write(json.dumps({"prompt": prompt, "label": label}) + "\n")
    choices = ", ".join(f'"{c}"' for c in LETTERS)
    (folder / f"{TASK}.yaml").write_text(
        f"task: {TASK}\n"
        "dataset_path: json\n"
        "dataset_kwargs:\n"
        "  data_files:\n"
        f"    test: {data}\n"
        f"  cache_dir: {folder / 'hf-datasets'}\n"
        "test_split: test\n"
        "output_type: multiple_choice\n"
        "doc_to_text: prompt\n"
        f"doc_to_choice: [{choices}]\n"
        "doc_to_target: label\n"
        'target_delimiter: " "\n'
        "metric_list:\n"
        "  - metric: acc\n"
        "    aggregation: mean\n"
        "    higher_is_better: true\n",
        encoding="utf-8",
    )
    return folder


def lmeval_logprobs(model_folder: Path, task_folder: Path, n: int, batch_size: int = 1):
    """lm-eval's five log-likelihoods per document, in document order."""
    import lm_eval
    from lm_eval.tasks import TaskManager

    results = lm_eval.simple_evaluate(
        model="hf",
        model_args=f"pretrained={model_folder},dtype=float32",
        tasks=[TASK],
        task_manager=TaskManager(include_path=str(task_folder)),
        log_samples=True,
        batch_size=batch_size,
        device="cpu",
    )
    samples = sorted(results["samples"][TASK], key=lambda s: s["doc_id"])
    assert [s["doc_id"] for s in samples] == list(range(n))
    return [[float(r[0][0]) for r in s["resps"]] for s in samples]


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
