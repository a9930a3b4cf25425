"""Exceptions with a one-line, user-facing message and the exit code to use.

Every error a user can cause (a bad path, a malformed annotation row, a model
that is not installed) is raised as a :class:`DniaError` subclass.  The CLI
prints ``str(error)`` on one line and exits with ``error.exit_code``; it never
shows a traceback for these.  Exit codes (docs/commands.md):
0 clean, 1 the data failed a check or there is nothing to do, 2 usage or
input error.
"""

from __future__ import annotations

from collections.abc import Sequence

EXIT_OK = 0
EXIT_FINDINGS = 1
EXIT_USAGE = 2


def few(ids: Sequence[str], shown: int = 5) -> str:
    """The first ``shown`` of ``ids`` comma separated, and how many more: for one-line messages."""
    ids = list(ids)
    more = f" and {len(ids) - shown} more" if len(ids) > shown else ""
    return ", ".join(ids[:shown]) + more


class DniaError(Exception):
    """Base class: a problem the user can fix, reported without a traceback."""

    exit_code: int = EXIT_USAGE

    def __init__(self, message: str) -> None:
        # Keep the message on one line: the CLI prints it as a single line.
        super().__init__(" ".join(str(message).split()))


class RootError(DniaError):
    """A DNIA root is missing, unreadable or not laid out as docs/architecture.md says."""


class AnnotationError(DniaError):
    """An annotation CSV cannot be read: names the file, the row and the field."""

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        row: int | None = None,
        field: str | None = None,
    ) -> None:
        super().__init__(message)
        self.file = file
        self.row = row
        self.field = field


class AudioError(DniaError):
    """An audio file cannot be read or decoded."""


class DependencyError(DniaError):
    """An optional dependency or model is not installed; says how to get it."""


class StaleTableError(DniaError):
    """A derived table was computed from audio that has changed since."""


class NothingToDoError(DniaError):
    """The command found nothing to work on (no clip has audio); it wrote nothing."""

    exit_code: int = EXIT_FINDINGS
