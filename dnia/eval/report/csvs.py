"""The report's ``*.csv`` files: the same tables as ``report.md``, tidy.

One row per model, mode and group (and per subset, attack or pair of modes
where the table has them); a missing value is an empty cell.
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Sequence
from typing import Any

from dnia import vocabulary
from dnia.cue_kinds import paper_order
from dnia.eval.report.compute import REPORT_GROUPS, Cell, ReportData
from dnia.eval.report.tables import (
    ablation_layout,
    ablation_rows,
    attack_rows,
    by_llm_rows,
    by_method_rows,
    sensitivity_rows,
)
from dnia.vocabulary import LETTERS

#: The columns of a cell in ``by_method.csv`` and ``by_llm.csv``.
_CELL_COLS = ["n", "correct", "winning_rate", "ci_low", "ci_high"]

_MCNEMAR_KEYS = [
    "model",
    "mode_a",
    "mode_b",
    "n",
    "wr_a",
    "wr_b",
    "only_a_right",
    "only_b_right",
    "statistic",
    "p_value",
    "method",
]


def csvs(data: ReportData) -> dict[str, str]:
    """File name -> text of every CSV file of the report, in the order they are written."""
    cells = sorted(
        data.cells.values(),
        key=lambda c: (
            data.models.index(c.model),
            data.modes[c.model].index(c.mode),
            REPORT_GROUPS.index(c.group),
        ),
    )
    mcnemar = [[t[k] for k in _MCNEMAR_KEYS] for t in data.mcnemar]
    return {
        "winning_rates.csv": _winning_rates_csv(cells),
        "by_method.csv": _by_method_csv(data),
        "by_llm.csv": _by_llm_csv(data),
        "choice_distribution.csv": _choices_csv(data, cells),
        "ablation.csv": _ablation_csv(data),
        "attack.csv": _attack_csv(data),
        "sensitivity.csv": _sensitivity_csv(data),
        "mcnemar.csv": _csv_text(_MCNEMAR_KEYS, mcnemar),
        "confidence_agree.csv": _agree_csv(data),
        "confidence_change.csv": _change_csv(data),
        "calibration.csv": _calibration_csv(data),
    }


def _csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A CSV file's text (``None`` an empty cell)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def _csv_num(x: Any) -> Any:
    """A CSV cell: NaN (no clips) empty, as the other tables leave a missing value."""
    return None if isinstance(x, float) and math.isnan(x) else x


def _cell_values(c: Cell | None) -> list[Any]:
    """The :data:`_CELL_COLS` of a cell (empty for none)."""
    return [getattr(c, k) for k in _CELL_COLS] if c is not None else [None] * len(_CELL_COLS)


def _winning_rates_csv(cells: Sequence[Cell]) -> str:
    """Every cell, without its letter counts."""
    fields = [f for f in Cell.__dataclass_fields__ if f not in set(LETTERS)]
    return _csv_text(fields, [[getattr(c, f) for f in fields] for c in cells])


def _by_method_csv(data: ReportData) -> str:
    """The winning rate by method, per model."""
    rows = []
    for model in data.models:
        for r in by_method_rows(data, model):
            for g, c in zip(REPORT_GROUPS, r[2:]):
                rows.append([model, r[0], r[1], g, *_cell_values(c)])
    return _csv_text(["model", "method", "mode", "group", *_CELL_COLS], rows)


def _by_llm_csv(data: ReportData) -> str:
    """The winning rate on different LLMs."""
    rows = []
    for r in by_llm_rows(data):
        for g, c in zip(REPORT_GROUPS, r[3:]):
            rows.append([r[0], r[1], r[2], g, *_cell_values(c)])
    return _csv_text(["row", "model", "mode", "group", *_CELL_COLS], rows)


def _choices_csv(data: ReportData, cells: Sequence[Cell]) -> str:
    """The human labels' letter counts, then every cell's."""
    rows = [
        ["human labels", "", g, *(data.human[g][x] for x in LETTERS)] for g in vocabulary.GROUPS
    ]
    rows += [[c.model, c.mode, c.group, *(getattr(c, x) for x in LETTERS)] for c in cells]
    return _csv_text(["model", "mode", "group", *LETTERS], rows)


def _ablation_csv(data: ReportData) -> str:
    """The ablation grid: one row per subset, reasoning and group."""
    rows = []
    marks, without, with_r, cells_without, cells_with = ablation_layout()
    for model in data.models:
        for r in ablation_rows(data, model):
            for reasoning, mode, cs in (
                (False, r[without], r[cells_without]),
                (True, r[with_r], r[cells_with]),
            ):
                for g, c in zip(REPORT_GROUPS, cs):
                    values = [c.n, c.correct, c.winning_rate] if c else [None] * 3
                    rows.append([model, *r[marks], reasoning, mode, g, *values])
    header = ["model", *paper_order(), "reasoning", "mode", "group"]
    return _csv_text([*header, "n", "correct", "winning_rate"], rows)


def _attack_csv(data: ReportData) -> str:
    """The attack table: clean and attacked winning rates and the decrease ratio."""
    rows = []
    for model in data.models:
        for e in attack_rows(data, model):
            for g in REPORT_GROUPS:
                a, b, dec = e["groups"][g]
                rows.append(
                    [
                        model,
                        e["mode"],
                        e["attack"],
                        g,
                        a.winning_rate if a else None,
                        b.winning_rate if b else None,
                        None if math.isnan(dec) else dec,
                    ]
                )
    header = ["model", "mode", "attack", "group"]
    return _csv_text([*header, "winning_rate", "winning_rate_attack", "decrease_ratio"], rows)


def _sensitivity_csv(data: ReportData) -> str:
    """The threshold study: one row per thresholds, mode and group."""
    rows = []
    for model in data.models:
        for r in sensitivity_rows(data, model):
            for g, c in zip(vocabulary.GROUPS, r[3:]):
                rows.append([model, r[0], r[1], r[2], g, c.winning_rate if c else None])
    header = ["model", "loudness_threshold", "pitch_threshold_hz", "mode", "group"]
    return _csv_text([*header, "winning_rate"], rows)


def _agree_csv(data: ReportData) -> str:
    """The confidence over the agreeing clips (Figure 3a), per model, mode and group."""
    rows = []
    for model in data.models:
        for m in data.modes[model]:
            for g in REPORT_GROUPS:
                a = data.agree.get((model, m, g))
                if a is not None:
                    row = [model, m, g, a.n, a.n_agree, a.n_infinite, a.mean.estimate]
                    rows.append([*row, a.mean.low, a.mean.high, a.std])
    header = ["model", "mode", "group", "n", "n_agree", "n_infinite"]
    header += ["confidence_mean", "ci_low", "ci_high", "confidence_std"]
    return _csv_text(header, [[_csv_num(v) for v in r] for r in rows])


#: The figures of ``calibration.csv`` (and ``summary.json``), each with its interval.
CALIBRATION_FIGURES: tuple[str, ...] = ("nll", "brier", "ece", "tv", "js")


def _calibration_csv(data: ReportData) -> str:
    """NLL, Brier, ECE (and TV, JS where rho* came from votes) per model, mode and group."""
    rows = []
    for model in data.models:
        for m in data.modes[model]:
            for g in REPORT_GROUPS:
                cal = data.calibration.get((model, m, g))
                if cal is None:
                    continue
                row: list[Any] = [model, m, g, cal.n, cal.n_votes]
                for name in CALIBRATION_FIGURES:
                    iv = getattr(cal, name)
                    row += [iv.estimate, iv.low, iv.high] if iv is not None else [None] * 3
                rows.append(row)
    header = ["model", "mode", "group", "n", "n_votes"]
    header += [f"{f}{s}" for f in CALIBRATION_FIGURES for s in ("", "_low", "_high")]
    return _csv_text(header, [[_csv_num(v) for v in r] for r in rows])


def _change_csv(data: ReportData) -> str:
    """The confidence changes dC, per model, pair of modes and group."""
    rows = []
    for e in data.changes:
        c = e["change"]
        row = [e["model"], e["text_mode"], e["vocal_mode"], e["group"], c.n, c.n_infinite]
        mean = [c.text_mean, c.vocal_mean, c.change.estimate, c.change.low, c.change.high]
        rows.append([*row, *mean, c.n_increase])
    header = ["model", "text_mode", "vocal_mode", "group", "n", "n_infinite"]
    header += ["confidence_text", "confidence_vocal", "change", "ci_low", "ci_high", "n_increase"]
    return _csv_text(header, [[_csv_num(v) for v in r] for r in rows])
