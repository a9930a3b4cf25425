"""The cluster path's faults: every worker gone, a late worker refused, Ctrl-C.

Each test has a cluster of its own, since it kills or stops it: a scheduler
and two ``dask worker`` processes (each a nanny and its worker process), as
a user starts them; or the driver's own ``--scheduler local:2``.  The
driver is ``python -m dnia`` in a subprocess, signalled as a user would.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

from dnia.cluster import nanny_fix
from dnia.cues.pipeline import TABLES
from dnia.paths import sample_root
from dnia.store import read_table
from tests.cluster.roots import fix_env, repeated_root, start_dask_worker

distributed = pytest.importorskip("distributed", reason="pip install dnia[cluster]")
psutil = pytest.importorskip("psutil")
pytest.importorskip("faster_whisper", reason="pip install dnia[asr]")

REPO = Path(__file__).resolve().parents[2]
ENV = {**os.environ, "PYTHONPATH": str(REPO)}
#: The workers' environment: as the README says to start them (without Dask's nanny
#: defaults, this process's threads), so the driver warns of nothing and says one line.
WORKER_ENV = {**ENV, **fix_env(nanny_fix(ENV))}
SUMMARY = re.compile(r"(\d+) clips in the cue tables \((\d+) computed, (\d+) up to date")


@dataclass
class UserCluster:
    """A scheduler and worker processes started as a user starts them; killed at the end."""

    address: str
    client: Any
    scheduler: subprocess.Popen
    workers: list[subprocess.Popen]


def _start_worker(scheduler_file: Path) -> subprocess.Popen:
    """``dask worker`` (a nanny process and its worker process), one thread, on 127.0.0.1."""
    return start_dask_worker(["--scheduler-file", str(scheduler_file)], WORKER_ENV)


def _kill_tree(proc: subprocess.Popen) -> None:
    """SIGKILL ``proc`` and every process under it (a nanny and its worker)."""
    try:
        tree = [*psutil.Process(proc.pid).children(recursive=True), psutil.Process(proc.pid)]
    except psutil.NoSuchProcess:
        return
    for p in tree:
        with contextlib.suppress(psutil.NoSuchProcess):
            p.kill()
    proc.wait(timeout=30)


@pytest.fixture
def user_cluster(tmp_path: Path) -> Iterator[UserCluster]:
    """A scheduler and two workers in processes of their own, as ``dask scheduler`` starts."""
    sfile = tmp_path / "scheduler.json"
    sched = subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_scheduler", "--scheduler-file", str(sfile),
         "--host", "127.0.0.1", "--port", "0", "--no-dashboard"],
        env=ENV, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip
    workers: list[subprocess.Popen] = []
    client = None
    try:
        deadline = time.monotonic() + 60
        while not sfile.is_file() and time.monotonic() < deadline:
            time.sleep(0.2)
        address = json.loads(sfile.read_text())["address"]
        workers = [_start_worker(sfile) for _ in range(2)]
        client = distributed.Client(address, set_as_default=False, timeout=60)
        client.wait_for_workers(2, timeout=120)
        yield UserCluster(address, client, sched, workers)
    finally:
        if client is not None:
            client.close()
        for proc in [*workers, sched]:
            _kill_tree(proc)


def _tasks_done(client: Any) -> int:
    """How many tasks the scheduler holds finished (kept while the driver holds their futures)."""

    def count(dask_scheduler: Any) -> int:
        return sum(ts.state == "memory" for ts in dask_scheduler.tasks.values())

    return client.run_on_scheduler(count)


def _clip_ids(root: Path) -> set[str]:
    """The clips in the cue tables of ``root`` (each table must hold the same)."""
    seen = []
    for name in TABLES:
        table, _ = read_table(root / "derived" / f"{name}.parquet", name)
        seen.append(set(table.column("clip_id").to_pylist()))
    assert all(s == seen[0] for s in seen), "the cue tables disagree on their clips"
    return seen[0]


def _dnia(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dnia", *args, "--no-progress"],
        env=ENV, capture_output=True, text=True, timeout=timeout,
    )  # fmt: skip


@pytest.mark.slow
def test_no_worker_left_for_the_timeout_names_the_clips_not_done(
    user_cluster: UserCluster, tmp_path: Path
) -> None:
    root = repeated_root(sample_root(), tmp_path / "root", 14)
    driver = subprocess.Popen(
        [sys.executable, "-m", "dnia", "precompute-cues", str(root), "--no-progress",
         "--scheduler", user_cluster.address, "--worker-timeout", "5"],
        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 180
    while _tasks_done(user_cluster.client) < 3:
        assert driver.poll() is None and time.monotonic() < deadline, driver.communicate()
        time.sleep(0.1)
    for nanny in user_cluster.workers:  # the nannies and their workers: none is restarted
        _kill_tree(nanny)
    killed = time.monotonic()
    _out, err = driver.communicate(timeout=120)
    assert time.monotonic() - killed < 5 + 30
    assert driver.returncode == 2, err
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    match = re.fullmatch(
        r"dnia: error: no worker was left on the cluster for 5 s \(--worker-timeout\); "
        r"not done: (.+?)(?: and (\d+) more)?; the (\d+) items before (\S+) are done, and "
        r"running the same command again finishes the rest; the clips finished so far are "
        r"saved and a new run resumes from them",
        lines[0],
    )
    assert match, lines[0]
    named = match.group(1).split(", ")
    n_not_done = len(named) + int(match.group(2) or 0)
    done = _clip_ids(root)  # the clips back in order before the first not done
    order = [row.split(".")[0] for row in sorted(p.name for p in (root / "audio").iterdir())]
    assert len(done) == int(match.group(3)) >= 1 and len(done) + n_not_done == 14
    assert match.group(4) == named[0] and named[0] not in done
    assert sorted(done, key=lambda c: c[-4:]) == sorted(order, key=lambda c: c[-4:])[: len(done)]
    again = _dnia("precompute-cues", str(root), "-j", "1")  # the lock was released
    assert again.returncode == 0, again.stderr
    summary = SUMMARY.search(again.stdout)
    assert summary and summary.groups() == ("14", str(n_not_done), str(len(done)))


def _descendants(pid: int) -> list[Any]:
    return psutil.Process(pid).children(recursive=True)


@pytest.mark.slow
@pytest.mark.parametrize("command", ["precompute-cues", "transcribe"])
def test_ctrl_c_stops_the_cluster_and_leaves_the_root_as_j_does(
    command: str, tmp_path: Path
) -> None:
    root = repeated_root(sample_root(), tmp_path / "root", 30)
    driver = subprocess.Popen(
        [sys.executable, "-m", "dnia", command, str(root), "--no-progress", "--scheduler",
         "local:2"],
        env=ENV, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )  # fmt: skip
    deadline = time.monotonic() + 120
    while len(_descendants(driver.pid)) < 2:  # the two workers have started
        assert driver.poll() is None and time.monotonic() < deadline, driver.communicate()
        time.sleep(0.1)
    time.sleep(12)  # the models load, a few clips are done
    workers = _descendants(driver.pid)
    driver.send_signal(signal.SIGINT)
    _out, err = driver.communicate(timeout=90)
    assert driver.returncode == 130, err
    assert err.strip().splitlines()[-1] == "dnia: error: interrupted", err
    assert [line for line in err.splitlines() if line.startswith("dnia: error")] == [
        "dnia: error: interrupted"
    ]
    _, alive = psutil.wait_procs(workers, timeout=10)
    assert not alive, f"worker processes left: {[p.pid for p in alive]}"
    names = TABLES if command == "precompute-cues" else ("transcripts",)
    kept = 0
    if (root / "derived").exists():  # complete tables of the clips done
        tables = [read_table(root / "derived" / f"{n}.parquet", n)[0] for n in names]
        kept = len(set(tables[0].column("clip_id").to_pylist()))
    assert kept < 30
    again = _dnia(command, str(root), "-j", "2", timeout=600)  # the lock was released
    assert again.returncode == 0, again.stderr
    if command == "precompute-cues":
        summary = SUMMARY.search(again.stdout)
        assert summary and summary.groups() == ("30", str(30 - kept), str(kept))


def _where(clip: str) -> str:
    """The address of the worker that ran a clip."""
    return distributed.get_worker().address


@pytest.mark.slow
def test_a_worker_that_joins_later_is_checked_before_it_gets_work(tmp_path: Path) -> None:
    from dnia.cluster import cluster_executor, parse_scheduler, start_local_cluster

    path = tmp_path / "annotation.csv"
    path.write_text("clip_id\n")
    lines: list[str] = []
    cluster = start_local_cluster(1)
    try:
        first = list(cluster.scheduler_info["workers"])
        scheduler = parse_scheduler(cluster.scheduler_address)
        with cluster_executor(scheduler, path, worker_timeout_s=30, warn=lines.append) as pool:
            path.unlink()  # a worker started now cannot read the root
            cluster.scale(2)
            deadline = time.monotonic() + 60
            while not lines and time.monotonic() < deadline:
                time.sleep(0.2)
            where = {pool.submit(_where, f"c{i}").result(timeout=60) for i in range(6)}
    finally:
        cluster.close()
    assert len(lines) == 1, lines
    assert re.fullmatch(
        rf"worker tcp://127\.0\.0\.1:\d+ joined and was refused: it cannot read "
        rf"{re.escape(str(path))} \(No such file or directory\): the root must be on storage "
        "every worker can read",
        lines[0],
    ), lines[0]
    assert lines[0].split()[1] not in first and where == set(first)
