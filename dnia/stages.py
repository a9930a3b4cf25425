"""One skeleton for the clip-by-clip stages (``precompute-cues``, ``transcribe``).

A stage is a **worker function** and a **rows function** plus one call::

    run_stage(
        run_clip,            # worker: task -> result dict, module level, never raises
        tasks,               # one task per clip to compute (a frozen dataclass with clip_id)
        rows=collector.add,  # driver: take one result into the rows held so far
        write=collector.checkpoint,  # driver: write the tables of those rows atomically
        desc="precompute-cues",
        jobs=n_jobs,         # or executor=... (any concurrent.futures.Executor)
    )

The worker runs wherever the executor puts it (the default is
:func:`dnia.parallel.map_ordered`'s process pool of ``jobs`` processes;
``jobs=1`` runs in this process) and returns a plain, picklable value; a
clip's failure is its result (:func:`failure`), never an exception, so the
other clips go on.  The driver alone writes: :func:`run_stage` hands each
result to ``rows`` in the tasks' order as soon as it and those before it are
back, calls ``write`` whenever :data:`CHECKPOINT_S` seconds have passed since
the last write and once at the end (also when interrupted or when a worker
died), so a killed run leaves complete tables and the next run computes only
what is missing.  Reading the earlier tables and planning what to recompute
stay with each stage (what is reusable is the stage's own knowledge).

Executors
    ``executor=`` takes any :class:`concurrent.futures.Executor` (a
    :class:`~concurrent.futures.ThreadPoolExecutor`, a process pool of one's
    own, a cluster's, e.g. ``distributed.Client.get_executor()``): the tasks
    are submitted to it, their results taken in order, and ``jobs`` is then
    not used here.  A broken executor (a worker process gone) ends the run
    with :class:`~dnia.parallel.WorkerDied` naming the first clip not done;
    so does Dask's ``KilledWorker`` (a clip whose workers died more often
    than the cluster retries it, :mod:`dnia.cluster`), naming the clips not done,
    and a cluster left without any worker for its worker timeout
    (``dnia.cluster_watch.NoWorkerLeft``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Generator, Sequence
from concurrent.futures import BrokenExecutor, Executor, Future
from typing import Any, Literal, TypeVar

from dnia.errors import DniaError
from dnia.parallel import WorkerDied, map_ordered, progress

#: What happened to a clip in a stage's run (the outcomes of precompute-cues and transcribe).
ClipStatus = Literal["computed", "up-to-date", "failed", "no-audio", "kept"]

__all__ = ["CHECKPOINT_S", "clip_label", "failure", "one_line", "run_stage"]

T = TypeVar("T")
R = TypeVar("R")

#: Seconds between checkpoints (intermediate writes of a stage's tables) of a long run.
CHECKPOINT_S = 20.0


def one_line(exc: BaseException) -> str:
    """An error as one line: a DniaError's message, else its type and message."""
    msg = " ".join(str(exc).split())
    if isinstance(exc, DniaError):
        return msg
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


def failure(clip_id: str, exc: BaseException) -> dict[str, Any]:
    """A worker's result for a clip that failed: its ``clip_id`` and the ``error`` in one line."""
    return {"clip_id": clip_id, "error": one_line(exc)}


def clip_label(task: Any) -> str:
    """How the dead-worker message names a task: its ``clip_id``, else ``str(task)``."""
    clip_id = getattr(task, "clip_id", None)
    return str(clip_id) if clip_id is not None else str(task)


#: How many of the clips not done the dead-worker message names (then "and N more").
NAMED_NOT_DONE = 10


def _lost_worker(exc: BaseException) -> bool:
    """Whether ``exc`` from a future says its worker is gone, not that the task failed.

    A broken pool (:class:`concurrent.futures.BrokenExecutor`) or Dask's
    ``distributed.KilledWorker`` (told by its class, so that this module
    does not import ``distributed``).
    """
    if isinstance(exc, BrokenExecutor):
        return True
    kind = type(exc)
    return kind.__name__ == "KilledWorker" and kind.__module__.startswith("distributed")


def _names_not_done(exc: BaseException) -> bool:
    """Whether a broken executor's message lists the clips not done: a cluster's
    (``dnia.cluster_watch.NoWorkerLeft``, told by its class's module, so that
    this module does not import ``distributed``)."""
    return type(exc).__module__ == "dnia.cluster_watch"


def _not_done(tasks: Sequence[Any], done: int, label: Callable[[Any], str]) -> str:
    """The clips from ``tasks[done]`` on, named up to :data:`NAMED_NOT_DONE`."""
    rest = [label(t) for t in tasks[done:]]
    named = ", ".join(rest[:NAMED_NOT_DONE])
    more = len(rest) - NAMED_NOT_DONE
    return f"{named} and {more} more" if more > 0 else named


def _broken(
    exc: BaseException, tasks: Sequence[Any], done: int, label: Callable[[Any], str]
) -> WorkerDied:
    """The message of an executor broken before ``tasks[done]`` came back."""
    why = one_line(exc)
    rest = (
        f"the {done} items before it are done, and running the same command again finishes the rest"
    )
    if _names_not_done(exc):
        return WorkerDied(
            f"{exc}; not done: {_not_done(tasks, done, label)}; "
            f"{rest.replace('before it', f'before {label(tasks[done])}')}"
        )
    if isinstance(exc, BrokenExecutor):
        return WorkerDied(
            f"a worker died before {label(tasks[done])} was done ({why}; out of memory? try "
            f"fewer workers); {rest}"
        )
    return WorkerDied(
        f"a worker died before {label(tasks[done])} was done ({why}); not done: "
        f"{_not_done(tasks, done, label)}; {rest}"
    )


def _on_executor(
    executor: Executor, worker: Callable[[T], R], tasks: Sequence[T], label: Callable[[T], str]
) -> Generator[R, None, None]:
    """Yield ``worker(task)`` for each task in order, run on ``executor``.

    Every task is submitted at once; the ones not yet started are cancelled
    when the caller stops early (an error in ``rows``, Ctrl-C).

    Raises
    ------
    WorkerDied
        The executor broke (:class:`concurrent.futures.BrokenExecutor`) or
        a cluster lost the workers of a task (Dask's ``KilledWorker``).
    """
    futures: list[Future[R]] = [executor.submit(worker, t) for t in tasks]
    done = 0
    try:
        for future in futures:
            try:
                result = future.result()
            except Exception as exc:
                if not _lost_worker(exc):
                    raise
                raise _broken(exc, tasks, done, label) from None
            done += 1
            yield result
    finally:
        for future in futures[done:]:
            future.cancel()


def _results(
    worker: Callable[[T], R],
    tasks: Sequence[T],
    *,
    jobs: int | None,
    executor: Executor | None,
    desc: str,
    label: Callable[[T], str],
    show_progress: bool | None,
) -> Generator[R, None, None]:
    """The workers' results in the tasks' order, with a progress bar.

    Closing it (the caller stopped early) cancels what has not started.
    """
    if executor is None:
        yield from map_ordered(
            worker, tasks, jobs=jobs, desc=desc, show_progress=show_progress, label=label
        )
        return
    results = _on_executor(executor, worker, tasks, label)
    try:
        yield from progress(results, total=len(tasks), desc=desc, enabled=show_progress)
    finally:
        results.close()  # the progress bar keeps it alive: close it here


def run_stage(
    worker: Callable[[T], R],
    tasks: Sequence[T],
    *,
    rows: Callable[[R], None],
    write: Callable[[], None],
    desc: str,
    saved: str = "the clips finished so far",
    jobs: int | None = 1,
    executor: Executor | None = None,
    checkpoint_s: float = CHECKPOINT_S,
    show_progress: bool | None = None,
    label: Callable[[T], str] = clip_label,
) -> None:
    """Run ``worker`` over ``tasks``, hand each result to ``rows``, ``write`` now and then.

    Parameters
    ----------
    worker:
        What a worker does with one task: a module-level function (it is
        pickled to process and cluster workers) that returns its result,
        a clip's failure included (:func:`failure`).
    tasks:
        One per clip to compute, picklable.
    rows:
        Called in this process with each result, in the tasks' order.
    write:
        Writes the tables of the rows taken so far (atomically): after a
        result when ``checkpoint_s`` seconds have passed since the last
        write, and once at the end whatever happened.
    desc:
        The progress bar's label (the command's name).
    saved:
        What the dead-worker message says is saved ("the transcripts
        finished so far").
    jobs:
        Worker processes of the default pool (0 or None: one per core; 1:
        this process); not used with ``executor``.
    executor:
        Any :class:`concurrent.futures.Executor` to run the workers on
        instead of the default pool.
    checkpoint_s:
        Seconds between intermediate writes.
    show_progress:
        Progress bar (default: when stderr is a terminal).
    label:
        How a task is named in the dead-worker message (default: its ``clip_id``).

    Raises
    ------
    WorkerDied
        A worker died; the message names its clip, and ``write`` has run.
    """
    last = time.monotonic()
    results = _results(
        worker,
        tasks,
        jobs=jobs,
        executor=executor,
        desc=desc,
        label=label,
        show_progress=show_progress,
    )
    try:
        for result in results:
            rows(result)
            if time.monotonic() - last >= checkpoint_s:
                write()
                last = time.monotonic()
    except WorkerDied as exc:
        raise WorkerDied(f"{exc}; {saved} are saved and a new run resumes from them") from None
    finally:
        results.close()
        write()
