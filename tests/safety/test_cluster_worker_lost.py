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
    """A worker that SIGKILLs its own process on a ``die`` task."""
    if task.die:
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
