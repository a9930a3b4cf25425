"""A ``transcribe_root`` run killed with SIGKILL mid-way, then run again."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from dnia.paths import sample_root
from dnia.store import read_table
from dnia.transcribe import transcribe_root
from tests.synth import REPO
from tests.transcribe.conftest import Transcribed, writable_copy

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


def test_a_killed_run_leaves_a_readable_table_and_a_rerun_completes(
    sample_lu_prompted: Transcribed, tmp_path: Path
) -> None:
    root = writable_copy(sample_root(), tmp_path / "sample", only_type="LU")
    table = root / "derived" / "transcripts.parquet"
    code = (
        "from dnia.transcribe import transcribe_root; "
        f"transcribe_root({str(root)!r}, jobs=1, checkpoint_s=0.0)"
    )
    proc = subprocess.Popen(
        [sys.executable, "-c", code],
        cwd=REPO,
        env={**os.environ, "OMP_NUM_THREADS": os.environ.get("OMP_NUM_THREADS", "2")},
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

    report = transcribe_root(root, jobs=1)
    status = {o.clip_id: o.status for o in report.outcomes}
    assert {c for c, s in status.items() if s == "up-to-date"} == set(done)
    assert {c for c, s in status.items() if s == "computed"} == set(status) - set(done)
    assert report.exit_code == 0
    # The resumed table is the one an uninterrupted run writes.
    resumed = {r["clip_id"]: r["text"] for r in _rows(table)}
    whole = {r["clip_id"]: r["text"] for r in _rows(sample_lu_prompted.table)}
    assert resumed == whole
