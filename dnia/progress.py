"""Progress of the commands that work clip by clip or prompt by prompt, on a terminal or not.

:func:`progress_bar` is the one factory every such command uses.  Where
stderr is a terminal it is a tqdm bar.  Where it is not (a notebook's
captured stderr, ``nohup``, CI, a pipe) a bar would be one line rewritten in
place, or nothing at all, so it is :class:`LineProgress`: plain lines, once
the work has gone on for :data:`QUIET_FIRST_S` seconds (a short run prints
nothing), then at every :data:`STEP_PERCENT` % or :data:`EVERY_S` seconds,
whichever comes first, and a last line when it ends::

    options: 12/200 clips (6 %), 0:04:01 elapsed, about 1:02:50 left

``enabled=False`` (``--no-progress``) shows nothing; ``enabled=True``
(``--progress``) shows the bar or the lines from the start.
``DNIA_PROGRESS_QUIET_S`` sets :data:`QUIET_FIRST_S` (seconds, 0 for
lines from the first item).
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Iterable, Iterator
from typing import Any, TextIO

from tqdm import tqdm

#: Seconds a run without a terminal works before its first progress line.
QUIET_FIRST_S = 10.0
#: A line at least every this many percent of the work ...
STEP_PERCENT = 5.0
#: ... or every this many seconds, whichever comes first.
EVERY_S = 30.0
#: The environment variable that sets :data:`QUIET_FIRST_S`.
QUIET_ENV = "DNIA_PROGRESS_QUIET_S"

#: What ``enabled=None`` means in this process: None (the default: a bar on a terminal,
#: lines elsewhere), or what a command's ``--progress/--no-progress`` set (:func:`set_default`).
_default: bool | None = None


def set_default(enabled: bool | None) -> None:
    """What progress reports that are not told otherwise do in this process: show (True),
    hide (False) or decide by the terminal (None); the CLI's ``--progress/--no-progress``."""
    global _default
    _default = enabled


def _clock(seconds: float) -> str:
    s = round(seconds)
    return f"{s // 3600}:{s % 3600 // 60:02d}:{s % 60:02d}"


def _amount(n: float, unit: str) -> str:
    if unit == "B":
        return f"{n / 1e6:.1f} MB"
    return f"{int(n)}"


class LineProgress:
    """A progress report in plain lines on a stream that is not a terminal (module docstring).

    It offers what dnia uses of a tqdm bar: ``update``, ``close``, use as a
    context manager and iteration over a wrapped iterable.
    """

    def __init__(
        self,
        iterable: Iterable[Any] | None = None,
        *,
        total: int | None,
        desc: str,
        unit: str = "clip",
        quiet_first_s: float | None = None,
        file: TextIO | None = None,
        initial: float = 0,
    ) -> None:
        self.iterable = iterable
        self.total = total
        self.desc = desc
        self.unit = unit
        self.n = initial
        self.file = file
        self.start = time.monotonic()
        self.quiet_first_s = quiet_first_s if quiet_first_s is not None else _quiet_first_s()
        self._last_line_at: float | None = None
        self._last_percent = -STEP_PERCENT
        self._closed = False

    def __iter__(self) -> Iterator[Any]:
        if self.iterable is None:
            raise TypeError("this progress report wraps no iterable")
        try:
            for item in self.iterable:
                self.update(1)  # an item handed out is done (the caller may stop after it)
                yield item
        finally:
            self.close()

    def __enter__(self) -> LineProgress:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def update(self, n: float = 1) -> None:
        """``n`` more items done; a line where one is due."""
        self.n += n
        now = time.monotonic()
        elapsed = now - self.start
        if elapsed < self.quiet_first_s or (self.total and self.n >= self.total):
            return  # quiet yet, or the work is done: close() writes the last line
        percent = 100.0 * self.n / self.total if self.total else 0.0
        due_by_time = self._last_line_at is None or now - self._last_line_at >= EVERY_S
        if percent - self._last_percent >= STEP_PERCENT or due_by_time:
            self._line(elapsed)
            self._last_line_at = now
            self._last_percent = percent

    def close(self) -> None:
        """A last line (where any was printed, or the run was long enough for one)."""
        if self._closed:
            return
        self._closed = True
        elapsed = time.monotonic() - self.start
        if self._last_line_at is not None or elapsed >= self.quiet_first_s:
            self._line(elapsed, done=True)

    def _line(self, elapsed: float, done: bool = False) -> None:
        unit = self.unit if self.unit == "B" else self.unit + ("" if self.n == 1 else "s")
        if self.total:
            amount = f"{_amount(self.n, self.unit)}/{_amount(self.total, self.unit)}"
            if self.unit != "B":
                amount += f" {unit}"
            amount += f" ({100.0 * self.n / self.total:.0f} %)"
        else:
            amount = f"{_amount(self.n, self.unit)} {unit}"
        text = f"{self.desc}: {amount}, {_clock(elapsed)} elapsed"
        if done:
            text += ", done" if not self.total or self.n >= self.total else ", stopped"
        elif self.total and self.n:
            left = elapsed * (self.total - self.n) / self.n
            text += f", about {_clock(left)} left"
        stream = self.file or sys.stderr
        print(text, file=stream, flush=True)


def _quiet_first_s() -> float:
    value = os.environ.get(QUIET_ENV)
    if value is None:
        return QUIET_FIRST_S
    try:
        seconds = float(value)
    except ValueError:
        return QUIET_FIRST_S
    return seconds if seconds >= 0 else QUIET_FIRST_S


def progress_bar(
    iterable: Iterable[Any] | None = None,
    *,
    total: int | None,
    desc: str,
    unit: str = "clip",
    enabled: bool | None = None,
    leave: bool = False,
    initial: float = 0,
    **tqdm_options: Any,
) -> Any:
    """A tqdm bar where stderr is a terminal, else :class:`LineProgress` (module docstring).

    ``enabled``: None shows progress (a bar on a terminal, lines elsewhere,
    after :data:`QUIET_FIRST_S`), True shows it from the start, False shows
    nothing.  ``initial``: the amount done before (a resumed download).
    ``tqdm_options`` go to the bar only (``unit_scale``, ...).
    """
    if enabled is None:
        enabled = _default
    if enabled is False or total == 0:
        return tqdm(iterable, total=total, desc=desc, unit=unit, disable=True)
    if sys.stderr.isatty():
        return tqdm(
            iterable,
            total=total,
            desc=desc,
            unit=unit,
            leave=leave,
            initial=initial,
            **tqdm_options,
        )
    quiet = 0.0 if enabled else None
    return LineProgress(
        iterable, total=total, desc=desc, unit=unit, quiet_first_s=quiet, initial=initial
    )
