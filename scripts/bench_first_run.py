"""Benchmark: a user's first run end to end, as processes: ``dnia eval`` against ``lm_eval``.

Both tools are started as a user starts them, each in its own process, so
the wall time holds everything a user waits for: Python and torch
imports, reading the model, set-up and scoring.

* dnia: ``dnia eval run ROOT --model hf:smollm2 --modes transcript --limit N
  --out NEW_FOLDER`` with a fresh ``DNIA_CACHE_DIR`` (its ``models/`` linked to
  the converted SmolLM2 folder, so the one-time GGUF conversion is not
  timed; nothing else kept: a first run), then once more with that cache kept
  (a later run: the verify verdict on disk) into another new folder;
* lm-eval: ``lm_eval run --model hf --model_args pretrained=FOLDER,dtype=float32
  --tasks dnia_transcript --include_path EXPORT --limit N --batch_size B``
  on the task folder of ``dnia export ROOT --format lm-eval`` (written once
  beforehand, not timed): the same prompts (the export's context is the
  paper's prompt, its ``--limit N`` the same first N clips of each LU/VU
  group), the same converted weights, float32.

Both run with the same ``OMP_NUM_THREADS`` and offline.  Printed: each wall
time, the items each scored, the largest |d log-prob| between the two and
the agreement of picks (dnia's results file against lm-eval's samples), and
the ratio.  The machine may be shared: run it when it is quiet, or read the
ratios of several runs.

Usage::

    python scripts/bench_first_run.py                       # ROOT ../shared/dnia, --limit 2
    python scripts/bench_first_run.py --limit 5 --lmeval-batch-size 8
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
DEFAULT_ROOT = REPO.parent / "shared" / "dnia"
BIN = Path(sys.executable).parent


def timed_process(cmd: list[str], env: dict[str, str], log: Path) -> float:
    """Run ``cmd`` to its end (output to ``log``); its wall seconds, or exit naming the log."""
    t0 = time.perf_counter()
    with log.open("w", encoding="utf-8") as fh:
        rc = subprocess.run(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT, check=False)
    wall = time.perf_counter() - t0
    if rc.returncode != 0:
        tail = log.read_text(encoding="utf-8", errors="replace").splitlines()[-5:]
        raise SystemExit(f"{cmd[0]} exited {rc.returncode} (log {log}):\n" + "\n".join(tail))
    return wall


def dnia_logprobs(out: Path) -> dict[str, list[float]]:
    """``clip_id -> log-probs A..E`` from the one results file ``dnia eval`` wrote in ``out``."""
    (results,) = (out / "results").glob("*.jsonl")
    rows = {}
    for line in results.read_text(encoding="utf-8").splitlines():
        rec = json.loads(line)
        if rec.get("mode", "transcript") == "transcript" and "logprobs" in rec:
            rows[rec["clip_id"]] = [float(x) for x in rec["logprobs"]]
    return rows


def lmeval_logprobs(out: Path) -> dict[str, list[float]]:
    """``clip_id -> log-probs A..E`` from lm-eval's ``--log_samples`` files in ``out``."""
    rows = {}
    for path in out.rglob("samples_*.jsonl"):
        for line in path.read_text(encoding="utf-8").splitlines():
            rec = json.loads(line)
            rows[rec["doc"]["clip_id"]] = [float(r[0][0]) for r in rec["resps"]]
    return rows


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--root", type=Path, default=DEFAULT_ROOT, help="the DNIA root")
    parser.add_argument("--limit", type=int, default=2, help="clips of each LU/VU group")
    parser.add_argument("--threads", type=int, default=int(os.environ.get("OMP_NUM_THREADS", 2)))
    parser.add_argument("--lmeval-batch-size", type=int, default=1, help="lm-eval's batch size")
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    sys.path.insert(0, str(REPO))
    from dnia.eval.scorers.hf import models

    folder = Path(models.resolve("smollm2").location)  # converted once, before any timing
    env = dict(os.environ, OMP_NUM_THREADS=str(args.threads), TOKENIZERS_PARALLELISM="false")
    env |= {"HF_HUB_OFFLINE": "1", "HF_DATASETS_OFFLINE": "1", "TRANSFORMERS_OFFLINE": "1"}
    with tempfile.TemporaryDirectory(prefix="dnia-first-run-") as tmp_name:
        tmp = Path(tmp_name)
        cache = tmp / "cache"
        cache.mkdir()
        (cache / "models").symlink_to(folder.parent, target_is_directory=True)
        env["DNIA_CACHE_DIR"] = str(cache)
        export = tmp / "lm-eval-task"
        dnia_cmd = [str(BIN / "dnia")]
        timed_process(
            [*dnia_cmd, "export", str(args.root), "--format", "lm-eval", "--out", str(export)],
            env,
            tmp / "export.log",
        )
        runs = {}
        for name in ("first", "second"):
            out = tmp / f"dnia-{name}"
            cmd = [*dnia_cmd, "eval", "run", str(args.root), "--model", "hf:smollm2"]
            cmd += ["--modes", "transcript", "--limit", str(args.limit), "--out", str(out)]
            runs[name] = timed_process(cmd, env, tmp / f"dnia-{name}.log")
            print(f"  dnia eval ({name} run) done: {runs[name]:.1f} s", flush=True)
        lm_out = tmp / "lm-eval-out"
        lm_cmd = [str(BIN / "lm_eval"), "run", "--model", "hf"]
        lm_cmd += ["--model_args", f"pretrained={folder},dtype=float32", "--device", "cpu"]
        lm_cmd += ["--tasks", "dnia_transcript", "--include_path", str(export)]
        lm_cmd += ["--limit", str(args.limit), "--batch_size", str(args.lmeval_batch_size)]
        lm_cmd += ["--output_path", str(lm_out), "--log_samples"]
        lm_wall = timed_process(lm_cmd, env, tmp / "lm-eval.log")
        print(f"  lm_eval done: {lm_wall:.1f} s", flush=True)
        ours, ref = dnia_logprobs(tmp / "dnia-first"), lmeval_logprobs(lm_out)
    report(args, runs, lm_wall, ours, ref)
    return 0


def report(args, runs: dict[str, float], lm_wall: float, ours, ref) -> None:
    """Both tools' walls, the prompts compared, and the ratios."""
    common = sorted(set(ours) & set(ref))
    if not common or len(common) != len(ours) or len(common) != len(ref):
        raise SystemExit(
            f"the tools scored different clips: dnia {sorted(ours)}, lm-eval {sorted(ref)}"
        )
    delta = max(abs(a - b) for c in common for a, b in zip(ours[c], ref[c]))
    agree = sum(
        max(range(5), key=ours[c].__getitem__) == max(range(5), key=ref[c].__getitem__)
        for c in common
    )
    print(f"{len(common)} prompts (--limit {args.limit}, transcript), threads {args.threads}, "
          f"load average {os.getloadavg()[0]:.2f} on {os.cpu_count()} CPUs")  # fmt: skip
    print(f"dnia eval, first run (no verdict kept):  {runs['first']:6.1f} s wall")
    print(f"dnia eval, second run (verdict kept):    {runs['second']:6.1f} s wall")
    print(f"lm_eval --batch_size {args.lmeval_batch_size}:                   {lm_wall:6.1f} s wall")
    print(f"max |d log-prob| {delta:.1e}, picks agree {agree}/{len(common)}")
    print(f"lm_eval / dnia: first run {lm_wall / runs['first']:.2f}x, "
          f"second run {lm_wall / runs['second']:.2f}x")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
