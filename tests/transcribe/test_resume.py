"""A ``transcribe_root`` run killed with SIGKILL mid-way, then run again."""

from __future__ import annotations

import ast
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from dnia.paths import sample_root
from dnia.store import read_table
from tests.synth import REPO
from tests.transcribe.conftest import writable_copy

#: Not a timing assertion: how long to wait for the first checkpoint before giving up.
HANG_GUARD_S = 600


def _rows(table: Path) -> list[dict]:
    return read_table(table, "transcripts")[0].to_pylist()


def _wait_for_first_checkpoint(proc: subprocess.Popen, table: Path) -> list[dict]:
    """Poll until the run has written a table with at least one row; the rows then."""
    deadline = time.monotonic() + HANG_GUARD_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before it was killed"
        if table.is_file():
            rows = _rows(table)
            if rows:
                return rows
        time.sleep(0.02)
    raise AssertionError(f"no checkpoint in {table} after {HANG_GUARD_S} s")


def _run_code(root: Path) -> list[str]:
    """``python -c`` transcribing ``root`` in a fresh process, one job, a checkpoint per clip."""
    code = (
        "from dnia.transcribe import transcribe_root; "
        f"transcribe_root({str(root)!r}, jobs=1, checkpoint_s=0.0)"
    )
    return [sys.executable, "-c", code]


#: The killed run's and the reference run's environment: one thread setting for both.
ENV = {**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "2")}


@pytest.mark.slow
def test_a_killed_run_leaves_a_readable_table_and_a_rerun_completes(tmp_path: Path) -> None:
    """The reference is an uninterrupted run in a fresh process with the same environment:
    CTranslate2's int8 decoding can differ by a word between a fresh process and one that has
    run other models (a test process after the rest of the suite), which is not resuming."""
    reference = writable_copy(sample_root(), tmp_path / "reference", only_type="LU")
    subprocess.run(_run_code(reference), cwd=REPO, env=ENV, check=True, capture_output=True)
    root = writable_copy(sample_root(), tmp_path / "sample", only_type="LU")
    table = root / "derived" / "transcripts.parquet"
    proc = subprocess.Popen(
        _run_code(root),
        cwd=REPO,
        env=ENV,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    try:
        _wait_for_first_checkpoint(proc, table)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    # What the kill left is a complete table of the clips done, consistent with its provenance.
    left, prov = read_table(table, "transcripts")
    done = [r["clip_id"] for r in left.to_pylist()]
    assert 1 <= len(done) < 5, done
    assert set(prov["audio_sha256"]) == set(done)
    assert not [
        p for p in table.parent.iterdir() if p.name != table.name and "transcripts" in p.name
    ]

    # The rerun, in a fresh process as the reference was: it keeps the clips done, computes
    # the rest, and its table is the one the uninterrupted run wrote.
    code = (
        "from dnia.transcribe import transcribe_root; "
        f"r = transcribe_root({str(root)!r}, jobs=1); "
        "print(r.exit_code, {o.clip_id: o.status for o in r.outcomes})"
    )
    rerun = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, env=ENV, capture_output=True, text=True
    )
    assert rerun.returncode == 0, rerun.stderr
    exit_code, status = rerun.stdout.strip().splitlines()[-1].split(" ", 1)
    status = ast.literal_eval(status)
    assert {c for c, s in status.items() if s == "up-to-date"} == set(done)
    assert {c for c, s in status.items() if s == "computed"} == set(status) - set(done)
    assert exit_code == "0"
    resumed = {r["clip_id"]: r["text"] for r in _rows(table)}
    whole = {r["clip_id"]: r["text"] for r in _rows(reference / "derived" / "transcripts.parquet")}
    assert resumed == whole
