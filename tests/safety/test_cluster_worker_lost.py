"""A clip whose Dask workers keep dying ends the stage with WorkerDied, not KilledWorker.

Before, ``distributed.KilledWorker`` came out of :func:`dnia.stages.run_stage`
unchanged: a traceback instead of the one line naming the clips not done, and
the rows already back were written without saying so.
"""

from __future__ import annotations

import os
import signal
from dataclasses import dataclass
from typing import Any

import pytest

from dnia.cluster import start_local_cluster
from dnia.parallel import WorkerDied
from dnia.stages import run_stage

distributed = pytest.importorskip("distributed", reason="pip install dnia[cluster]")


@dataclass(frozen=True)
class Task:
    clip_id: str
    die: bool


def _work(task: Task) -> dict[str, Any]:
    """A worker that SIGKILLs its own process on a ``die`` task.

    It waits a second first, so that the driver has fetched the results of the
    clips before it (they live on the worker: lost with it, they would be run
    again and, with no failure allowed, be the clip named).
    """
    if task.die:
        import time

        time.sleep(1.0)
        os.kill(os.getpid(), signal.SIGKILL)
    return {"clip_id": task.clip_id}


@pytest.mark.slow
@pytest.mark.parametrize("dying", [0, 2])
def test_a_clip_that_kills_its_workers_is_named_with_the_clips_not_done(dying: int) -> None:
    import dask

    tasks = [Task(f"clip_{i}", i == dying) for i in range(5)]
    got: list[str] = []
    writes: list[int] = []
    with dask.config.set({"distributed.scheduler.allowed-failures": 0}):
        cluster = start_local_cluster(1)
    try:
        with (
            distributed.Client(cluster, set_as_default=False) as client,
            pytest.raises(WorkerDied) as exc,
        ):
            run_stage(
                _work,
                tasks,
                rows=lambda r: got.append(r["clip_id"]),
                write=lambda: writes.append(len(got)),
                desc="toy",
                executor=client.get_executor(),
            )
    finally:
        cluster.close()
    message = str(exc.value)
    assert message.startswith(f"a worker died before clip_{dying} was done (KilledWorker")
    not_done = ", ".join(f"clip_{i}" for i in range(dying, 5))
    assert f"not done: {not_done};" in message
    assert f"the {dying} items before it are done" in message
    assert got == [f"clip_{i}" for i in range(dying)] and writes[-1] == dying


def _slow(task: Task) -> dict[str, Any]:
    """A worker that takes a while over each clip."""
    import time

    time.sleep(0.5)
    return {"clip_id": task.clip_id}


@pytest.mark.slow
def test_a_cluster_left_without_workers_stops_after_the_worker_timeout() -> None:
    """Before --worker-timeout, Dask held the clips for ever once every worker was gone."""
    import time

    from dnia.cluster_watch import ClusterExecutor

    tasks = [Task(f"clip_{i}", False) for i in range(40)]
    got: list[str] = []
    writes: list[int] = []
    cluster = start_local_cluster(1)
    try:
        with distributed.Client(cluster, set_as_default=False) as client:
            executor = ClusterExecutor(client, worker_timeout_s=2)

            def take(result: dict[str, Any]) -> None:
                got.append(result["clip_id"])
                if len(got) == 2:
                    cluster.scale(0)  # every worker leaves; none comes back

            start = time.monotonic()
            with pytest.raises(WorkerDied) as exc:
                run_stage(
                    _slow, tasks, rows=take, write=lambda: writes.append(len(got)),
                    desc="toy", executor=executor,
                )  # fmt: skip
            executor.shutdown()
            assert time.monotonic() - start < 2 + 20
    finally:
        cluster.close()
    message = str(exc.value)
    first = len(got)
    assert message.startswith(
        "no worker was left on the cluster for 2 s (--worker-timeout); not done: "
        f"clip_{first}, clip_{first + 1},"
    ), message
    assert f"and {40 - first - 10} more; the {first} items before clip_{first} are done" in message
    assert writes[-1] == first >= 2
