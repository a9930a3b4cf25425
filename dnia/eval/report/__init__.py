"""``dnia eval report DIR``: the paper's tables and figures from a folder of results.

Reads the results files of ``DIR/results/`` (:mod:`dnia.eval.results`) and
reports their **current** rows only (:mod:`dnia.eval.run.current`): the clips of
the latest run into DIR, as that run read them, and for each model and mode
the items of its latest run on those clips; rows for other clips or other
inputs (a changed label or rho*, a cut annotation) are ignored, and the
report says how many.  It writes into ``DIR/report/``:

``report.md``
    The tables in the shapes of the paper's: winning rate by method
    (transcription only / with reasoning / Ours), by LLM (one pair of rows per
    model, when DIR holds several models' results), the cue ablation grid (8 subsets x without/with reasoning), the
    attack table with the decrease ratio, the threshold sensitivity table;
    then every mode with bootstrap 95 % intervals, the confidence C(rho) by
    LU/VU, the confidence over the clips where the model picked what the
    humans picked (the paper's Figure 3a) and the confidence change dC =
    C(vocal) - C(text) of each clip between a mode with the vocal cues and
    the same mode without them (both with bootstrap 95 % intervals), the
    choice distribution, McNemar tests between modes, and how the
    reasonings were read; where ``--permute`` ran, a last section on
    position bias (pick rate by position shown against by option, the plain
    and debiased winning rate and C, McNemar between them); where
    ``--scoring sample:K`` ran, a section on the sampling (its settings and
    the unparsed answers per mode: :mod:`~dnia.eval.report.sampled`; the
    ``sampling`` list of ``summary.json``).  Winning rates are percentages with two decimals
    and ``[low, high]`` intervals, as the paper prints them (the sensitivity
    table, like the paper's, gives fractions).
``report.html``
    One self-contained page (:mod:`~dnia.eval.report.html`): the tables of
    ``report.md``, two SVG plots, and the clips, filterable, each with its
    audio player (a relative link to the root's clip), transcription, cue
    block, rho* against every model's rho and each model's reasoning
    (:mod:`~dnia.eval.report.html_clips`).
``*.csv``
    The same tables, tidy (one row per model, mode and group):
    ``winning_rates.csv`` (every mode, with the confidence), ``by_method.csv``,
    ``by_llm.csv``, ``choice_distribution.csv``, ``ablation.csv``,
    ``attack.csv``, ``sensitivity.csv``, ``mcnemar.csv``,
    ``confidence_agree.csv`` (Figure 3a), ``confidence_change.csv`` (dC),
    ``position_bias.csv`` (where ``--permute`` ran: :mod:`~dnia.eval.report.position`;
    a header only otherwise).
``summary.json``
    Everything above, machine-readable.
``choice_distribution.png``, ``confidence.png``, ``confidence_agree.png``, ``winning_rate.png``
    The choice distribution per mode beside the human labels (like the
    paper's figure "Distribution of top log-probability choices"), the mean
    confidence by LU/VU with standard-deviation error bars (Figure 3b), the
    same over the clips the model agrees with the humans on (Figure 3a), and
    the winning rates with their 95 % intervals.

The confidence is computed with the correct KL divergence; the report says
so and names the paper's sign slip (:mod:`dnia.eval.metrics`).

The package: :mod:`~dnia.eval.report.compute` reads the current rows and
computes the cells and tests, :mod:`~dnia.eval.report.tables` builds the rows
of the paper's tables, :mod:`~dnia.eval.report.markdown`,
:mod:`~dnia.eval.report.csvs`, :mod:`~dnia.eval.report.summary` and
:mod:`~dnia.eval.report.plots` format them (matplotlib is loaded only to
draw), and :mod:`~dnia.eval.report.write` writes the files.
"""

from __future__ import annotations

from dnia.eval.report.compute import (
    REPORT_GROUPS,
    Cell,
    ReportData,
    change_pairs,
    compute,
    load_rows,
)
from dnia.eval.report.markdown import SIGN_SLIP_NOTE, ignored_note
from dnia.eval.report.tables import (
    DIRECTIONAL_OURS,
    METHOD_LABELS,
    ablation_layout,
    ablation_rows,
    ablation_subsets,
    attack_rows,
    by_llm_rows,
    by_method_rows,
    sensitivity_rows,
)
from dnia.eval.report.write import REPORT_DIR, WrittenReport, write_report

__all__ = [
    "DIRECTIONAL_OURS",
    "METHOD_LABELS",
    "REPORT_DIR",
    "REPORT_GROUPS",
    "SIGN_SLIP_NOTE",
    "Cell",
    "ReportData",
    "WrittenReport",
    "ablation_layout",
    "ablation_rows",
    "ablation_subsets",
    "attack_rows",
    "by_llm_rows",
    "by_method_rows",
    "change_pairs",
    "compute",
    "ignored_note",
    "load_rows",
    "sensitivity_rows",
    "write_report",
]
