"""Helpers shared by the command modules: error handling, root arguments, output."""

from __future__ import annotations

import errno
import functools
import sys
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, TypeVar

import click

from dnia.errors import EXIT_USAGE, DniaError

if TYPE_CHECKING:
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
    """Turn :class:`DniaError` and OS errors a user fixes into one line and exit code 2."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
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
