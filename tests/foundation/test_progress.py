"""Progress where stderr is not a terminal: plain lines with elapsed time and an estimate."""

from __future__ import annotations

import io
import os
import re
import subprocess
import sys

import pytest

from dnia import progress
from dnia.progress import LineProgress, progress_bar
from tests.synth import REPO

LINE = re.compile(
    r"^measuring: (\d+)/10 clips? \((\d+) %\), \d+:\d\d:\d\d elapsed(, about \d+:\d\d:\d\d left|, done)$"
)


def test_lines_every_step_with_an_estimate_and_a_last_line() -> None:
    out = io.StringIO()
    with LineProgress(total=40, desc="options", quiet_first_s=0, file=out) as bar:
        for _ in range(40):
            bar.update(1)
    lines = out.getvalue().splitlines()
    # a line at each 5 % after the one before (clips 1, 3, 5, ..., 39), then "done"
    assert len(lines) == 21
    assert lines[0].startswith("options: 1/40 clip (2 %), 0:00:00 elapsed, about ")
    assert lines[-1] == "options: 40/40 clips (100 %), 0:00:00 elapsed, done"


def test_a_short_run_prints_nothing_by_default(monkeypatch) -> None:
    monkeypatch.delenv(progress.QUIET_ENV, raising=False)
    out = io.StringIO()
    for _ in LineProgress(range(5), total=5, desc="x", file=out):
        pass
    assert out.getvalue() == ""


def test_a_long_run_prints_by_time_even_between_steps(monkeypatch) -> None:
    now = [1000.0]
    monkeypatch.setattr(progress.time, "monotonic", lambda: now[0])
    out = io.StringIO()
    bar = LineProgress(total=1000, desc="transcribing", file=out)
    now[0] += progress.QUIET_FIRST_S - 1
    bar.update(1)  # still quiet
    now[0] += 2
    bar.update(1)  # the first line: 2 of 1000 (0 %)
    now[0] += progress.EVERY_S
    bar.update(1)  # no 5 % step, but 30 s went by
    bar.close()
    lines = out.getvalue().splitlines()
    assert [ln.split(",")[0] for ln in lines] == [
        "transcribing: 2/1000 clips (0 %)",
        "transcribing: 3/1000 clips (0 %)",
        "transcribing: 3/1000 clips (0 %)",
    ]
    assert lines[0].endswith("0:00:11 elapsed, about 1:31:29 left")
    assert lines[-1].endswith("elapsed, stopped")


def test_disabled_shows_nothing_and_a_terminal_gets_tqdm(monkeypatch) -> None:
    assert progress_bar(total=3, desc="x", enabled=False).disable
    monkeypatch.setattr(sys.stderr, "isatty", lambda: True, raising=False)
    bar = progress_bar(total=3, desc="x", enabled=None)
    assert type(bar).__name__ == "tqdm"
    bar.close()


@pytest.mark.slow
def test_a_command_in_a_pipe_reports_progress_in_lines(tmp_path) -> None:
    """What a notebook or nohup sees: stderr a pipe, lines from the first clip when the
    quiet time is 0."""
    env = {**os.environ, progress.QUIET_ENV: "0"}
    res = subprocess.run(
        [sys.executable, "-m", "dnia", "validate", str(REPO / "dnia" / "sample")],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
    )
    lines = [ln for ln in res.stderr.splitlines() if ln.startswith("measuring:")]
    assert lines and all(LINE.match(ln) for ln in lines), res.stderr
    assert lines[-1].endswith("(100 %), 0:00:00 elapsed, done") or lines[-1].endswith(", done")
    # --no-progress: no line
    quiet = subprocess.run(
        [sys.executable, "-m", "dnia", "validate", str(REPO / "dnia" / "sample"), "--no-progress"],
        capture_output=True,
        text=True,
        env=env,
        cwd=REPO,
    )
    assert not [ln for ln in quiet.stderr.splitlines() if ln.startswith("measuring:")]
