"""Helpers shared by the command modules: error handling, root arguments, output."""

from __future__ import annotations

import functools
import sys
from collections.abc import Callable
from typing import Any, TypeVar

import click

from dnia.errors import EXIT_USAGE, DniaError

F = TypeVar("F", bound=Callable[..., Any])


def fail(message: str, code: int = EXIT_USAGE) -> None:
    """Print ``dnia: error: message`` on stderr (one line) and exit with ``code``."""
    click.echo(f"dnia: error: {' '.join(str(message).split())}", err=True)
    sys.exit(code)


def handle_errors(fn: F) -> F:
    """Turn :class:`DniaError` (and a full disk) into a one-line message and its exit code."""

    @functools.wraps(fn)
    def wrapper(*args: Any, **kwargs: Any) -> Any:
        try:
            return fn(*args, **kwargs)
        except DniaError as exc:
            fail(str(exc), exc.exit_code)
        except OSError as exc:
            if exc.errno == 28:  # ENOSPC
                fail(f"no space left on the device writing {exc.filename or 'output'}")
            raise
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
