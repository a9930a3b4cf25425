"""``summary.json``: everything the report shows, machine-readable."""

from __future__ import annotations

import math
from dataclasses import asdict
from typing import Any

from dnia.eval.metrics import Interval
from dnia.eval.report.compute import ReportData
from dnia.eval.report.csvs import CALIBRATION_FIGURES
from dnia.eval.report.markdown import SIGN_SLIP_NOTE


def _json_safe(x: Any) -> Any:
    """``x`` with NaN as ``None`` and the infinities as ``"inf"`` / ``"-inf"``, recursively."""
    if isinstance(x, float) and (math.isnan(x) or math.isinf(x)):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def _interval(iv: Interval | None) -> dict[str, float] | None:
    """An interval as ``{"estimate", "low", "high"}`` (None where there is none)."""
    return None if iv is None else {"estimate": iv.estimate, "low": iv.low, "high": iv.high}


def summary(data: ReportData) -> dict[str, Any]:
    """The content of ``summary.json`` (JSON-safe)."""
    return _json_safe(
        {
            "models": data.models,
            "clips": len({r["clip_id"] for r in data.rows}),
            "ignored_results": data.ignored,
            "modes": data.modes,
            "cells": [asdict(c) for c in data.cells.values()],
            "mcnemar": data.mcnemar,
            "human_choices": data.human,
            "reasoning_sources": [
                {"model": m, "mode": mode, "counts": s}
                for (m, mode), s in data.reasoning_sources.items()
            ],
            "attack_fallbacks": [
                {"model": m, "mode": mode, "fallbacks": n}
                for (m, mode), n in data.attack_fallbacks.items()
            ],
            "confidence_note": SIGN_SLIP_NOTE,
            "confidence_agree": [
                {"model": model, "mode": mode, "group": g, **asdict(a)}
                for (model, mode, g), a in data.agree.items()
            ],
            "calibration": [
                {"model": model, "mode": mode, "group": g, "n": cal.n, "n_votes": cal.n_votes}
                | {name: _interval(getattr(cal, name)) for name in CALIBRATION_FIGURES}
                for (model, mode, g), cal in data.calibration.items()
            ],
            "confidence_change": [
                {k: v for k, v in e.items() if k != "change"} | asdict(e["change"])
                for e in data.changes
            ],
        }
    )
