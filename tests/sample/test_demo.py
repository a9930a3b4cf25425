"""``dnia demo`` (what ``make demo`` runs) end to end on the embedded sample, in a
subprocess as a user runs it, with a tiny local model in place of SmolLM2 for speed."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from tests.eval.tiny_models import build_long_tiny
from tests.synth import REPO


def run_demo(*args: str) -> tuple[int, str]:
    env = {**os.environ, "HF_HUB_OFFLINE": "1", "OMP_NUM_THREADS": "1"}
    proc = subprocess.run(
        [sys.executable, "-m", "dnia.cli", "demo", *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        env=env,
        timeout=600,
    )
    return proc.returncode, proc.stdout + proc.stderr


@pytest.mark.slow
def test_demo_runs_every_step_and_a_second_run_reuses_them(tmp_path: Path) -> None:
    model = build_long_tiny(tmp_path / "tiny")
    out = tmp_path / "demo"
    rc, text = run_demo("--out", str(out), "--model", f"hf:{model}")
    assert rc == 0, text
    assert "Traceback" not in text
    # 1. the raw sample fails validation like the real release (headroom, clipping)
    assert "raw sample: 11 errors" in text and "audio.clipping" in text
    # 2. the normalised copy is clean
    assert "normalised copy: 0 errors, 0 warnings" in text
    assert "LU_004 +10.00 dB" in text  # the quiet clip, -12 dBFS to -2 dBFS
    # 3. the cue block of the VU clip beside its ground truth
    assert "Large pitch change:" in text and "Ground truth" in text
    assert 'Duration: "Exit the mail room" => [0.000,' in text
    # 4. the loader
    assert "uncertainty        0 (LU)" in text
    assert "clips     {'train': 10}" in text and "prompts   {'train': 80}" in text
    # 5. the evaluation of a baseline and the model, and its report
    assert "baseline:keyword: transcript: 10 items (10 scored)" in text
    assert f"hf:{model}: transcript: 10 items (10 scored)" in text
    # 6. the position-bias control: the rotations scored, the paper's order reused
    assert f"hf:{model} --permute cyclic: transcript: 40 items (30 scored)" in text
    assert "plain = the paper's option order; debiased" in text
    bias = text.split("[6/6]")[1]
    assert all(f" {g} " in bias for g in ("All", "VU", "LU"))
    report = out / "eval" / "report" / "report.md"
    assert report.is_file() and "position bias" in report.read_text().lower()
    first = report.read_bytes()

    rc, again = run_demo("--out", str(out), "--model", f"hf:{model}")
    assert rc == 0, again
    assert f"hf:{model}: transcript: 10 items (0 scored), cues-noreason: 10 items (0 scored)" in (
        again
    )
    assert f"hf:{model} --permute cyclic: transcript: 40 items (0 scored)" in again
    assert report.read_bytes() == first


def test_demo_no_model_evaluates_the_baseline_only(tmp_path: Path) -> None:
    rc, text = run_demo("--out", str(tmp_path / "demo"), "--no-model")
    assert rc == 0, text
    assert "baseline:keyword: transcript: 10 items (10 scored)" in text
    assert "hf:" not in text.split("[5/6]")[1]
    assert "baseline:keyword --permute cyclic: transcript: 40 items (30 scored)" in text
