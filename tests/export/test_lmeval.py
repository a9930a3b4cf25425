"""The lm-eval task folder, run by lm-eval's own CLI offline on a tiny model built here."""

from __future__ import annotations

import glob
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from dnia import load_dataset
from dnia.export import export
from tests.loader.derived import write_derived

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")


class _FunctionTag(yaml.SafeLoader):
    """Reads lm-eval's ``!function`` tag as a plain string."""


_FunctionTag.add_constructor("!function", lambda loader, node: loader.construct_scalar(node))


def _tiny_model(folder: Path, texts: list[str]) -> Path:
    """A random 1-layer GPT-2 and a byte-level BPE tokenizer trained on ``texts``."""
    import torch
    from tokenizers import Tokenizer, decoders, models, pre_tokenizers, trainers
    from transformers import GPT2Config, GPT2LMHeadModel, PreTrainedTokenizerFast

    torch.manual_seed(0)
    tok = Tokenizer(models.BPE())
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(
        vocab_size=600,
        special_tokens=["<|endoftext|>"],
        initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
    )
    tok.train_from_iterator(texts, trainer)
    fast = PreTrainedTokenizerFast(
        tokenizer_object=tok,
        eos_token="<|endoftext|>",
        bos_token="<|endoftext|>",
        unk_token="<|endoftext|>",
    )
    fast.save_pretrained(folder)
    config = GPT2Config(
        vocab_size=len(fast),
        n_positions=2048,
        n_embd=32,
        n_layer=1,
        n_head=2,
        bos_token_id=0,
        eos_token_id=0,
    )
    GPT2LMHeadModel(config).save_pretrained(folder)
    return folder


def _loglikelihood(model, tok, context: str, continuation: str) -> float:
    """log p(continuation | context), tokenised as lm-eval's HF model does."""
    import torch

    whole = tok.encode(context + continuation)
    ctx = tok.encode(context)
    cont = whole[len(ctx) :]
    with torch.no_grad():
        logits = model(torch.tensor([whole[:-1]])).logits[0].log_softmax(-1)
    return float(sum(logits[len(ctx) - 1 + i, t] for i, t in enumerate(cont)))


@pytest.mark.slow
def test_lm_eval_runs_the_exported_tasks_offline(early_copy: Path, tmp_path: Path) -> None:
    pytest.importorskip("lm_eval")
    transformers = pytest.importorskip("transformers")
    write_derived(early_copy)
    out = tmp_path / "tasks"
    export(early_copy, "lm-eval", out, modes=["transcript", "cues-noreason"])
    task_yaml = yaml.load((out / "dnia_transcript_lu.yaml").read_text(), Loader=_FunctionTag)
    assert task_yaml["output_type"] == "multiple_choice"
    assert task_yaml["doc_to_choice"] == ["A", "B", "C", "D", "E"]

    prompts = load_dataset(early_copy, "prompts", split="train")
    model_dir = _tiny_model(tmp_path / "tiny", prompts["prompt"])
    cli = shutil.which("lm-eval", path=str(Path(sys.executable).parent))
    assert cli, "lm-eval's console script is not installed beside this python"
    env = dict(os.environ, HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", TRANSFORMERS_OFFLINE="1")
    env.update(OMP_NUM_THREADS="1", HF_HOME=str(tmp_path / "hf-home"))
    results = tmp_path / "results"
    # The command the export's README gives, plus offline/CPU settings.
    proc = subprocess.run(
        [cli, "run", "--model", "hf", "--model_args", f"pretrained={model_dir},dtype=float32",
         "--tasks", "dnia_transcript,dnia_cues_noreason", "--include_path", str(out),
         "--device", "cpu", "--batch_size", "8", "--output_path", str(results), "--log_samples"],
        cwd=tmp_path, env=env, capture_output=True, text=True, timeout=600,
    )  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-4000:]
    summary = json.loads(
        Path(glob.glob(f"{results}/**/results_*.json", recursive=True)[0]).read_text()
    )
    res = summary["results"]
    for group in ("dnia_transcript", "dnia_cues_noreason"):
        assert {f"{group}_lu", f"{group}_vu"} <= set(summary["group_subtasks"][group])

    by_key = {(r["clip_id"], r["mode"]): r for r in prompts}
    model = transformers.AutoModelForCausalLM.from_pretrained(model_dir).eval()
    tok = transformers.AutoTokenizer.from_pretrained(model_dir)
    checked = 0
    for group, mode in (("dnia_transcript", "transcript"), ("dnia_cues_noreason", "cues-noreason")):
        hits = []
        for kind in ("lu", "vu"):
            path = glob.glob(f"{results}/**/samples_{group}_{kind}_*.jsonl", recursive=True)[0]
            samples = [json.loads(line) for line in Path(path).read_text().splitlines()]
            sub = []
            for s in samples:
                row = by_key[(s["doc"]["clip_id"], mode)]
                args = [s["arguments"][f"gen_args_{i}"] for i in range(5)]
                # lm-eval scores the paper's prompt followed by " A" .. " E".
                assert [a["arg_0"] for a in args] == [row["prompt"]] * 5
                assert [a["arg_1"] for a in args] == [" A", " B", " C", " D", " E"]
                lls = [float(r[0]) for r in s["filtered_resps"]]
                if checked < 3:
                    mine = [_loglikelihood(model, tok, row["prompt"], f" {x}") for x in "ABCDE"]
                    assert mine == pytest.approx(lls, abs=1e-4)
                    checked += 1
                pick = max(range(5), key=lls.__getitem__)
                assert s["acc"] == float(pick == row["label"])
                sub.append(s["acc"])
            assert res[f"{group}_{kind}"]["acc,none"] == pytest.approx(sum(sub) / len(sub))
            hits += sub
        # The group's acc is the winning rate over every clip.
        assert res[group]["acc,none"] == pytest.approx(sum(hits) / len(hits))
    n_cue_clips = sum(1 for r in prompts if r["mode"] == "cues-noreason")
    assert n_cue_clips == 3
