"""Killing a real ``dnia eval`` run in the middle, for the resume tests."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from dnia.eval.results import results_files


def kill_when_written(
    proc: subprocess.Popen, out: Path, lines: int, timeout_s: float = 300.0
) -> Path | None:
    """SIGKILL ``proc`` once its first results file under ``out`` holds ``lines`` lines.

    Returns that file, or None when the run finished (or ``timeout_s`` seconds
    passed) before it could be killed.
    """
    deadline = time.monotonic() + timeout_s
    while proc.poll() is None and time.monotonic() < deadline:
        files = results_files(out)
        if files and files[0].read_bytes().count(b"\n") >= lines:
            os.kill(proc.pid, signal.SIGKILL)
            return files[0]
        time.sleep(0.005)
    return None
