"""Write the report of a results folder: ``report.md``, ``report.html``, CSVs, ``summary.json``, PNGs."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

from dnia.eval import metrics
from dnia.eval.report.compute import ReportData, compute, load_rows
from dnia.eval.report.csvs import csvs
from dnia.eval.report.html import page
from dnia.eval.report.html_clips import clip_entries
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
    #: What ``report.html`` could not show (no root, no audio), one line each.
    notes: list[str] = field(default_factory=list)
    #: The shards of the latest run missing from the report (``partial``), one line each.
    missing: list[str] = field(default_factory=list)


def write_report(
    out_dir: str | Path,
    *,
    dest: str | Path | None = None,
    seed: int = metrics.BOOTSTRAP_SEED,
    resamples: int = metrics.BOOTSTRAP_RESAMPLES,
    plots: bool = True,
    html: bool = True,
    root: str | Path | None = None,
    partial: bool = False,
) -> WrittenReport:
    """Write the report of ``out_dir`` into ``dest`` (default ``out_dir/report``), atomically per file.

    With ``html``, ``report.html`` too (:mod:`~dnia.eval.report.html`), its
    clips read from ``root`` (default: the root the latest run recorded).  The
    shards of a sharded run are merged (:mod:`dnia.eval.run.record_merge`); a
    missing one is refused, or with ``partial`` named in one line of
    ``report.md`` (and in ``missing``).
    """
    out_dir = Path(out_dir)
    found = load_rows(out_dir, partial=partial)
    data = compute(found.rows, seed=seed, resamples=resamples, ignored=found.ignored)
    folder = Path(dest) if dest is not None else out_dir / REPORT_DIR
    # the clips first: a --root that is no root is refused before anything is written
    entries = clip_entries(out_dir, data.rows, found.clips, folder, root=root) if html else None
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
    if found.notes:
        lines = [f"**Partial report:** {note}." for note in found.notes]
        text = text.rstrip("\n") + "\n\n" + "\n\n".join(lines) + "\n"
    atomic_write_text(folder / "report.md", text)
    files.append(folder / "report.md")
    notes: list[str] = []
    if entries is not None:
        notes = entries.notes
        title = f"dnia evaluation report: {out_dir.resolve().name}"
        atomic_write_text(folder / "report.html", page(data, text, entries, title))
        files.append(folder / "report.html")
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
    return WrittenReport(folder, files, data, notes, list(found.notes))
