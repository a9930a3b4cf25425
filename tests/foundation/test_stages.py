"""The stage helper (:mod:`dnia.stages`) on a toy stage, on real executors.

The toy stage squares numbers: its worker runs in a thread, a process of the
default pool or of a pool passed in; its rows are a JSON file the driver
alone writes atomically.  A driver killed with SIGKILL mid-run leaves that
file complete, and the next run computes only what is missing.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from dnia.errors import DniaError
from dnia.parallel import WorkerDied
from dnia.stages import CHECKPOINT_S, clip_label, failure, one_line, run_stage
from tests.synth import REPO

#: The value whose worker kills its own process (SIGKILL), as the OOM killer would.
DIE = 3
#: Not a timing assertion: how long to wait for a checkpoint before giving up.
HANG_GUARD_S = 120


@dataclass(frozen=True)
class Square:
    """One toy clip: its id, the number to square, and how long the worker sleeps first (s)."""

    clip_id: str
    value: int
    pause_s: float = 0.0
    die: bool = False


def square(task: Square) -> dict[str, Any]:
    """The toy worker: the square, a failure for a negative number, death when asked."""
    time.sleep(task.pause_s)
    if task.die and task.value == DIE:
        os.kill(os.getpid(), signal.SIGKILL)
    if task.value < 0:
        return failure(task.clip_id, ValueError(f"negative\n  value {task.value}"))
    return {"clip_id": task.clip_id, "square": task.value**2}


@dataclass
class ToyTable:
    """The toy stage's rows (clip id -> square) and their JSON file."""

    path: Path
    rows: dict[str, int] = field(default_factory=dict)
    errors: dict[str, str] = field(default_factory=dict)
    order: list[str] = field(default_factory=list)
    writes: int = 0

    def add(self, res: dict[str, Any]) -> None:
        self.order.append(res["clip_id"])
        if "error" in res:
            self.errors[res["clip_id"]] = res["error"]
        else:
            self.rows[res["clip_id"]] = res["square"]

    def write(self) -> None:
        tmp = self.path.with_name(self.path.name + ".tmp")
        tmp.write_text(json.dumps(self.rows, sort_keys=True))
        os.replace(tmp, self.path)
        self.writes += 1


def _clip(i: int) -> str:
    return f"c{i:02d}"


def toy_run(
    path: str | Path,
    n: int,
    *,
    pool: str = "jobs",
    workers: int = 2,
    checkpoint_s: float = CHECKPOINT_S,
    pause_s: float = 0.0,
    die: bool = False,
) -> tuple[ToyTable, list[str]]:
    """Square 0..n-1 into ``path``, reusing what it holds; the table and the clips computed.

    ``pool``: ``"jobs"`` (the default process pool of ``workers``), ``"threads"``
    (a ThreadPoolExecutor) or ``"processes"`` (a ProcessPoolExecutor passed in).
    """
    path = Path(path)
    table = ToyTable(path, json.loads(path.read_text()) if path.is_file() else {})
    # pause_s < 0: the later a clip, the shorter its pause (the last ones finish first).
    pauses = [pause_s if pause_s >= 0 else 0.02 * (n - i) for i in range(n)]
    tasks = [Square(_clip(i), i, pauses[i], die) for i in range(n) if _clip(i) not in table.rows]
    how: dict[str, Any] = {"desc": "toy", "checkpoint_s": checkpoint_s}
    if pool == "jobs":
        run_stage(square, tasks, rows=table.add, write=table.write, jobs=workers, **how)
    else:
        kind = ThreadPoolExecutor if pool == "threads" else ProcessPoolExecutor
        with kind(max_workers=workers) as executor:
            run_stage(square, tasks, rows=table.add, write=table.write, executor=executor, **how)
    return table, [t.clip_id for t in tasks]


def _expected(n: int) -> dict[str, int]:
    return {_clip(i): i * i for i in range(n)}


@pytest.mark.parametrize("pool", ["jobs", "threads", "processes"])
def test_every_executor_gives_the_rows_of_one_process_in_order(tmp_path: Path, pool) -> None:
    one, _ = toy_run(tmp_path / "one.json", 12, pool="jobs", workers=1)
    # Later clips finish first (shorter pauses): the rows still come in the tasks' order.
    table, computed = toy_run(tmp_path / f"{pool}.json", 12, pool=pool, workers=3, pause_s=-1)
    assert table.order == computed == list(_expected(12))
    assert json.loads(table.path.read_text()) == table.rows == one.rows == _expected(12)


@pytest.mark.parametrize("pool", ["jobs", "threads"])
def test_a_checkpoint_after_each_result_at_zero_and_once_at_the_end_otherwise(
    tmp_path: Path, pool
) -> None:
    every, _ = toy_run(tmp_path / "every.json", 7, pool=pool, checkpoint_s=0.0)
    assert every.writes == 7 + 1  # one after each result, one at the end
    once, _ = toy_run(tmp_path / "once.json", 7, pool=pool, checkpoint_s=3600.0)
    assert once.writes == 1
    assert every.rows == once.rows == _expected(7)


def test_a_failed_clip_is_a_result_in_one_line_and_the_others_go_on(tmp_path: Path) -> None:
    table = ToyTable(tmp_path / "t.json")
    tasks = [Square("a", 2), Square("b", -5), Square("c", 4)]
    with ThreadPoolExecutor(max_workers=2) as executor:
        run_stage(square, tasks, rows=table.add, write=table.write, desc="toy", executor=executor)
    assert table.rows == {"a": 4, "c": 16}
    assert table.errors == {"b": "ValueError: negative value -5"}
    assert one_line(DniaError("a\n  b")) == "a b" and one_line(KeyError()) == "KeyError"
    assert clip_label(tasks[1]) == "b" and clip_label(7) == "7"


def test_a_worker_killed_in_the_default_pool_names_its_clip_and_the_rows_are_saved(
    tmp_path: Path,
) -> None:
    path = tmp_path / "t.json"
    table = ToyTable(path)
    # The dying clip waits until the clips before it are done, so it alone is at work.
    tasks = [Square(_clip(i), i, 0.5 if i == DIE else 0.0, True) for i in range(6)]
    with pytest.raises(WorkerDied) as exc:
        run_stage(square, tasks, rows=table.add, write=table.write, desc="toy", jobs=2)
    message = str(exc.value)
    assert f"the worker working on {_clip(DIE)} died (signal SIGKILL" in message, message
    assert message.endswith(
        "; the clips finished so far are saved and a new run resumes from them"
    ), message
    saved = json.loads(path.read_text())
    assert saved == {_clip(i): i * i for i in range(DIE)}
    # The next run finishes only the rest.
    rerun, computed = toy_run(path, 6)
    assert computed == [_clip(i) for i in range(DIE, 6)] and rerun.rows == _expected(6)


def test_a_broken_executor_names_the_first_clip_not_done_and_saves_the_rows(
    tmp_path: Path,
) -> None:
    path = tmp_path / "t.json"
    table = ToyTable(path)
    tasks = [Square(_clip(i), i, 0.5 if i == DIE else 0.0, True) for i in range(6)]
    with ProcessPoolExecutor(max_workers=2) as executor, pytest.raises(WorkerDied) as exc:
        run_stage(
            square,
            tasks,
            rows=table.add,
            write=table.write,
            desc="toy",
            saved="the squares finished so far",
            executor=executor,
        )
    message = str(exc.value)
    assert message.startswith(f"a worker died before {_clip(DIE)} was done ("), message
    assert f"the {DIE} items before it are done" in message
    assert message.endswith(
        "; the squares finished so far are saved and a new run resumes from them"
    )
    assert json.loads(path.read_text()) == {_clip(i): i * i for i in range(DIE)}


def test_an_error_in_the_rows_stops_the_executor_s_queue_and_still_writes(tmp_path: Path) -> None:
    started: list[str] = []
    lock = threading.Lock()

    def counted(task: Square) -> dict[str, Any]:
        with lock:
            started.append(task.clip_id)
        return square(task)

    table = ToyTable(tmp_path / "t.json")

    def rows(res: dict[str, Any]) -> None:
        if res["clip_id"] == _clip(2):
            raise KeyboardInterrupt
        table.add(res)

    tasks = [Square(_clip(i), i, 0.05) for i in range(40)]
    with ThreadPoolExecutor(max_workers=1) as executor, pytest.raises(KeyboardInterrupt):
        run_stage(counted, tasks, rows=rows, write=table.write, desc="toy", executor=executor)
    assert table.writes == 1 and json.loads(table.path.read_text()) == {"c00": 0, "c01": 1}
    assert len(started) < 10, started  # the clips not started were cancelled


def test_progress_is_shown_on_the_executor_path(tmp_path: Path, capsys) -> None:
    table = ToyTable(tmp_path / "t.json")
    with ThreadPoolExecutor(max_workers=2) as executor:
        run_stage(
            square,
            [Square(_clip(i), i) for i in range(3)],
            rows=table.add,
            write=table.write,
            desc="toy-stage",
            executor=executor,
            show_progress=True,
        )
    assert "toy-stage" in capsys.readouterr().err


def _wait_for_rows(proc: subprocess.Popen, path: Path, at_least: int) -> dict[str, int]:
    """Poll until the run has written ``at_least`` rows; those rows."""
    deadline = time.monotonic() + HANG_GUARD_S
    while time.monotonic() < deadline:
        assert proc.poll() is None, f"the run ended (exit {proc.returncode}) before it was killed"
        if path.is_file():
            rows = json.loads(path.read_text())
            if len(rows) >= at_least:
                return rows
        time.sleep(0.01)
    raise AssertionError(f"no checkpoint in {path} after {HANG_GUARD_S} s")


@pytest.mark.parametrize("pool", ["jobs", "threads"])
def test_a_driver_killed_mid_run_resumes_from_its_checkpoint(tmp_path: Path, pool) -> None:
    path = tmp_path / "t.json"
    n = 40
    code = (
        "from tests.foundation.test_stages import toy_run; "
        f"toy_run({str(path)!r}, {n}, pool={pool!r}, checkpoint_s=0.0, pause_s=0.1)"
    )
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", code], cwd=REPO, env=env)
    try:
        _wait_for_rows(proc, path, 2)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait()
    assert proc.returncode == -signal.SIGKILL
    left = json.loads(path.read_text())  # complete: the writes are atomic
    assert 2 <= len(left) < n, left
    assert left == {c: v for c, v in _expected(n).items() if c in left}
    assert [p.name for p in tmp_path.iterdir() if p.name != path.name] in ([], [path.name + ".tmp"])
    table, computed = toy_run(path, n, pool=pool)
    assert set(computed) == set(_expected(n)) - set(left)
    assert table.rows == _expected(n)
