"""Run a function over many items in worker processes, in order, with a progress bar.

Shared by every command that works clip by clip (validate, manifest,
normalise, precompute-cues).  ``jobs=1`` runs in this process, which keeps
tracebacks simple and costs no start-up; ``jobs=0`` means one per CPU core.
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import time
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool
from typing import Any, TypeVar

from dnia.errors import DniaError
from dnia.progress import progress_bar

T = TypeVar("T")
R = TypeVar("R")


class WorkerDied(DniaError):
    """A worker process died (the OOM killer, a signal); names the item it was working on."""


#: In a worker: the shared array where item ``i``'s slot holds the pid working on it,
#: then -1 once its result is on the way back.
_STATE: Any = None
#: In a worker: the function and the items (set by the initializer).
_FN: Any = None
_ITEMS: Any = None


def _init_worker(parent_pid: int, state: Any, fn: Callable, items: Sequence) -> None:
    global _STATE, _FN, _ITEMS
    _STATE, _FN, _ITEMS = state, fn, items
    _die_with_parent(parent_pid)


def _run_index(i: int) -> Any:
    _STATE[i] = os.getpid()
    result = _FN(_ITEMS[i])
    _STATE[i] = -1
    return result


def _signal_name(code: int | None) -> str:
    if code is None or code >= 0:
        return f"exit status {code}"
    try:
        return f"signal {signal.Signals(-code).name}"
    except ValueError:
        return f"signal {-code}"


def _exit_codes(processes: Sequence[Any], wait_s: float = 5.0) -> dict[int, int | None]:
    """pid -> exit code of the pool's processes, waiting up to ``wait_s`` s in all.

    The pool's own thread reaps its workers at the same time: a ``join`` that
    loses that race sees no exit code although the process is gone, and the
    code appears on the shared process object a moment later, so it is read
    again until it is there (or the time is up: a worker still running).
    """
    deadline = time.monotonic() + wait_s
    for p in processes:
        p.join(timeout=max(0.0, min(1.0, deadline - time.monotonic())))
    exits: dict[int, int | None] = {}
    for p in processes:
        code = p.exitcode
        while code is None and time.monotonic() < deadline:
            time.sleep(0.05)
            code = p.exitcode
        exits[p.pid] = code
    return exits


def _died(
    pool: ProcessPoolExecutor, state: Any, items: Sequence, done: int, label: Callable[[Any], str]
) -> WorkerDied:
    """Which item a dead worker held, from the pids the workers wrote and their exit codes."""
    exits = _exit_codes(list(getattr(pool, "_processes", {}).values()))
    running = [(i, state[i]) for i in range(done, len(items)) if state[i] > 0]
    # Workers the pool itself stopped after the death end with SIGTERM; the dead one did not.
    culprits = [(i, pid) for i, pid in running if exits.get(pid) != -signal.SIGTERM]
    if len(culprits) == 1:
        i, pid = culprits[0]
        how = _signal_name(exits.get(pid))
        where = f"the worker working on {label(items[i])} died ({how}"
    elif running:
        where = (
            "a worker died while these were in progress: "
            + ", ".join(label(items[i]) for i, _ in running)
            + " ("
        )
    else:
        where = "a worker process died ("
    return WorkerDied(
        f"{where}; out of memory? try fewer --jobs); the {done} items before it are done, "
        "and running the same command again finishes the rest"
    )


def _die_with_parent(parent_pid: int) -> None:
    """Worker initializer: on Linux, ask for SIGKILL when the parent dies.

    Without it a worker of a parent killed with SIGKILL lives on, blocked on
    its queue.  Elsewhere this does nothing (the pool's own shutdown applies).
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL)
        if os.getppid() != parent_pid:  # the parent died before prctl took effect
            os._exit(1)
    except (OSError, AttributeError):
        pass


def resolve_jobs(jobs: int | None) -> int:
    """Number of worker processes: ``None`` or 0 -> CPU cores available to us."""
    if jobs is None or jobs <= 0:
        try:
            return max(1, len(os.sched_getaffinity(0)))
        except AttributeError:  # pragma: no cover - not Linux
            return max(1, os.cpu_count() or 1)
    return jobs


def progress(
    iterable: Iterable[T], *, total: int | None, desc: str, enabled: bool | None = None
) -> Iterator[T]:
    """Progress on stderr (:func:`dnia.progress.progress_bar`: a bar on a terminal, lines
    elsewhere; ``enabled`` False shows nothing)."""
    return iter(progress_bar(iterable, total=total, desc=desc, unit="clip", enabled=enabled))


def map_ordered(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    jobs: int | None = 1,
    desc: str = "clips",
    show_progress: bool | None = None,
    label: Callable[[T], str] | None = None,
) -> Iterator[R]:
    """Yield ``fn(item)`` for each item, in order, using ``jobs`` processes.

    ``fn`` must be a module-level function (it is pickled to the workers).
    Results are yielded as soon as they are ready in order, so a caller can
    write each one out (and resume later) without waiting for the rest.

    Raises
    ------
    WorkerDied
        When a worker process dies (killed by the OOM killer or a signal):
        the message names the item it was working on (``label(item)``,
        default ``str(item)``); every result before it has been yielded.
    """
    n = resolve_jobs(jobs)
    if n == 1 or len(items) <= 1:
        yield from progress(map(fn, items), total=len(items), desc=desc, enabled=show_progress)
        return
    name = label or str
    chunk = max(1, min(8, len(items) // (n * 4) or 1))
    ctx = multiprocessing.get_context()
    state = ctx.Array(ctypes.c_long, len(items), lock=False)
    done = 0
    with ProcessPoolExecutor(
        max_workers=min(n, len(items)),
        mp_context=ctx,
        initializer=_init_worker,
        initargs=(os.getpid(), state, fn, items),
    ) as pool:
        results = pool.map(_run_index, range(len(items)), chunksize=chunk)
        try:
            for result in progress(results, total=len(items), desc=desc, enabled=show_progress):
                done += 1
                yield result
        except BrokenProcessPool:
            raise _died(pool, state, items, done, name) from None
