"""Crash safety: SIGKILL ``dnia normalise --in-place`` at random moments, then re-run."""

from __future__ import annotations

import os
import random
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dnia.fsutil import TMP_PREFIX
from dnia.normalise import normalise_root
from tests.audio.conftest import build_root, clipped, quiet, tree_bytes

TRIALS = 24
SEED = 20240917


def make_root(base: Path) -> Path:
    clips = {f"LU_{i:03d}.wav": (quiet(1.0, -14 + i, seed=i), 16000, "PCM_16") for i in range(10)}
    clips["VU_001.wav"] = (clipped(0.5), 16000, "PCM_16")
    clips["VU_002.flac"] = (quiet(0.5, -8.0, seed=20), 16000, "PCM_16")
    clips["VU_003.wav"] = (quiet(0.5, -3.0, seed=21), 16000, "FLOAT")
    clips["VU_004.wav"] = (quiet(0.5, -2.0, seed=22), 16000, "PCM_16")  # already at target
    clips["VU_005.wav"] = (np.zeros(8000), 16000, "PCM_16")  # silent: left as is
    return build_root(base, clips)


def command(root: Path) -> list[str]:
    return [sys.executable, "-m", "dnia.cli", "normalise", str(root), "--in-place", "--jobs", "1"]


def started(root: Path) -> bool:
    """The first backup exists: the run is writing."""
    kept = root / ".originals" / "audio"
    return kept.is_dir() and any(kept.iterdir())


def finished(root: Path) -> bool:
    """The manifest exists: every clip is done."""
    return (root / "data_manifest.csv").exists()


def wait_for(condition, root: Path, proc: subprocess.Popen, limit: float = 60) -> float:
    """Seconds until ``condition(root)`` holds (or the process ends)."""
    start = time.perf_counter()
    while proc.poll() is None and time.perf_counter() - start < limit and not condition(root):
        time.sleep(0.0005)
    return time.perf_counter() - start


@pytest.mark.slow
def test_sigkill_at_random_moments_leaves_originals_or_results(tmp_path: Path):
    pristine = make_root(tmp_path / "pristine")
    originals = tree_bytes(pristine / "audio")

    # The uninterrupted run, timed: how long start-up takes and how long the clips.
    ref = tmp_path / "ref"
    shutil.copytree(pristine, ref)
    proc = subprocess.Popen(command(ref), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    startup = wait_for(started, ref, proc)
    work = max(wait_for(finished, ref, proc), 0.01)
    assert proc.wait(timeout=120) == 1, proc.stderr.read().decode()  # the silent clip
    results = tree_bytes(ref / "audio")
    ref_manifest = (ref / "data_manifest.csv").read_bytes()
    ref_kept = tree_bytes(ref / ".originals")
    assert results != originals

    rng = random.Random(SEED)
    partial = 0
    for trial in range(TRIALS):
        root = tmp_path / f"t{trial}"
        shutil.copytree(pristine, root)
        proc = subprocess.Popen(command(root), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        if trial % 4 == 0:
            time.sleep(rng.uniform(0, startup + work))  # anywhere, start-up included
        else:
            wait_for(started, root, proc)
            time.sleep(rng.uniform(0, 1.2 * work))
        if proc.poll() is None:
            os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=60)

        now = tree_bytes(root / "audio")
        done = 0
        for name, data in now.items():
            if name.startswith(TMP_PREFIX):
                continue
            assert data in (originals[name], results[name]), f"trial {trial}: {name} damaged"
            done += data != originals[name]
            info = sf.info(str(root / "audio" / name))
            assert info.frames > 0
            sf.read(str(root / "audio" / name))
        assert {n for n in now if not n.startswith(TMP_PREFIX)} == set(originals)
        kept = root / ".originals" / "audio"
        if kept.is_dir():
            for name, data in tree_bytes(kept).items():
                if not name.startswith(TMP_PREFIX):
                    assert data == originals[name], f"trial {trial}: backup {name} damaged"
        changed = sum(results[n] != originals[n] for n in originals)
        partial += 0 < done < changed

        normalise_root(root, in_place=True, jobs=1)
        assert tree_bytes(root / "audio") == results, f"trial {trial}: re-run differs"
        assert tree_bytes(root / ".originals") == ref_kept, f"trial {trial}: backups differ"
        assert (root / "data_manifest.csv").read_bytes() == ref_manifest
        shutil.rmtree(root)
    print(f"{partial} of {TRIALS} kills left a half-done root")
    # The kills must have landed mid-run often enough for the test to mean something.
    assert partial >= 3, f"only {partial} of {TRIALS} kills left a half-done root"
