"""Kill ``dnia eval`` midway against the openai test server (with faults), resume, and
compare with an uninterrupted run; the API key is in nothing written."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest

from dnia.eval.results import read_rows, results_files
from dnia.eval.scorers.hf.scorer import HfScorer
from tests.eval.kill import kill_when_written
from tests.eval.scorers.openai_server import FakeOpenAI
from tests.synth import REPO

pytest.importorskip("torch", reason="the test server serves a local torch model")

SECRET = "sk-test-resume-SECRET-9f8e7d6c5b4a"
N = 96


def _rows(out: Path) -> list[dict]:
    return [row for path in results_files(out) for row in read_rows(path)]


def _no_secret_under(folder: Path) -> None:
    for path in folder.rglob("*"):
        if path.is_file():
            assert SECRET.encode() not in path.read_bytes(), f"the API key leaked into {path}"


@pytest.mark.slow
def test_kill_dnia_eval_against_the_server_and_resume(tiny_lm, shared_dnia, tmp_path):
    model, tokenizer = tiny_lm
    local = HfScorer(model, tokenizer, name="tiny")
    env = {
        **os.environ,
        "OMP_NUM_THREADS": "1",
        "OPENAI_API_KEY": SECRET,
        "DNIA_CACHE_DIR": str(tmp_path / "cache"),
    }
    env.pop("OPENAI_BASE_URL", None)
    with FakeOpenAI(local, api_key=SECRET, retry_after="0") as srv:
        cmd = [
            sys.executable, "-m", "dnia.cli", "eval", str(shared_dnia),
            "--model", "openai:tiny", "--base-url", srv.base_url, "--limit-total", str(N),
            "--option", "concurrency=3", "--option", "backoff=0.01",
            "--no-report", "--no-progress",
        ]  # fmt: skip
        whole = subprocess.run(
            [*cmd, "--out", str(tmp_path / "whole")], env=env, cwd=REPO, capture_output=True
        )
        assert whole.returncode == 0, whole.stderr.decode()
        expected = {r["clip_id"]: r for r in _rows(tmp_path / "whole")}
        assert len(expected) == N

        # The interrupted run meets faults too: they are retried, never recorded twice.
        srv.state.faults[:] = ["429", None, "500", "drop", None, "reset"] * 4
        out = tmp_path / "killed"
        proc = subprocess.Popen(
            [*cmd, "--out", str(out)], env=env, cwd=REPO,
            stdout=subprocess.PIPE, stderr=subprocess.PIPE,
        )  # fmt: skip
        path = kill_when_written(proc, out, 32)
        killed_out, killed_err = proc.communicate()
        assert path is not None, "the run finished before it could be killed"
        partial = len(read_rows(path))
        assert 32 <= partial < N
        resumed = subprocess.run([*cmd, "--out", str(out)], env=env, cwd=REPO, capture_output=True)
        assert resumed.returncode == 0, resumed.stderr.decode()
    got = _rows(out)
    assert len(got) == N and len({r["clip_id"] for r in got}) == N
    for r in got:
        e = expected[r["clip_id"]]
        assert r["prompt_sha256"] == e["prompt_sha256"] and r["pick"] == e["pick"]
        assert r["logprobs"] == pytest.approx(e["logprobs"], abs=1e-6)
    for stream in (whole.stdout, whole.stderr, killed_out, killed_err):
        assert SECRET.encode() not in stream
    assert SECRET.encode() not in resumed.stdout + resumed.stderr
    _no_secret_under(tmp_path)
