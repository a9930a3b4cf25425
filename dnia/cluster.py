"""The clip-by-clip stages on a Dask cluster: ``--scheduler ADDRESS`` (or ``DNIA_SCHEDULER``).

A stage (:func:`dnia.stages.run_stage`) takes any
:class:`concurrent.futures.Executor`; this module makes one from a Dask
``distributed`` scheduler, checked before any work:

``tcp://host:port`` (or ``tls://``)
    connects to a running scheduler, waiting at most the connect timeout
    (:data:`DEFAULT_CONNECT_TIMEOUT_S`, 10 s; Dask's own is 30 s) for it and
    then for a first worker;
``local:N``
    starts a ``LocalCluster`` of N worker processes, one thread each, bound
    to 127.0.0.1, and closes it at the end.

Before any clip is sent, every worker must have the driver's versions of
dnia, faster-whisper and ctranslate2 (:data:`CHECKED_PACKAGES`: the
provenance records the driver's) and must be able to read the root's
annotation (the workers read the clips by path: the root must be on storage
every worker can read, a cluster's NFS or Lustre).  A refusal is one line
(:class:`ClusterError`, exit 2).  Workers only compute and return rows; the
driver alone writes the root.  ``distributed`` is imported only here and
only when a scheduler is given, so ``import dnia`` loads no Dask.
"""

from __future__ import annotations

import contextlib
import logging
import os
import re
from collections.abc import Callable, Iterator, Mapping
from concurrent.futures import Executor
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

from dnia.errors import DependencyError, DniaError

__all__ = [
    "CHECKED_PACKAGES",
    "DEFAULT_CONNECT_TIMEOUT_S",
    "DEFAULT_WORKER_TIMEOUT_S",
    "SCHEDULER_ENV",
    "ClusterError",
    "Scheduler",
    "check_workers",
    "cluster_executor",
    "environment_notice",
    "nanny_fix",
    "package_versions",
    "parse_scheduler",
    "refusal",
    "start_local_cluster",
    "worker_facts",
]

#: The environment variable read when ``--scheduler`` is not given.
SCHEDULER_ENV = "DNIA_SCHEDULER"
#: Seconds to wait for a scheduler to answer, and then for its first worker.
DEFAULT_CONNECT_TIMEOUT_S = 10.0
#: Seconds with no worker at all after which a run stops (``--worker-timeout``).
DEFAULT_WORKER_TIMEOUT_S = 60.0
#: Packages whose version every worker must share with the driver.
CHECKED_PACKAGES = ("dnia", "faster-whisper", "ctranslate2")
#: What the refusal of a worker that cannot read the root says.
SHARED_STORAGE = "the root must be on storage every worker can read"

_ADDRESS = re.compile(r"^(tcp|tls)://[^\s/:]+:\d{1,5}$")
_LOCAL = re.compile(r"^local:(\d+)$")


class ClusterError(DniaError):
    """A scheduler that cannot be used: unreachable, without workers, or a worker refused."""


@dataclass(frozen=True)
class Scheduler:
    """Where the workers are: a running scheduler's ``address``, or ``local_workers`` to start."""

    address: str | None = None
    local_workers: int | None = None

    def __str__(self) -> str:
        return self.address or f"local:{self.local_workers}"


def parse_scheduler(text: str) -> Scheduler:
    """``tcp://host:port`` / ``tls://host:port`` or ``local:N`` (N >= 1) as a :class:`Scheduler`.

    Raises
    ------
    ClusterError
        Any other text (the message says what was expected).
    """
    value = text.strip()
    local = _LOCAL.match(value)
    if local:
        n = int(local.group(1))
        if n < 1:
            raise ClusterError(f"--scheduler {text!r}: local:N needs at least one worker (N >= 1)")
        return Scheduler(local_workers=n)
    if _ADDRESS.match(value):
        return Scheduler(address=value)
    raise ClusterError(
        f"--scheduler {text!r}: expected tcp://HOST:PORT (a running Dask scheduler) "
        "or local:N (N worker processes on this machine)"
    )


def package_versions() -> dict[str, str | None]:
    """The installed version of each of :data:`CHECKED_PACKAGES` here (None: not installed)."""
    out: dict[str, str | None] = {}
    for name in CHECKED_PACKAGES:
        try:
            out[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            out[name] = None
    return out


def worker_facts(path: str) -> dict[str, Any]:
    """What a worker reports before any work: its package versions and whether it reads ``path``.

    Runs on each worker (``client.run``); ``readable`` is None when ``path``
    can be opened and read, else the reason in one line.
    """
    readable: str | None = None
    try:
        os.stat(path)
        with open(path, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        readable = exc.strerror or type(exc).__name__
    env = {name: os.environ[name] for name in NANNY_DEFAULTS if name in os.environ}
    return {"versions": package_versions(), "readable": readable, "environ": env}


def nanny_fix(here: Mapping[str, str] | None = None) -> str:
    """The environment to start a cluster's workers with so they run as this process.

    Dask's nannies set ``MALLOC_TRIM_THRESHOLD_`` and the thread variables
    (``distributed.nanny.pre-spawn-environ``) unless the worker's environment
    has them already; a ``None`` in that setting removes one (an empty dict
    would be merged into the defaults and change nothing).  The thread
    variables are this process's (``here``, default ``os.environ``) where it
    has them, else removed too.
    """
    here = os.environ if here is None else here
    removed = ["MALLOC_TRIM_THRESHOLD_"] + [v for v in THREAD_VARIABLES if v not in here]
    spec = ", ".join(f'"{name}": None' for name in removed)
    exports = " ".join(f"{v}={here[v]}" for v in THREAD_VARIABLES if v in here)
    fix = f"DASK_DISTRIBUTED__NANNY__PRE_SPAWN_ENVIRON='{{{spec}}}'"
    return f"{exports} {fix}" if exports else fix


def environment_notice(
    facts: Mapping[str, Mapping[str, Any]], here: Mapping[str, str] | None = None
) -> str | None:
    """One line when some workers run with Dask's nanny environment, else None.

    ``MALLOC_TRIM_THRESHOLD_`` set (Dask's nanny sets 65536) made the clip
    work 1.5x slower here; an ``OMP_NUM_THREADS`` other than this process's
    (the nanny sets 1) moves some of CTranslate2's word times by a frame
    against a run on this machine.  ``here`` is this process's environment
    (default ``os.environ``).  The line ends with :func:`nanny_fix`.
    """
    here = os.environ if here is None else here
    trimmed = sorted(
        a for a, f in facts.items() if "MALLOC_TRIM_THRESHOLD_" in f.get("environ", {})
    )
    threads = sorted(
        a
        for a, f in facts.items()
        if f.get("environ", {}).get("OMP_NUM_THREADS") != here.get("OMP_NUM_THREADS")
    )
    if not trimmed and not threads:
        return None
    said = []
    if trimmed:
        said.append(
            f"{len(trimmed)} of {len(facts)} workers run with MALLOC_TRIM_THRESHOLD_ "
            f"(e.g. {trimmed[0]}), which made the clip work 1.5x slower here"
        )
    if threads:
        said.append(
            f"{len(threads)} of {len(facts)} workers have another OMP_NUM_THREADS than this "
            f"machine (e.g. {threads[0]}), which moves some word times by a frame"
        )
    return "; ".join(said) + f" (Dask's nanny defaults): start the workers with {nanny_fix(here)}"


def check_workers(
    driver: Mapping[str, str | None], facts: Mapping[str, Mapping[str, Any]], path: str
) -> None:
    """Refuse the first worker (by address) with other versions or that cannot read ``path``.

    Parameters
    ----------
    driver:
        :func:`package_versions` of the driver.
    facts:
        Worker address -> :func:`worker_facts` of that worker.
    path:
        The path the workers were asked to read (named in the refusal).

    Raises
    ------
    ClusterError
        No worker, a version that differs, or a worker that cannot read ``path``.
    """
    if not facts:
        raise ClusterError("the scheduler has no workers")
    for address in sorted(facts):
        got = facts[address]
        for name in CHECKED_PACKAGES:
            theirs, ours = got["versions"].get(name), driver.get(name)
            if theirs != ours:
                raise ClusterError(
                    f"worker {address} has {name} {theirs or 'not installed'}, this machine "
                    f"{ours or 'not installed'}: every worker needs the driver's versions of "
                    f"{', '.join(CHECKED_PACKAGES)} (the provenance records the driver's)"
                )
        if got["readable"] is not None:
            raise ClusterError(
                f"worker {address} cannot read {path} ({got['readable']}): {SHARED_STORAGE}"
            )


def refusal(versions: dict[str, str | None], path: str) -> str | None:
    """Why this worker must not work for a driver of ``versions`` on ``path`` (None: it may).

    Runs on a worker that joins after the start (:class:`dnia.cluster_watch.JoinCheck`).
    """
    facts = worker_facts(path)
    for name in CHECKED_PACKAGES:
        theirs, ours = facts["versions"].get(name), versions.get(name)
        if theirs != ours:
            return (
                f"it has {name} {theirs or 'not installed'}, the driver {ours or 'not installed'}"
            )
    if facts["readable"] is not None:
        return f"it cannot read {path} ({facts['readable']}): {SHARED_STORAGE}"
    return None


#: The environment Dask's nannies set in a worker before it starts, for ``local:N``: none
#: of Dask's defaults.  Not OMP_NUM_THREADS=1 (and MKL's, OpenBLAS's): CTranslate2's word
#: times move by a frame with it, and the workers of ``local:N`` must give the numbers of
#: ``-j N``.  Not MALLOC_TRIM_THRESHOLD_=65536: it turns off glibc's adaptive mmap
#: threshold, so every array over 128 KiB is mapped and unmapped again; ``-j 2`` with it
#: took 27.4 s for 60 clips of ``precompute-cues`` instead of 17.5 s (2026-12-25).
LOCAL_PRE_SPAWN_ENV: dict[str, Any] = {}

#: What :func:`worker_facts` reports of a worker's environment: the variables Dask's nannies
#: set by default that change dnia's speed or numbers (:func:`environment_notice`).
NANNY_DEFAULTS = ("MALLOC_TRIM_THRESHOLD_", "OMP_NUM_THREADS")

#: The thread variables Dask's nannies set to 1 (``distributed.nanny.pre-spawn-environ``).
THREAD_VARIABLES = ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")


def start_local_cluster(n_workers: int) -> Any:
    """A ``distributed.LocalCluster`` of ``n_workers`` processes, one thread each, on 127.0.0.1.

    The workers inherit this process's environment (its thread settings:
    see :data:`LOCAL_PRE_SPAWN_ENV`), with no dashboard on a fixed port.

    Raises
    ------
    DependencyError
        ``distributed`` is not installed.
    """
    try:
        import dask  # deferred: dask (the cluster extra)
        from distributed import LocalCluster  # deferred: distributed (the cluster extra)
    except ImportError:
        raise DependencyError(
            "--scheduler needs Dask's distributed, which is not installed: "
            "pip install dnia[cluster]"
        ) from None
    with dask.config.set({"distributed.nanny.pre-spawn-environ": LOCAL_PRE_SPAWN_ENV}):
        return LocalCluster(
            n_workers=n_workers,
            threads_per_worker=1,
            processes=True,
            host="127.0.0.1",
            dashboard_address="127.0.0.1:0",
            silence_logs=logging.ERROR,
        )


def _connect(scheduler: Scheduler, timeout_s: float, stack: contextlib.ExitStack) -> Any:
    """A client of ``scheduler`` (a cluster started for ``local:N``), closed by ``stack``."""
    try:
        from distributed import Client  # deferred: distributed (the cluster extra)
    except ImportError:
        raise DependencyError(
            "--scheduler needs Dask's distributed, which is not installed: "
            "pip install dnia[cluster]"
        ) from None

    if scheduler.local_workers is not None:
        cluster = start_local_cluster(scheduler.local_workers)
        stack.callback(cluster.close)
        client = Client(cluster, set_as_default=False)
    else:
        try:
            client = Client(scheduler.address, timeout=timeout_s, set_as_default=False)
        except (OSError, TimeoutError) as exc:
            raise ClusterError(
                f"cannot reach the Dask scheduler at {scheduler} within {timeout_s:g} s "
                f"({type(exc).__name__}); is it running? (--connect-timeout S waits longer)"
            ) from None
    stack.callback(client.close)
    try:
        client.wait_for_workers(1, timeout=timeout_s)
    except (OSError, TimeoutError):
        raise ClusterError(
            f"the Dask scheduler at {scheduler} has no worker after {timeout_s:g} s"
        ) from None
    return client


@contextlib.contextmanager
def cluster_executor(
    scheduler: Scheduler,
    root_path: str | Path,
    *,
    connect_timeout_s: float = DEFAULT_CONNECT_TIMEOUT_S,
    worker_timeout_s: float = DEFAULT_WORKER_TIMEOUT_S,
    warn: Callable[[str], None] | None = None,
) -> Iterator[Executor]:
    """An executor on ``scheduler``'s workers, checked; closes what it started.

    The executor is a :class:`dnia.cluster_watch.ClusterExecutor`: its
    futures fail with :class:`~dnia.cluster_watch.NoWorkerLeft` when the
    scheduler has had no worker for ``worker_timeout_s``; a worker that
    joins later is checked as the first ones (refused: closed, and named
    through ``warn``); leaving the block (Ctrl-C included) cancels on the
    cluster what is not done, then closes the client (and a ``local:N``
    cluster, its worker processes with it).

    Parameters
    ----------
    scheduler:
        From :func:`parse_scheduler`.
    root_path:
        A file of the root every worker must read (its ``annotation.csv``),
        made absolute here.
    connect_timeout_s:
        Seconds to wait for the scheduler, and then for a first worker.
    worker_timeout_s:
        Seconds without any worker after which the clips not done fail.
    warn:
        Called with one line per late worker refused, and once with
        :func:`environment_notice`'s line when the first workers run with
        Dask's nanny environment (default: nothing).

    Raises
    ------
    ClusterError
        The scheduler cannot be reached or has no worker; a worker's versions
        differ from this machine's, or it cannot read ``root_path``.
    """
    path = str(Path(root_path).resolve())
    with contextlib.ExitStack() as stack:
        for name in ("distributed", "tornado", "asyncio"):
            logger = logging.getLogger(name)
            stack.callback(logger.setLevel, logger.level)
            logger.setLevel(logging.CRITICAL)
        client = _connect(scheduler, connect_timeout_s, stack)
        versions = package_versions()
        facts = client.run(worker_facts, path)
        check_workers(versions, facts, path)
        notice = environment_notice(facts)
        if notice and warn is not None:
            warn(notice)
        from dnia.cluster_watch import ClusterExecutor, JoinCheck  # deferred: distributed

        client.register_plugin(JoinCheck(versions, path, refusal))
        executor = ClusterExecutor(client, worker_timeout_s, warn)
        stack.callback(executor.shutdown)
        yield executor
