"""A new user's first run (an empty model cache, stderr not a terminal) shows no
transformers notices and no carriage-return progress bar."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from tests.synth import REPO

pytestmark = pytest.mark.slow  # converts SmolLM2's GGUF into a fresh cache (torch, transformers)


def test_the_first_hf_run_on_an_empty_cache_is_quiet(tmp_path):
    env = {**os.environ, "DNIA_CACHE_DIR": str(tmp_path / "cache"), "HF_HUB_OFFLINE": "1"}
    env.pop("DNIA_PROGRESS_QUIET_S", None)
    res = subprocess.run(
        [
            sys.executable,
            "-m",
            "dnia",
            "eval",
            str(REPO / "dnia" / "sample"),
            "--model",
            "hf:smollm2",
            "--modes",
            "transcript",
            "--limit",
            "1",
            "--out",
            str(tmp_path / "o"),
        ],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
        timeout=900,
    )
    assert res.returncode == 0, res.stderr
    assert (tmp_path / "cache").is_dir() and any((tmp_path / "cache").rglob("config.json"))
    assert "legacy" not in res.stderr and "LlamaTokenizer" not in res.stderr, res.stderr
    assert "\r" not in res.stderr, res.stderr[:500]
    assert "de-quantizing" not in res.stderr
