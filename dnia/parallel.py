"""Run a function over many items in worker processes, in order, with a progress bar.

Shared by every command that works clip by clip (validate, manifest,
normalise, precompute-cues).  ``jobs=1`` runs in this process, which keeps
tracebacks simple and costs no start-up; ``jobs=0`` means one per CPU core.
"""

from __future__ import annotations

import os
import sys
from collections.abc import Callable, Iterable, Iterator, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import TypeVar

from tqdm import tqdm

T = TypeVar("T")
R = TypeVar("R")


def _die_with_parent(parent_pid: int) -> None:
    """Worker initializer: on Linux, ask for SIGKILL when the parent dies.

    Without it a worker of a parent killed with SIGKILL lives on, blocked on
    its queue.  Elsewhere this does nothing (the pool's own shutdown applies).
    """
    if not sys.platform.startswith("linux"):
        return
    try:
        import ctypes
        import signal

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
    """A tqdm bar on stderr, shown only when stderr is a terminal unless ``enabled``."""
    if enabled is None:
        enabled = sys.stderr.isatty()
    return iter(
        tqdm(iterable, total=total, desc=desc, unit="clip", disable=not enabled, leave=False)
    )


def map_ordered(
    fn: Callable[[T], R],
    items: Sequence[T],
    *,
    jobs: int | None = 1,
    desc: str = "clips",
    show_progress: bool | None = None,
) -> Iterator[R]:
    """Yield ``fn(item)`` for each item, in order, using ``jobs`` processes.

    ``fn`` must be a module-level function (it is pickled to the workers).
    Results are yielded as soon as they are ready in order, so a caller can
    write each one out (and resume later) without waiting for the rest.
    """
    n = resolve_jobs(jobs)
    if n == 1 or len(items) <= 1:
        yield from progress(map(fn, items), total=len(items), desc=desc, enabled=show_progress)
        return
    chunk = max(1, min(8, len(items) // (n * 4) or 1))
    with ProcessPoolExecutor(
        max_workers=min(n, len(items)), initializer=_die_with_parent, initargs=(os.getpid(),)
    ) as pool:
        results = pool.map(fn, items, chunksize=chunk)
        yield from progress(results, total=len(items), desc=desc, enabled=show_progress)
