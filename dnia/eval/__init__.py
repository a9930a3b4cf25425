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

from typing import TYPE_CHECKING

from dnia.lazy import LazyExports

if TYPE_CHECKING:  # pragma: no cover - for type checkers only
    from dnia.eval.report.write import write_report
    from dnia.eval.run.runner import grid_modes, run_eval

__all__ = ["grid_modes", "run_eval", "write_report"]

_EXPORTS = LazyExports(
    __name__,
    {
        "dnia.eval.run.runner": ("grid_modes", "run_eval"),
        "dnia.eval.report.write": ("write_report",),
    },
)
__getattr__ = _EXPORTS.getattr
__dir__ = _EXPORTS.dir
