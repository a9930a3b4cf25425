"""The paper's evaluation pipeline: prompts -> scorers -> metrics -> report.

Packages: :mod:`dnia.eval.options` (stage 1, ``dnia options``),
:mod:`dnia.eval.scorers` (``hf:``, ``openai:``, baselines),
:mod:`dnia.eval.run` (``dnia eval``: the runner and what it reads),
:mod:`dnia.eval.report` (tables and figures of a results folder).

``from dnia.eval import run_eval, grid_modes, write_report`` works and loads
the runner or the report only when a name is first used (as
``lm_eval/__init__.py`` does), so ``import dnia.eval`` stays cheap.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # pragma: no cover - for type checkers only
    from dnia.eval.report.write import write_report
    from dnia.eval.run.runner import grid_modes, run_eval

#: The names this package exposes and the module each one is defined in.
_LAZY = {
    "run_eval": "dnia.eval.run.runner",
    "grid_modes": "dnia.eval.run.runner",
    "write_report": "dnia.eval.report.write",
}

__all__ = ["grid_modes", "run_eval", "write_report"]


def __getattr__(name: str) -> Any:
    """Import ``run_eval``, ``grid_modes`` or ``write_report`` on first use."""
    if name in _LAZY:
        value = getattr(import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted([*globals(), *_LAZY])
