"""glibc's allocator keeps freed memory once an hf: model is loaded on the CPU.

Each case runs in a fresh interpreter: the setting belongs to the whole
process, and this one may already have it.
"""

from __future__ import annotations

import os
import platform
import subprocess
import sys
from pathlib import Path

import pytest

pytest.importorskip("torch", reason="the hf: backend needs torch")
if platform.libc_ver()[0] != "glibc":
    pytest.skip("the setting is glibc's (this C library is not)", allow_module_level=True)

REPO = Path(__file__).resolve().parents[3]

#: Page faults of five 64 MiB tensors made and freed, after four made and freed first.
FAULTS = """
import resource, torch
{setup}
n = 64 << 18  # float32 values in 64 MiB
for _ in range(4):
    x = torch.ones(n); del x
before = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
for _ in range(5):
    x = torch.ones(n); del x
print(resource.getrusage(resource.RUSAGE_SELF).ru_minflt - before)
"""

LOAD = """
from dnia.eval.scorers.hf.loading import load_weights
load_weights("tiny", {folder!r}, device="cpu")
"""

#: 5 x 64 MiB of 4 KiB pages, each faulted in again where the blocks go back to the system.
PAGES = 5 * (64 << 20) // 4096


def _faults(setup: str, **env: str) -> int:
    run = subprocess.run(
        [sys.executable, "-c", FAULTS.format(setup=setup)],
        capture_output=True,
        text=True,
        cwd=REPO,
        env={**os.environ, **env},
        timeout=300,
    )
    assert run.returncode == 0, run.stderr
    return int(run.stdout.split()[-1])


def test_glibc_gives_freed_blocks_back_by_default():
    assert _faults("") > 0.9 * PAGES


@pytest.mark.slow
def test_loading_weights_on_the_cpu_keeps_freed_memory(tiny_lm_folder):
    assert _faults(LOAD.format(folder=str(tiny_lm_folder))) < 0.02 * PAGES


@pytest.mark.slow
def test_the_environment_turns_it_off(tiny_lm_folder):
    setup = LOAD.format(folder=str(tiny_lm_folder)) + (
        "from dnia.eval.scorers.hf.fast.cpu_memory import keep_freed_memory\n"
        "assert keep_freed_memory() is False\n"
    )
    assert _faults(setup, DNIA_KEEP_FREED_MEMORY="0") > 0.9 * PAGES
