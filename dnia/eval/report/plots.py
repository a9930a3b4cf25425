"""The report's figures (PNG): the choice distribution, the confidence and the winning rates.

matplotlib is imported only when the figures are drawn (:func:`plots`), so
``import dnia.cli`` (and the report without ``--plots``) does not load it.
"""

from __future__ import annotations

import io
import math
from typing import Any

import numpy as np

from dnia import vocabulary
from dnia.eval.report.compute import ReportData
from dnia.vocabulary import LETTERS

#: The bar-chart figures by group: file name -> what they show.
_GROUP_FIGURES: tuple[tuple[str, str], ...] = (
    ("confidence.png", "confidence"),
    ("confidence_agree.png", "agree"),
    ("winning_rate.png", "winning_rate"),
)


def plots(data: ReportData) -> dict[str, bytes]:
    """File name -> PNG bytes of every figure of the report, in the order they are written."""
    import matplotlib  # deferred: matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt  # deferred: matplotlib

    out = {"choice_distribution.png": _choice_figure(plt, data)}
    for name, what in _GROUP_FIGURES:
        out[name] = _group_figure(plt, data, what)
    return out


def _figure_modes(data: ReportData, model: str, limit: int = 6) -> list[str]:
    """The modes a figure shows: the paper's three first, then others up to ``limit``."""
    names = data.modes[model]
    preferred = [m for m in ("transcript", "reasoning", "cues") if m in names]
    rest = [m for m in names if m not in preferred]
    return (preferred + rest)[: max(limit, len(preferred))]


def _png(plt: Any, fig: Any) -> bytes:
    """The figure as PNG bytes (no software stamp, so the bytes are reproducible); closes it."""
    fig.tight_layout()
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})
    plt.close(fig)
    return buf.getvalue()


def _choice_figure(plt: Any, data: ReportData) -> bytes:
    """Per model, the top log-probability choice counts of its modes beside the humans'."""
    n = len(data.models)
    fig, axes = plt.subplots(n, 1, figsize=(9, 3.6 * n), squeeze=False)
    for ax, model in zip(axes[:, 0], data.models):
        names = _figure_modes(data, model)
        series = [("human labels", [data.human["All"][x] for x in LETTERS])]
        series += [(m, [getattr(data.cell(model, m, "All"), x) for x in LETTERS]) for m in names]
        width = 0.8 / len(series)
        x = np.arange(len(LETTERS))
        for i, (label, counts) in enumerate(series):
            color = "0.55" if i == 0 else None
            bars = ax.bar(
                x + (i - (len(series) - 1) / 2) * width, counts, width, label=label, color=color
            )
            ax.bar_label(bars, fontsize=7, padding=1)
        ax.set_xticks(x, [f"({c})" for c in LETTERS])
        ax.set_ylabel("clips")
        ax.set_title(f"Top log-probability choice per clip: {model}", fontsize=10)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        ax.margins(y=0.15)
    return _png(plt, fig)


def _group_figure(plt: Any, data: ReportData, what: str) -> bytes:
    """Per model, bars by group of each mode's ``what`` (``confidence``, ``agree`` or
    ``winning_rate``) with their error bars."""
    n = len(data.models)
    groups = vocabulary.GROUPS
    fig, axes = plt.subplots(n, 1, figsize=(9, 3.6 * n), squeeze=False)
    for ax, model in zip(axes[:, 0], data.models):
        names = _figure_modes(data, model)
        width = 0.8 / max(1, len(names))
        x = np.arange(len(groups))
        for i, m in enumerate(names):
            vals, yerr = _bars(data, model, m, what)
            ax.bar(
                x + (i - (len(names) - 1) / 2) * width,
                vals,
                width,
                yerr=yerr,
                capsize=3,
                error_kw={"elinewidth": 0.9, "ecolor": "0.3", "capthick": 0.9},
                label=m,
            )
        ax.set_xticks(x, groups)
        _label_axes(ax, what, model)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
    return _png(plt, fig)


def _bars(data: ReportData, model: str, mode: str, what: str) -> tuple[list[float], np.ndarray]:
    """The bar heights by group of one mode and their (2, groups) error bars."""
    groups = vocabulary.GROUPS
    cells = [data.cell(model, mode, g) for g in groups]
    if what == "confidence":
        err = [c.confidence_std if c else 0 for c in cells]
        return [c.confidence_mean if c else np.nan for c in cells], np.array([err, err])
    if what == "agree":
        agree = [data.agree.get((model, mode, g)) for g in groups]
        err = [a.std if a and not math.isnan(a.std) else 0 for a in agree]
        return [a.mean.estimate if a else np.nan for a in agree], np.array([err, err])
    vals = [100 * c.winning_rate if c else np.nan for c in cells]
    low = [100 * (c.winning_rate - c.ci_low) if c else 0 for c in cells]
    high = [100 * (c.ci_high - c.winning_rate) if c else 0 for c in cells]
    return vals, np.array([low, high])


def _label_axes(ax: Any, what: str, model: str) -> None:
    """The y label, title and y range of a ``what`` figure's axes."""
    if what == "winning_rate":
        ax.set_ylabel("winning rate (%)")
        ax.set_title(f"Winning rate with 95 % bootstrap intervals: {model}", fontsize=10)
        ax.set_ylim(0, 100)
        return
    ax.set_ylabel("C(rho) = 1 / KL(rho || rho*)")
    if what == "confidence":
        title = f"Mean confidence by audio type (error bars: 1 std): {model}"
    else:
        title = (
            f"Mean confidence where the model picks the human label (error bars: 1 std): {model}"
        )
    ax.set_title(title, fontsize=10)
    ax.set_ylim(bottom=0)
