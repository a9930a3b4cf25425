"""The executor of a Dask cluster's stage: workers gone, late workers, Ctrl-C.

:class:`ClusterExecutor` is the :class:`concurrent.futures.Executor` that
:func:`dnia.cluster.cluster_executor` yields.  Each submission is a Dask
future on the client, mirrored by a standard future, and a thread watches
the scheduler every :data:`POLL_S` seconds:

- **No worker left.**  When the scheduler has had no worker for
  ``worker_timeout_s`` seconds (``--worker-timeout``; Dask itself would wait
  for ever), every future not done fails with :class:`NoWorkerLeft`, a
  :class:`~concurrent.futures.BrokenExecutor`, so the stage ends as when a
  process pool breaks: one line naming the clips not done, the tables of
  those done written (:func:`dnia.stages.run_stage`).
- **Workers that join later** are checked as the first ones were
  (:class:`JoinCheck`, a Dask worker plugin whose ``setup`` runs on every
  worker, present or to come, before it takes work): one with other versions
  or that cannot read the root closes itself and its nanny (so it is not
  started again), is named on this process's stderr, and the run goes on
  with the others; a clip sent to it before it closed is sent elsewhere.
- **Ctrl-C**: :meth:`ClusterExecutor.shutdown` cancels every Dask future
  not done, so the cluster stops this run's work.

This module imports ``distributed``: :mod:`dnia.cluster` imports it only
when a scheduler is given, after checking that the extra is installed.
"""

from __future__ import annotations

import contextlib
import threading
import time
from collections.abc import Callable
from concurrent.futures import BrokenExecutor, Executor, Future
from typing import Any

from distributed import Reschedule, get_worker
from distributed.diagnostics.plugin import WorkerPlugin

__all__ = ["POLL_S", "REFUSED_TOPIC", "ClusterExecutor", "JoinCheck", "NoWorkerLeft"]

#: Seconds between two looks at the scheduler's workers.
POLL_S = 0.5
#: The Dask event topic on which a refused late worker says why.
REFUSED_TOPIC = "dnia-refused-worker"
#: The attribute a refused worker carries (its reason), read by the clips sent to it.
_REFUSED_ATTR = "_dnia_refused"


class NoWorkerLeft(BrokenExecutor):
    """The cluster had no worker for the worker timeout; the clips not done cannot run."""


def _no_tqdm_process_lock() -> None:
    """Keep tqdm (a model download's bar) from creating a multiprocessing lock here.

    A worker closed mid-clip (Ctrl-C on the driver) would leave that
    semaphore to the driver's resource tracker, which then warns about
    "leaked semaphore objects" on the driver's stderr after its one line.
    Threads of a worker keep tqdm's thread lock.
    """
    try:
        from tqdm.std import TqdmDefaultWriteLock  # deferred: tqdm, as a worker has it
    except ImportError:
        return
    if not hasattr(TqdmDefaultWriteLock, "mp_lock"):
        TqdmDefaultWriteLock.mp_lock = None


class JoinCheck(WorkerPlugin):
    """A worker plugin: on every worker, now and joining later, check versions and the root.

    Registered with ``client.register_plugin``; ``refusal(versions, path)``
    (:func:`dnia.cluster.refusal`) says why a worker may not work for a
    driver of ``versions`` on ``path``, or None.  A worker that fails logs the reason on
    :data:`REFUSED_TOPIC`, marks itself refused (a clip it still gets is
    rescheduled) and closes with its nanny.
    """

    name = "dnia-join-check"

    def __init__(
        self,
        versions: dict[str, str | None],
        path: str,
        refusal: Callable[[dict[str, str | None], str], str | None],
    ) -> None:
        self.versions = dict(versions)
        self.path = path
        self.refusal = refusal

    def setup(self, worker: Any) -> None:
        """Run on the worker before it takes work; close it if refused."""
        _no_tqdm_process_lock()
        why = self.refusal(self.versions, self.path)
        if why is None:
            return
        setattr(worker, _REFUSED_ATTR, why)
        worker.log_event(REFUSED_TOPIC, {"worker": worker.address, "why": why})
        worker.loop.add_callback(worker.close, nanny=True, reason="dnia: refused")


def checked_call(fn: Callable[[Any], Any], task: Any) -> Any:
    """Run ``fn(task)`` on a worker, unless the worker was refused (then elsewhere)."""
    if getattr(get_worker(), _REFUSED_ATTR, None) is not None:
        raise Reschedule()
    return fn(task)


class _Mirror(Future):
    """A standard future mirroring a Dask future; cancelling it cancels the Dask one."""

    def __init__(self, inner: Any) -> None:
        super().__init__()
        self.inner = inner

    def cancel(self) -> bool:
        self.inner.cancel()
        return super().cancel()


class ClusterExecutor(Executor):
    """Run tasks on a Dask client's workers; fail them when no worker is left.

    Parameters
    ----------
    client:
        A connected ``distributed.Client``.
    worker_timeout_s:
        Seconds without any worker after which the futures not done fail
        with :class:`NoWorkerLeft`.
    warn:
        Called with one line for each worker refused after the start.
    """

    def __init__(
        self, client: Any, worker_timeout_s: float, warn: Callable[[str], None] | None = None
    ) -> None:
        self._client = client
        self._timeout_s = worker_timeout_s
        self._warn = warn or (lambda line: None)
        self._lock = threading.Lock()
        self._pending: set[_Mirror] = set()
        self._broken: NoWorkerLeft | None = None
        self._stop = threading.Event()
        self._seen_refusals = 0
        self._watch = threading.Thread(target=self._watchdog, name="dnia-workers", daemon=True)
        self._watch.start()

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> Future:
        """Send ``fn(task)`` (one positional argument) to the cluster; a standard future."""
        if kwargs or len(args) != 1:
            raise TypeError("ClusterExecutor.submit takes fn and one task")
        with self._lock:
            if self._broken is not None:
                raise self._broken
            inner = self._client.submit(checked_call, fn, args[0], pure=False)
            outer = _Mirror(inner)
            self._pending.add(outer)
        inner.add_done_callback(lambda f: self._settle(outer, f))
        return outer

    def _settle(self, outer: _Mirror, inner: Any) -> None:
        """Copy a finished Dask future's outcome to ``outer`` (a client thread)."""
        with self._lock:
            self._pending.discard(outer)
        if outer.done():
            return
        try:
            if inner.status == "cancelled":
                outer.cancel()
                return
            error = inner.exception()
            if error is not None:
                outer.set_exception(error)
            else:
                outer.set_result(inner.result())
        except Exception as exc:  # the client is closing, the scheduler gone
            if not outer.done():
                outer.set_exception(exc)

    def _workers(self) -> int:
        """How many workers the scheduler has (0 when it does not answer)."""
        try:
            return len(self._client.nthreads())
        except Exception:
            return 0

    def _report_refusals(self) -> None:
        """Name on stderr the late workers refused since the last look."""
        try:
            events = self._client.get_events(REFUSED_TOPIC)
        except Exception:
            return
        for _, msg in list(events)[self._seen_refusals :]:
            self._warn(f"worker {msg['worker']} joined and was refused: {msg['why']}")
        self._seen_refusals = max(self._seen_refusals, len(events))

    def _watchdog(self) -> None:
        """Fail the futures not done once no worker has been there for the timeout."""
        since: float | None = None
        while not self._stop.wait(POLL_S):
            self._report_refusals()
            if self._workers():
                since = None
                continue
            now = time.monotonic()
            since = now if since is None else since
            if now - since >= self._timeout_s:
                self._break(
                    NoWorkerLeft(
                        f"no worker was left on the cluster for {self._timeout_s:g} s "
                        "(--worker-timeout)"
                    )
                )
                return

    def _break(self, error: NoWorkerLeft) -> None:
        """Fail every future not done with ``error`` and cancel its Dask future."""
        with self._lock:
            self._broken = error
            pending, self._pending = list(self._pending), set()
        for outer in pending:
            if not outer.done():
                outer.set_exception(error)
        with contextlib.suppress(Exception):
            self._client.cancel([o.inner for o in pending])

    def shutdown(self, wait: bool = True, *, cancel_futures: bool = False) -> None:
        """Stop watching; cancel on the cluster every future not done (always)."""
        self._stop.set()
        with self._lock:
            pending, self._pending = list(self._pending), set()
        if pending:
            with contextlib.suppress(Exception):
                self._client.cancel([o.inner for o in pending])
        for outer in pending:
            Future.cancel(outer)
        if wait and self._watch is not threading.current_thread():
            self._watch.join()
