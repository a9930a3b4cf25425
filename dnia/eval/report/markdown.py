"""``report.md``: the report's tables in Markdown, in the shapes of the paper's.

Winning rates are percentages with two decimals and ``[low, high]`` bootstrap
95 % intervals, as the paper prints them (the sensitivity table, like the
paper's, gives fractions).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from pathlib import Path

from dnia import vocabulary
from dnia.cue_kinds import paper_headings
from dnia.eval import metrics
from dnia.eval.calibration import ECE_BINS
from dnia.eval.reasoning import SOURCES as REASONING_SOURCES
from dnia.eval.report.compute import REPORT_GROUPS, Cell, ReportData, mode_or_none
from dnia.eval.report.tables import (
    ablation_layout,
    ablation_rows,
    attack_rows,
    by_llm_rows,
    by_method_rows,
    sensitivity_rows,
)
from dnia.prompting.modes import Mode
from dnia.vocabulary import LETTERS

SIGN_SLIP_NOTE = (
    "Confidence C(rho) = 1 / KL(rho || rho*), rho the model's normalised A-E distribution and "
    "rho* the clip's human label distribution. The paper writes KL(rho, rho*) = H(rho) - "
    "sum rho log rho* with H(rho) := sum rho log rho, which is the negative entropy (a sign "
    "slip against the usual H); the toolkit computes the KL divergence itself, "
    "sum rho (log rho - log rho*)."
)


def ignored_note(ignored: int) -> str:
    """The report's sentence on the results it left out (see :mod:`dnia.eval.run.current`)."""
    if not ignored:
        return "Every result in the folder is current (the clips and inputs of the latest run)."
    s = "" if ignored == 1 else "s"
    return (
        f"Ignored {ignored} cached result{s} for clips or inputs not in this run "
        "(clips the annotation no longer has, or scored against another label, rho*, "
        "prompt or reasoning)."
    )


def _pct(x: float) -> str:
    """A fraction as a percentage with two decimals (``-`` for none)."""
    return "-" if x is None or math.isnan(x) else f"{100 * x:.2f}%"


def _wr(cell: Cell | None, ci: bool = True) -> str:
    """A cell's winning rate in percent, with its 95 % interval when ``ci``."""
    if cell is None:
        return "-"
    text = _pct(cell.winning_rate)
    if ci and not math.isnan(cell.ci_low):
        text += f" [{100 * cell.ci_low:.1f}, {100 * cell.ci_high:.1f}]"
    return text


def _num(x: float, digits: int = 3) -> str:
    """A number with ``digits`` decimals (``-`` for none, ``inf``)."""
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    """A Markdown table."""
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _section(title: str, table: str) -> list[str]:
    """A ``###`` heading and its table, as lines."""
    return [f"### {title}", "", table, ""]


def markdown(data: ReportData, out_dir: Path) -> str:
    """The text of ``report.md`` for the results of ``out_dir``."""
    parts = _intro(data, out_dir)
    if len(data.models) > 1:
        llm = by_llm_rows(data)
        if llm:
            rows = [[r[0], *(_wr(c) for c in r[3:])] for r in llm]
            parts += ["## Winning rate on different LLMs", ""]
            parts += [_md_table(["LLM", "All", "VU", "LU"], rows), ""]
    for model in data.models:
        parts += _model_markdown(data, model)
    human = [[g, *(str(data.human[g][x]) for x in LETTERS)] for g in vocabulary.GROUPS]
    parts += ["## Human choices (the clips' labels)", ""]
    parts += [_md_table(["", *LETTERS], human), ""]
    return "\n".join(parts)


def _intro(data: ReportData, out_dir: Path) -> list[str]:
    """The report's title and its paragraphs on the results, the winning rate and C(rho)."""
    n_clips = len({r["clip_id"] for r in data.rows})
    sources = sorted({r.get("label_source", "") for r in data.rows})
    return [
        "# dnia evaluation report",
        "",
        f"Results in `{out_dir}`: {len(data.rows)} scored prompts, {n_clips} clips, "
        f"{len(data.models)} model(s): " + ", ".join(f"`{m}`" for m in data.models) + ".",
        "",
        ignored_note(data.ignored),
        "",
        "Winning rate = picks equal to the human label / clips (pick = argmax of the five "
        "next-token log-probabilities of A-E). Intervals are percentile bootstrap 95 % "
        f"intervals ({metrics.BOOTSTRAP_RESAMPLES} resamples, seeded).",
        "",
        SIGN_SLIP_NOTE + " rho* here: " + "; ".join(s for s in sources if s) + ".",
        "",
    ]


def _model_markdown(data: ReportData, model: str) -> list[str]:
    """The section of one model: the paper's tables, then every mode's numbers."""
    parts = [f"## {model}", ""]
    parts += _method_markdown(data, model)
    parts += _ablation_markdown(data, model)
    parts += _attack_markdown(data, model)
    parts += _sensitivity_markdown(data, model)
    parts += _modes_markdown(data, model)
    parts += _confidence_markdown(data, model)
    parts += _agree_markdown(data, model)
    parts += _calibration_markdown(data, model)
    parts += _change_markdown(data, model)
    parts += _choices_markdown(data, model)
    parts += _mcnemar_markdown(data, model)
    parts += _sources_markdown(data, model)
    return parts


def _method_markdown(data: ReportData, model: str) -> list[str]:
    """The paper's winning rate by method."""
    rows = by_method_rows(data, model)
    if not rows:
        return []
    table = [[r[0], *(_wr(c) for c in r[2:])] for r in rows]
    return _section("Winning rate by method", _md_table(["Method", "All", "VU", "LU"], table))


def _ablation_markdown(data: ReportData, model: str) -> list[str]:
    """The paper's cue ablation grid (8 subsets x without/with reasoning)."""
    abl = ablation_rows(data, model)
    if not abl:
        return []
    header = [*paper_headings()] + [
        f"{w} {g}" for w in ("Without reasoning", "With reasoning") for g in REPORT_GROUPS
    ]
    marks, _, _, cells_without, cells_with = ablation_layout()
    table = [
        [*r[marks], *(_wr(c, ci=False) for c in [*r[cells_without], *r[cells_with]])] for r in abl
    ]
    return _section("Ablation: winning rate by vocal cue", _md_table(header, table))


def _attack_markdown(data: ReportData, model: str) -> list[str]:
    """The attack table: clean, attacked and the decrease ratio, per attacked mode."""
    att = attack_rows(data, model)
    if not att:
        return []
    table = []
    for e in att:
        g = e["groups"]
        table.append([e["mode"], *(_wr(g[x][0]) for x in REPORT_GROUPS)])
        table.append(
            [f"{e['mode']} (attack: {e['attack']})", *(_wr(g[x][1]) for x in REPORT_GROUPS)]
        )
        table.append(["Decrease (in percentage)", *(_pct(g[x][2]) for x in REPORT_GROUPS)])
        fb = data.attack_fallbacks.get((model, e["attack_mode"]))
        if e["attack"] == "llm" and fb:
            table.append([f"(LLM answers unusable, rule paraphrase used: {fb})", "", "", ""])
    return _section("Under the adversarial attack", _md_table(["Method", "All", "VU", "LU"], table))


def _sensitivity_markdown(data: ReportData, model: str) -> list[str]:
    """The threshold sensitivity table (winning rates as fractions, as the paper's)."""
    sens = sensitivity_rows(data, model)
    if not sens:
        return []
    table = []
    for r in sens:
        directional = (mode_or_none(r[2]) or Mode(True)).wording != "paper"
        condition = f"Loudness {r[0]:g}, Pitch {r[1]:g} Hz" + (
            " (directional wording)" if directional else ""
        )
        table.append([condition, *(_num(c.winning_rate) if c else "-" for c in r[3:])])
    return _section(
        "Threshold sensitivity (transcript, reasoning and cues)",
        _md_table(["Condition", "Total", "LU", "VU"], table),
    )


def _modes_markdown(data: ReportData, model: str) -> list[str]:
    """Every mode's clips and winning rates with their intervals."""
    table = []
    for m in data.modes[model]:
        cells = [data.cell(model, m, g) for g in REPORT_GROUPS]
        n = cells[0].n if cells[0] else 0
        table.append([f"`{m}`", str(n), *(_wr(c) for c in cells)])
    return _section("Every mode", _md_table(["Mode", "Clips", "All", "VU", "LU"], table))


def _confidence_cell(c: Cell | None) -> str:
    """Mean +- standard deviation of C(rho), with the count of infinite ones."""
    if c is None:
        return "-"
    text = f"{_num(c.confidence_mean)} +- {_num(c.confidence_std)}"
    return text + (f" ({c.n_infinite} infinite)" if c.n_infinite else "")


def _confidence_markdown(data: ReportData, model: str) -> list[str]:
    """Every mode's confidence C(rho) by group."""
    table = [
        [f"`{m}`", *(_confidence_cell(data.cell(model, m, g)) for g in REPORT_GROUPS)]
        for m in data.modes[model]
    ]
    return _section(
        "Confidence C(rho), mean +- standard deviation",
        _md_table(["Mode", "All", "VU", "LU"], table),
    )


def _agree_cell(a: metrics.AgreeingConfidence | None) -> str:
    """Mean +- std [interval] (agreeing of all clips) of C(rho) over the agreeing clips."""
    if a is None or not a.n_agree:
        return "-" if a is None else f"- (0 of {a.n})"
    text = f"{_num(a.mean.estimate)} +- {_num(a.std)}"
    if not math.isnan(a.mean.low):
        text += f" [{_num(a.mean.low)}, {_num(a.mean.high)}]"
    text += f" ({a.n_agree} of {a.n}"
    return text + (f", {a.n_infinite} infinite)" if a.n_infinite else ")")


def _agree_markdown(data: ReportData, model: str) -> list[str]:
    """The paper's Figure 3a as a table: C(rho) over the clips picked as the humans did."""
    table = [
        [f"`{m}`", *(_agree_cell(data.agree.get((model, m, g))) for g in REPORT_GROUPS)]
        for m in data.modes[model]
    ]
    return [
        "### Confidence where the model agrees with the humans (the paper's Figure 3a)",
        "",
        "Mean C(rho) +- standard deviation [bootstrap 95 % interval of the mean] over the "
        "clips whose pick equals the human label (agreeing clips of the group). The paper "
        "plots a subset of 100 such clips; this table uses every agreeing clip.",
        "",
        _md_table(["Mode", "All", "VU", "LU"], table),
        "",
    ]


def _interval_cell(iv: metrics.Interval | None) -> str:
    """``0.123 [0.100, 0.150]``, or ``-``."""
    if iv is None or math.isnan(iv.estimate):
        return "-"
    return f"{iv.estimate:.3f} [{iv.low:.3f}, {iv.high:.3f}]"


def _calibration_markdown(data: ReportData, model: str) -> list[str]:
    """NLL, Brier, ECE, TV and JS per mode and group (:mod:`dnia.eval.calibration`)."""
    table = []
    for m in data.modes[model]:
        for g in REPORT_GROUPS:
            cal = data.calibration.get((model, m, g))
            if cal is None:
                continue
            figures = (cal.nll, cal.brier, cal.ece, cal.tv, cal.js)
            table.append([f"`{m}`", g, str(cal.n), *(_interval_cell(iv) for iv in figures)])
    if not table:
        return []
    return [
        "### Calibration and agreement with the listeners",
        "",
        "NLL: -log rho(human label), nats (rho clipped to [eps, 1 - eps], eps = 2.2e-16); "
        "Brier: sum over A-E of (rho - one-hot label)^2; ECE: expected calibration error of "
        f"the top pick over {ECE_BINS} equal-width bins of max rho; TV and JS: total "
        "variation and Jensen-Shannon distance (base 2) between rho and the listeners' vote "
        "distribution, over the clips whose rho* came from votes (- where none did). Lower is "
        "better for all five; [bootstrap 95 % interval].",
        "",
        _md_table(["Mode", "Group", "n", "NLL", "Brier", "ECE", "TV", "JS"], table),
        "",
    ]


def _change_cell(c: metrics.ConfidenceChange | None) -> str:
    """dC [interval] (mean C without -> with; clips whose C rose)."""
    if c is None or not c.n:
        return "-"
    cell = f"{c.change.estimate:+.3f}"
    if not math.isnan(c.change.low):
        cell += f" [{c.change.low:+.3f}, {c.change.high:+.3f}]"
    return cell + f" ({_num(c.text_mean)} -> {_num(c.vocal_mean)}; {c.n_increase} of {c.n} up)"


def _change_markdown(data: ReportData, model: str) -> list[str]:
    """The paper's confidence change dC = C(vocal) - C(text), per pair of modes and group."""
    by_pair: dict[tuple[str, str], dict[str, metrics.ConfidenceChange]] = {}
    for e in data.changes:
        if e["model"] == model:
            by_pair.setdefault((e["text_mode"], e["vocal_mode"]), {})[e["group"]] = e["change"]
    if not by_pair:
        return []
    table = [
        [f"`{text}` -> `{vocal}`", *(_change_cell(groups.get(g)) for g in REPORT_GROUPS)]
        for (text, vocal), groups in by_pair.items()
    ]
    return [
        "### Confidence change dC = C(vocal) - C(text), same clips",
        "",
        "Mean per-clip change of C(rho) from a mode without the vocal cues to one with them "
        "[bootstrap 95 % interval, clips resampled in pairs] (mean C without -> with; clips "
        "whose C rose). Clips with an infinite C in either mode are left out.",
        "",
        _md_table(["Text -> vocal", "All", "VU", "LU"], table),
        "",
    ]


def _choices_markdown(data: ReportData, model: str) -> list[str]:
    """The choice distribution of every mode beside the human labels', all clips."""
    table = [["human labels", *(str(data.human["All"][x]) for x in LETTERS)]]
    for m in data.modes[model]:
        c = data.cell(model, m, "All")
        table.append([f"`{m}`", *(str(getattr(c, x)) for x in LETTERS)])
    return _section(
        "Choice distribution (top log-probability choice, all clips)",
        _md_table(["Mode", *LETTERS], table),
    )


def _mcnemar_markdown(data: ReportData, model: str) -> list[str]:
    """The McNemar tests between the model's modes."""
    tests = [t for t in data.mcnemar if t["model"] == model]
    if not tests:
        return []
    table = [
        [
            f"`{t['mode_a']}` vs `{t['mode_b']}`",
            str(t["n"]),
            _pct(t["wr_a"]),
            _pct(t["wr_b"]),
            f"{t['only_a_right']} / {t['only_b_right']}",
            f"{t['p_value']:.3g}",
            t["method"],
        ]
        for t in tests
    ]
    header = ["Modes", "Clips", "WR a", "WR b", "Only a right / only b right", "p", "Test"]
    return _section("Paired tests (McNemar, same clips)", _md_table(header, table))


def _sources_markdown(data: ReportData, model: str) -> list[str]:
    """How the reasonings were read, per mode with reasonings."""
    srcs = {m: s for (mm, m), s in data.reasoning_sources.items() if mm == model}
    if not srcs:
        return []
    table = [[f"`{m}`", *(str(s.get(x, 0)) for x in REASONING_SOURCES)] for m, s in srcs.items()]
    return _section(
        "How the reasonings were read from the generator's answers",
        _md_table(["Mode", *REASONING_SOURCES], table),
    )
