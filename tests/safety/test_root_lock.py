"""One writer per root: a second writer exits 2 at once naming the holder; stale locks recover."""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import sys
import textwrap
from pathlib import Path

import numpy as np
import pytest

from dnia.lock import LOCK_NAME
from tests.safety.conftest import copy_sample, dnia, one_line_error, tree
from tests.synth import annotation_csv, row, speech_like, write_audio

HOLD = textwrap.dedent(
    """
    import sys, time
    from dnia.lock import root_lock
    with root_lock(sys.argv[1], "test-holder"):
        print("held", flush=True)
        time.sleep(float(sys.argv[2]))
    """
)


def _hold(root: Path, seconds: float = 120) -> subprocess.Popen:
    """A process holding ROOT's lock (it prints 'held' once it has it)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(root), str(seconds)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None and proc.stdout.readline().strip() == "held"
    return proc


WRITERS = [
    ["normalise", "ROOT", "--in-place", "-j", "1"],
    ["manifest", "ROOT", "-j", "1"],
    ["split", "ROOT", "--seed", "3"],
    ["precompute-cues", "ROOT", "-j", "1"],
    ["export", "ROOT", "--format", "jsonl", "--out", "ROOT/exports/jsonl"],
    ["eval", "ROOT", "--model", "baseline:always-A", "--out", "ROOT/eval"],
    ["ingest", "SRC", "--to", "ROOT", "--force"],
]


@pytest.mark.parametrize("args", WRITERS, ids=lambda a: a[0])
def test_a_second_writer_exits_2_at_once_naming_the_holder(root: Path, tmp_path: Path, args):
    src = copy_sample(tmp_path / "SRC")
    holder = _hold(root)
    try:
        before = tree(root)
        argv = [a.replace("ROOT", str(root)).replace("SRC", str(src)) for a in args]
        proc = dnia(*argv, timeout=120)
        line = one_line_error(proc, "another command is writing", f"pid {holder.pid}")
        assert socket.gethostname() in line and "test-holder" in line
        assert tree(root) == before
    finally:
        holder.kill()
        holder.wait()


def test_a_lock_left_by_a_killed_process_is_recovered(root: Path) -> None:
    holder = _hold(root)
    holder.send_signal(signal.SIGKILL)
    holder.wait()
    assert (root / LOCK_NAME).is_file()  # the dead holder's file is still there
    proc = dnia("manifest", str(root), "-j", "1")
    assert proc.returncode == 0, proc.stderr
    assert not (root / LOCK_NAME).exists()


def _many_clips(base: Path, n: int = 24) -> Path:
    names = [f"LU_{i:03d}" for i in range(1, n + 1)]
    rows = [row(cid, audio_name=f"{cid}.wav", type_="LU") for cid in names]
    base.mkdir(parents=True)
    (base / "annotation.csv").write_bytes(annotation_csv(rows))
    for i, cid in enumerate(names):
        x = speech_like(3.0, 16000, peak_dbfs=-14.0 + (i % 10), seed=i)
        write_audio(base / "audio" / f"{cid}.wav", np.asarray(x), 16000, "PCM_16")
    return base


@pytest.mark.slow
def test_two_in_place_runs_at_once_never_corrupt_the_root(tmp_path: Path) -> None:
    pristine = _many_clips(tmp_path / "pristine")
    for trial in range(8):
        root = tmp_path / f"trial{trial}"
        shutil.copytree(pristine, root)
        cmd = [sys.executable, "-m", "dnia.cli", "normalise", str(root), "--in-place", "-j", "1"]
        procs = [subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)]
        procs.append(
            subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        )
        results = [(p.wait(timeout=300), *p.communicate()) for p in procs]
        codes = sorted(code for code, _, _ in results)
        assert codes in ([0, 0], [0, 2]), results
        for code, _, err in results:
            if code == 2:
                assert "another command is writing" in err and "Traceback" not in err, err
        assert not (root / LOCK_NAME).exists()
        assert not [p for p in (root / "audio").iterdir() if p.name.startswith(".dnia-tmp-")]
        check = dnia("validate", str(root), "--json", str(tmp_path / f"v{trial}.json"), "-j", "1")
        assert check.returncode == 0, check.stdout  # manifest agrees with audio, all at -2 dBFS
        again = dnia("normalise", str(root), "--in-place", "-j", "1")
        assert again.returncode == 0 and "0 normalised" in again.stdout, again.stdout
