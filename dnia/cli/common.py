"""Helpers shared by the command modules: error handling, root arguments, output."""

from __future__ import annotations

import contextlib
import errno
import functools
import sys
from collections.abc import Callable, Iterator, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any, TypeVar

import click

from dnia.cli.guard import check_command
from dnia.cluster import (
    DEFAULT_CONNECT_TIMEOUT_S,
    DEFAULT_WORKER_TIMEOUT_S,
    SCHEDULER_ENV,
    cluster_executor,
    parse_scheduler,
)
from dnia.cues.trackers import DEFAULT_PITCH_TRACKER, pitch_tracker_choices, pitch_tracker_help
from dnia.errors import EXIT_USAGE, DniaError

if TYPE_CHECKING:
    from concurrent.futures import Executor

    from dnia.findings import Report

F = TypeVar("F", bound=Callable[..., Any])


def fail(message: str, code: int = EXIT_USAGE) -> None:
    """Print ``dnia: error: message`` on stderr (one line) and exit with ``code``."""
    click.echo(f"dnia: error: {' '.join(str(message).split())}", err=True)
    sys.exit(code)


def os_error_message(exc: OSError) -> str | None:
    """One line for an OS error a user fixes (no space, no permission, read-only), else ``None``.

    The line names the file where the error carries one; :mod:`dnia.fsutil`
    attaches it to errors of ``write()``, which carry none of their own.
    """
    where = exc.filename or "the output"
    if exc.errno in (errno.ENOSPC, errno.EDQUOT):
        return f"no space left on the device writing {where}"
    if exc.errno == errno.EROFS:
        return f"cannot write {where}: the file system is read-only"
    if exc.errno in (errno.EACCES, errno.EPERM):
        return f"{where}: permission denied"
    if exc.errno == errno.EFBIG:
        return f"cannot write {where}: file too large for the file system"
    return None


def handle_errors(fn: F) -> F:
    """Check the command's paths and numbers first (:mod:`dnia.cli.guard`), then run it,
    turning :class:`DniaError` and OS errors a user fixes into one line and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            check_command(click.get_current_context(silent=True))
            return fn(*args, **kwargs)
        except DniaError as exc:
            fail(str(exc), exc.exit_code)
        except OSError as exc:
            message = os_error_message(exc)
            if message is None:
                raise
            fail(message)
        except KeyboardInterrupt:
            fail("interrupted", 130)

    return wrapper  # type: ignore[return-value]


#: ``ROOT`` argument: a DNIA root folder; the library checks it and names what is wrong.
root_argument = click.argument("root", type=click.Path(path_type=str))

jobs_option = click.option(
    "--jobs",
    "-j",
    type=click.IntRange(min=0),
    default=0,
    show_default=True,
    help="Worker processes; 0 means one per CPU core.",
)

SCHEDULER_HELP = (
    "Run the clips on a Dask cluster instead of -j's process pool (pip install "
    "dnia[cluster]): tcp://HOST:PORT connects to a running scheduler, local:N starts N "
    f"worker processes (one thread each) on 127.0.0.1.  Also read from {SCHEDULER_ENV}.  "
    "Workers read the clips by path (the root must be on storage every worker can read) "
    "and need this machine's dnia, faster-whisper and ctranslate2 versions; this process "
    "alone writes the root.  A worker that joins later is checked the same way before it "
    "gets work (refused: it is closed, with its nanny, and named on stderr; the run goes on "
    "with the others).  Workers started with Dask's nanny defaults (MALLOC_TRIM_THRESHOLD_, "
    "OMP_NUM_THREADS=1: slower, word times a frame off) are named in one warning line "
    "with the environment to start them with.  Not together with -j; the models' threads "
    "are shared out as "
    "for -j 0 (local:N: as for -j N).  Ctrl-C cancels the cluster's work (local:N: its "
    "workers stop) and keeps the clips done, as with -j."
)


def scheduler_options(fn: F) -> F:
    """The ``--scheduler`` (or ``DNIA_SCHEDULER``), ``--connect-timeout`` and
    ``--worker-timeout`` options."""
    fn = click.option(
        "--worker-timeout",
        "worker_timeout_s",
        type=click.FloatRange(min=0, min_open=True),
        default=DEFAULT_WORKER_TIMEOUT_S,
        show_default=True,
        help="With --scheduler: when the cluster has had no worker for this many seconds, "
        "stop (exit 2) naming the clips not done; those done are kept and the same command "
        "again finishes the rest.",
    )(fn)
    fn = click.option(
        "--connect-timeout",
        "connect_timeout_s",
        type=click.FloatRange(min=0, min_open=True),
        default=DEFAULT_CONNECT_TIMEOUT_S,
        show_default=True,
        help="With --scheduler tcp://: seconds to wait for the scheduler, then for a worker.",
    )(fn)
    return click.option(
        "--scheduler",
        envvar=SCHEDULER_ENV,
        default=None,
        metavar="tcp://HOST:PORT|local:N",
        help=SCHEDULER_HELP,
    )(fn)


@contextlib.contextmanager
def stage_executor(
    scheduler: str | None,
    connect_timeout_s: float,
    jobs: int,
    annotation: Path,
    worker_timeout_s: float = DEFAULT_WORKER_TIMEOUT_S,
) -> Iterator[tuple[Executor | None, int]]:
    """The executor and ``jobs`` a stage runs with: the process pool's, or a cluster's.

    Without a scheduler: ``(None, jobs)``.  With one: ``-j`` given too is
    refused (one line, exit 2); the cluster is checked against ``annotation``
    (every worker must read it, :func:`dnia.cluster.cluster_executor`) and
    closed at the end; ``jobs`` is N for ``local:N`` (the cores are shared
    between N workers) and 0 otherwise (one thread per worker).  The run
    stops when no worker is left for ``worker_timeout_s`` seconds; a late
    worker refused is named on stderr.
    """
    if not scheduler:
        yield None, jobs
        return
    ctx = click.get_current_context()
    if ctx.get_parameter_source("jobs") is not click.core.ParameterSource.DEFAULT:
        source = ctx.get_parameter_source("scheduler")
        where = (
            f" ({SCHEDULER_ENV} is set)" if source is click.core.ParameterSource.ENVIRONMENT else ""
        )
        fail(
            f"give -j N or --scheduler{where}, not both: the cluster's workers replace -j's processes"
        )
    parsed = parse_scheduler(scheduler)
    with cluster_executor(
        parsed,
        annotation,
        connect_timeout_s=connect_timeout_s,
        worker_timeout_s=worker_timeout_s,
        warn=lambda line: click.echo(f"dnia: warning: {line}", err=True),
    ) as executor:
        yield executor, parsed.local_workers or 0


#: ``--max-duration-s``: the longest clip ``transcribe``, ``decide`` and ``ingest --recordings``
#: take, checked from the file's header before decoding (:mod:`dnia.audio.clip_file`).
MAX_DURATION_HELP = (
    "Refuse a clip longer than this many seconds (read from its header, before decoding)."
)


def max_duration_option(help: str = MAX_DURATION_HELP) -> Callable[[F], F]:
    """The ``--max-duration-s`` option (seconds, finite, > 0; default 600)."""
    return click.option(
        "--max-duration-s",
        "max_duration_s",
        type=click.FloatRange(min=0, min_open=True),
        default=600.0,
        show_default=True,
        help=help,
    )


#: ``--progress/--no-progress`` of every command that works clip by clip or prompt by prompt.
PROGRESS_HELP = (
    "Progress on stderr: a bar on a terminal; elsewhere (a pipe, a notebook, nohup, CI) a "
    "line every 5 % or 30 s with the time elapsed and an estimate, from 10 s in.  "
    "--no-progress: none; --progress: from the start."
)


def _set_progress(ctx: click.Context, param: click.Parameter, value: bool | None) -> None:
    from dnia.progress import set_default  # deferred: tqdm, which --help does not load

    set_default(value)


#: The option on commands whose progress is reported below the library's calls: it sets
#: the process's default (:func:`dnia.progress.set_default`) instead of a parameter.
progress_option = click.option(
    "--progress/--no-progress",
    default=None,
    expose_value=False,
    callback=_set_progress,
    help=PROGRESS_HELP,
)


#: ``--rho``: how votes become the label distributions (``dnia export``, ``dnia eval``).
rho_option = click.option(
    "--rho",
    type=click.Choice(("votes", "dawid-skene")),
    default="votes",
    show_default=True,
    help="How votes (--votes, else ROOT/votes/) become label_distribution: votes "
    "(normalised counts, smoothed where a count is zero) or dawid-skene (the "
    "Dawid-Skene posterior, weighing each listener by their estimated reliability). "
    "Clips without votes keep their majority label.",
)


#: ``--limit``: how many findings the table shows (``dnia validate``, ``dnia normalise``).
limit_option = click.option(
    "--limit",
    type=click.IntRange(min=1),
    default=50,
    show_default=True,
    help="Findings shown in the table (the JSON has all).",
)


def finish_report(report: Report, json_path: str | None) -> None:
    """Print the verdict line, write the JSON report if asked, and exit with the report's code."""
    n_err, n_warn = len(report.errors), len(report.warnings)
    click.echo(f"{'OK' if report.ok else 'FAILED'}: {n_err} errors, {n_warn} warnings")
    if json_path:
        report.write_json(json_path)
    sys.exit(report.exit_code)


class TableChoice(click.Choice):
    """A ``click.Choice`` whose names are read from a registry each time they are used.

    So a name registered after the command module was imported (a test's, a
    plugin's) is accepted, and one removed is refused.
    """

    def __init__(self, names: Callable[[], Sequence[str]]) -> None:
        self._names = names
        super().__init__(tuple(names()))

    @property  # type: ignore[override]
    def choices(self) -> tuple[str, ...]:
        return tuple(self._names())

    @choices.setter
    def choices(self, value: Any) -> None:
        """Ignored: the choices are always the registry's."""


class TableHelpOption(click.Option):
    """A ``click.Option`` whose help is written from a registry each time help is shown."""

    def __init__(self, *args: Any, help_from: Callable[[], str], **kwargs: Any) -> None:
        self._help_from = help_from
        super().__init__(*args, help=help_from(), **kwargs)

    def get_help_record(self, ctx: click.Context) -> tuple[str, str] | None:
        self.help = self._help_from()
        return super().get_help_record(ctx)


class TableHelpCommand(click.Command):
    """A ``click.Command`` whose help is written from a registry each time it is shown."""

    def __init__(self, *args: Any, help_from: Callable[[], str], **kwargs: Any) -> None:
        self._help_from = help_from
        kwargs.pop("help", None)  # click.command passes the function's docstring
        super().__init__(*args, help=help_from(), **kwargs)

    def format_help_text(self, ctx: click.Context, formatter: click.HelpFormatter) -> None:
        self.help = self._help_from()
        super().format_help_text(ctx, formatter)


def pitch_tracker_option() -> Callable[[F], F]:
    """The ``--pitch-tracker`` option: a name of :data:`dnia.cues.trackers.PITCH_TRACKERS`."""
    return click.option(
        "--pitch-tracker",
        cls=TableHelpOption,
        type=TableChoice(pitch_tracker_choices),
        default=DEFAULT_PITCH_TRACKER,
        show_default=True,
        help_from=pitch_tracker_help,
    )
