"""Write the report of a results folder: ``report.md``, the CSV files, ``summary.json``, PNGs."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

from dnia.eval import metrics
from dnia.eval.report.compute import ReportData, compute, load_rows
from dnia.eval.report.csvs import csvs
from dnia.eval.report.markdown import markdown
from dnia.eval.report.plots import plots as draw_plots
from dnia.eval.report.position import (
    CSV_NAME,
    position_bias,
    position_csv,
    position_markdown,
    position_summary,
)
from dnia.eval.report.sampled import sampled_markdown, sampled_modes, sampled_summary
from dnia.eval.report.summary import summary
from dnia.fsutil import atomic_write_bytes, atomic_write_text

#: The report's folder inside the results folder.
REPORT_DIR = "report"


@dataclass(frozen=True)
class WrittenReport:
    """Where the report went, and its numbers."""

    folder: Path
    files: list[Path]
    data: ReportData


def write_report(
    out_dir: str | Path,
    *,
    dest: str | Path | None = None,
    seed: int = metrics.BOOTSTRAP_SEED,
    resamples: int = metrics.BOOTSTRAP_RESAMPLES,
    plots: bool = True,
) -> WrittenReport:
    """Write the report of ``out_dir`` into ``dest`` (default ``out_dir/report``), atomically per file."""
    out_dir = Path(out_dir)
    found = load_rows(out_dir)
    data = compute(found.rows, seed=seed, resamples=resamples, ignored=found.ignored)
    folder = Path(dest) if dest is not None else out_dir / REPORT_DIR
    folder.mkdir(parents=True, exist_ok=True)
    files: list[Path] = []
    models = {r["scorer_key"]: r["_model"] for r in data.rows}
    biases = position_bias(found, models)
    sampled = sampled_modes(found, models)
    text = markdown(data, out_dir)
    if biases:
        text = text.rstrip("\n") + "\n\n" + "\n".join(position_markdown(biases))
    if sampled:
        text = text.rstrip("\n") + "\n\n" + "\n".join(sampled_markdown(sampled))
    atomic_write_text(folder / "report.md", text)
    files.append(folder / "report.md")
    for name, text in {**csvs(data), CSV_NAME: position_csv(biases)}.items():
        atomic_write_text(folder / name, text)
        files.append(folder / name)
    numbers = summary(data)
    if biases:
        numbers["position_bias"] = position_summary(biases)
    if sampled:
        numbers["sampling"] = sampled_summary(sampled)
    atomic_write_text(folder / "summary.json", json.dumps(numbers, indent=1, sort_keys=True) + "\n")
    files.append(folder / "summary.json")
    if plots:
        for name, png in draw_plots(data).items():
            atomic_write_bytes(folder / name, png)
            files.append(folder / name)
    return WrittenReport(folder, files, data)
