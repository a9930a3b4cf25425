"""``dnia eval report DIR``: the paper's tables and figures from a folder of results.

Reads the results files of ``DIR/results/`` (:mod:`dnia.eval.results`) and
reports their **current** rows only (:mod:`dnia.eval.current`): the clips of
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
    reasonings were read.  Winning rates are percentages with two decimals
    and ``[low, high]`` intervals, as the paper prints them (the sensitivity
    table, like the paper's, gives fractions).
``*.csv``
    The same tables, tidy (one row per model, mode and group):
    ``winning_rates.csv`` (every mode, with the confidence), ``by_method.csv``,
    ``by_llm.csv``, ``choice_distribution.csv``, ``ablation.csv``,
    ``attack.csv``, ``sensitivity.csv``, ``mcnemar.csv``,
    ``confidence_agree.csv`` (Figure 3a), ``confidence_change.csv`` (dC).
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
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dnia.errors import DniaError
from dnia.eval import metrics
from dnia.eval.current import CurrentRows
from dnia.fsutil import atomic_write_bytes, atomic_write_text
from dnia.prompting.modes import CUE_KINDS, Mode, ModeError, parse_mode

REPORT_DIR = "report"
GROUPS: tuple[str, ...] = ("All", "VU", "LU")  # the paper's column order

METHOD_LABELS: dict[str, str] = {
    "transcript": "Transcription Only LLM",
    "reasoning": "With Chain-of-Thought Reasoning",
    "cues": "Ours (transcript, reasoning, vocal cues)",
}
#: "Ours" with the directional loudness wording (``--cue-wording directional``), when run.
DIRECTIONAL_OURS = ("cues+wording=directional", "Ours, directional loudness wording")

SIGN_SLIP_NOTE = (
    "Confidence C(rho) = 1 / KL(rho || rho*), rho the model's normalised A-E distribution and "
    "rho* the clip's human label distribution. The paper writes KL(rho, rho*) = H(rho) - "
    "sum rho log rho* with H(rho) := sum rho log rho, which is the negative entropy (a sign "
    "slip against the usual H); the toolkit computes the KL divergence itself, "
    "sum rho (log rho - log rho*)."
)


@dataclass(frozen=True)
class Cell:
    """One model x mode x group: the metrics of :func:`dnia.eval.metrics.summarise`."""

    model: str
    mode: str
    group: str
    n: int
    correct: int
    winning_rate: float
    ci_low: float
    ci_high: float
    confidence_mean: float
    confidence_std: float
    n_infinite: int
    A: int
    B: int
    C: int
    D: int
    E: int


def _label_models(rows: Sequence[Mapping[str, Any]]) -> dict[str, str]:
    """scorer_key -> a readable model label (the spec, made unique where needed)."""
    specs: dict[str, str] = {}
    for r in rows:
        spec = str(r.get("spec") or r["scorer"].get("model", "model"))
        backend, sep, name = spec.partition(":")
        if sep and ("/" in name or "\\" in name):  # hf:/long/path/to/model -> hf:model
            spec = f"{backend}:{name.rstrip('/').replace(chr(92), '/').rsplit('/', 1)[-1]}"
        specs.setdefault(r["scorer_key"], spec)
    counts: dict[str, int] = {}
    for s in specs.values():
        counts[s] = counts.get(s, 0) + 1
    return {k: (s if counts[s] == 1 else f"{s} [{k[:8]}]") for k, s in specs.items()}


def _confidence(row: Mapping[str, Any]) -> float:
    kl = row.get("kl")
    if kl is None:
        kl = metrics.kl_divergence(row["rho"], row["label_distribution"])
    return math.inf if kl == 0 else 1.0 / kl


def _mode_or_none(name: str) -> Mode | None:
    try:
        return parse_mode(name)
    except ModeError:
        return None


@dataclass
class ReportData:
    """Everything the report shows, computed from result rows."""

    rows: list[dict]
    models: list[str]
    modes: dict[str, list[str]]  # model -> modes in first-seen order
    cells: dict[tuple[str, str, str], Cell]
    mcnemar: list[dict]
    human: dict[str, dict[str, int]]
    reasoning_sources: dict[tuple[str, str], dict[str, int]]
    attack_fallbacks: dict[tuple[str, str], int]
    ignored: int = 0
    #: (model, mode, group) -> the confidence over the agreeing clips (Figure 3a)
    agree: dict[tuple[str, str, str], metrics.AgreeingConfidence] = field(default_factory=dict)
    #: dC rows: model, text_mode, vocal_mode, group and a ConfidenceChange ("change")
    changes: list[dict] = field(default_factory=list)

    def cell(self, model: str, mode: str, group: str) -> Cell | None:
        return self.cells.get((model, mode, group))


def compute(
    rows: Sequence[Mapping[str, Any]],
    *,
    seed: int = metrics.BOOTSTRAP_SEED,
    resamples: int = metrics.BOOTSTRAP_RESAMPLES,
    ignored: int = 0,
) -> ReportData:
    """The report's numbers from result rows (already reduced to one per model, mode, clip).

    ``ignored`` is the number of results of the folder left out as not current (it is
    only reported).
    """
    rows = [dict(r) for r in rows]
    labels = _label_models(rows)
    models: list[str] = []
    modes: dict[str, list[str]] = {}
    grouped: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        model = labels[r["scorer_key"]]
        r["_model"] = model
        r["confidence"] = _confidence(r)
        if model not in modes:
            models.append(model)
            modes[model] = []
        if r["mode"] not in modes[model]:
            modes[model].append(r["mode"])
        grouped.setdefault((model, r["mode"]), []).append(r)
    cells: dict[tuple[str, str, str], Cell] = {}
    sources: dict[tuple[str, str], dict[str, int]] = {}
    fallbacks: dict[tuple[str, str], int] = {}
    for (model, mode), members in grouped.items():
        for group, s in metrics.summarise_by_group(members, seed=seed, resamples=resamples).items():
            if s.n == 0:
                continue
            cells[(model, mode, group)] = Cell(
                model,
                mode,
                group,
                s.n,
                s.correct,
                s.winning_rate.estimate,
                s.winning_rate.low,
                s.winning_rate.high,
                s.confidence_mean,
                s.confidence_std,
                s.n_infinite,
                **s.choices,
            )
        src: dict[str, int] = {}
        for r in members:
            if r.get("reasoning_source"):
                src[r["reasoning_source"]] = src.get(r["reasoning_source"], 0) + 1
        if src:
            sources[(model, mode)] = src
        fb = sum(1 for r in members if r.get("attack_fallback"))
        if any("attack_transcription" in r for r in members):
            fallbacks[(model, mode)] = fb
    human = _human_choices(rows)
    tests = _mcnemar_pairs(grouped, modes)
    agree = {
        (model, mode, group): a
        for (model, mode), members in grouped.items()
        for group, a in _agreeing(members, seed, resamples).items()
    }
    changes = _changes(grouped, modes, seed, resamples)
    return ReportData(
        rows,
        models,
        modes,
        cells,
        tests,
        human,
        sources,
        fallbacks,
        ignored,
        agree=agree,
        changes=changes,
    )


def _group_members(rows: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    groups: dict[str, list[Mapping[str, Any]]] = {g: [] for g in GROUPS}
    for r in rows:
        groups["All"].append(r)
        if r["uncertainty"] in groups:
            groups[r["uncertainty"]].append(r)
    return groups


def _agreeing(
    members: Sequence[Mapping[str, Any]], seed: int, resamples: int
) -> dict[str, metrics.AgreeingConfidence]:
    """Figure 3a per group: the confidence over the clips picked as the humans did."""
    return {
        g: metrics.agreeing_confidence(
            [r["pick"] for r in rs],
            [r["label"] for r in rs],
            [r["confidence"] for r in rs],
            seed=seed,
            resamples=resamples,
        )
        for g, rs in _group_members(members).items()
        if rs
    }


def change_pairs(modes: Sequence[str]) -> list[tuple[str, str]]:
    """(text mode, vocal mode) pairs for dC: the paper's transcript vs Ours, and each cue
    mode against the same mode without its cue block (``cues[pitch]`` vs ``reasoning``,
    ``cues-noreason`` vs ``transcript``, ``cues+attack=rule`` vs ``reasoning+attack=rule``)."""
    present = set(modes)
    pairs = [("transcript", "cues")] if {"transcript", "cues"} <= present else []
    for m in modes:
        mode = _mode_or_none(m)
        if mode is None or not mode.has_cues:
            continue
        text = Mode(mode.reasoning, (), None, mode.attack).name
        if text in present and (text, m) not in pairs:
            pairs.append((text, m))
    return pairs


def _changes(
    grouped: Mapping[tuple[str, str], list[dict]],
    modes: Mapping[str, list[str]],
    seed: int,
    resamples: int,
) -> list[dict]:
    """dC = C(vocal) - C(text) per pair of modes and group, on the clips both modes scored."""
    out = []
    for model, names in modes.items():
        for text, vocal in change_pairs(names):
            rt = {r["clip_id"]: r for r in grouped[(model, text)]}
            rv = {r["clip_id"]: r for r in grouped[(model, vocal)]}
            common = [rv[c] for c in rv if c in rt]
            for g, rs in _group_members(common).items():
                if not rs:
                    continue
                change = metrics.confidence_change(
                    [rt[r["clip_id"]]["confidence"] for r in rs],
                    [r["confidence"] for r in rs],
                    seed=seed,
                    resamples=resamples,
                )
                out.append(
                    {
                        "model": model,
                        "text_mode": text,
                        "vocal_mode": vocal,
                        "group": g,
                        "change": change,
                    }
                )
    return out


def _human_choices(rows: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, int]]:
    by_clip: dict[str, tuple[int, str]] = {}
    for r in rows:
        by_clip.setdefault(r["clip_id"], (int(r["label"]), r["uncertainty"]))
    out = {}
    for group in ("All", "LU", "VU"):
        picks = [lab for lab, u in by_clip.values() if group == "All" or u == group]
        out[group] = metrics.choice_distribution(picks) if picks else dict.fromkeys("ABCDE", 0)
    return out


def _pairs_for(modes: Sequence[str]) -> list[tuple[str, str]]:
    present = set(modes)
    pairs = [
        (a, b)
        for a, b in (
            ("transcript", "reasoning"),
            ("reasoning", "cues"),
            ("transcript", "cues"),
            ("cues-noreason", "cues"),
            ("transcript", "cues-noreason"),
        )
        if a in present and b in present
    ]
    for m in modes:
        mode = _mode_or_none(m)
        if mode is not None and mode.attack and mode.clean().name in present:
            pairs.append((mode.clean().name, m))
        if mode is not None and mode.wording != "paper":  # the two cue wordings side by side
            paper = mode.with_wording("paper").name
            if paper in present:
                pairs.append((paper, m))
    return pairs


def _mcnemar_pairs(
    grouped: Mapping[tuple[str, str], list[dict]], modes: Mapping[str, list[str]]
) -> list[dict]:
    out = []
    for model, names in modes.items():
        for a, b in _pairs_for(names):
            ra = {r["clip_id"]: r for r in grouped[(model, a)]}
            rb = {r["clip_id"]: r for r in grouped[(model, b)]}
            common = [c for c in ra if c in rb]
            if not common:
                continue
            ca = [ra[c]["pick"] == ra[c]["label"] for c in common]
            cb = [rb[c]["pick"] == rb[c]["label"] for c in common]
            t = metrics.mcnemar(ca, cb)
            out.append(
                {
                    "model": model,
                    "mode_a": a,
                    "mode_b": b,
                    "n": t.n,
                    "wr_a": sum(ca) / len(ca),
                    "wr_b": sum(cb) / len(cb),
                    "only_a_right": t.only_a,
                    "only_b_right": t.only_b,
                    "statistic": t.statistic,
                    "p_value": t.p_value,
                    "method": t.method,
                }
            )
    return out


# --- formatting -------------------------------------------------------------------------------


def _pct(x: float) -> str:
    return "-" if x is None or math.isnan(x) else f"{100 * x:.2f}%"


def _wr(cell: Cell | None, ci: bool = True) -> str:
    if cell is None:
        return "-"
    text = _pct(cell.winning_rate)
    if ci and not math.isnan(cell.ci_low):
        text += f" [{100 * cell.ci_low:.1f}, {100 * cell.ci_high:.1f}]"
    return text


def _num(x: float, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "-"
    if isinstance(x, float) and math.isinf(x):
        return "inf"
    return f"{x:.{digits}f}"


def _md_table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _csv_text(header: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(header)
    for row in rows:
        w.writerow(["" if v is None else v for v in row])
    return buf.getvalue()


def _subset_name(cues: tuple[str, ...], reasoning: bool) -> str:
    return Mode(reasoning, cues).name


ABLATION_SUBSETS: tuple[tuple[str, ...], ...] = (
    (),
    ("pitch",),
    ("loudness",),
    ("duration",),
    ("pitch", "loudness"),
    ("pitch", "duration"),
    ("loudness", "duration"),
    CUE_KINDS,
)


def by_method_rows(data: ReportData, model: str) -> list[list[Any]]:
    """Rows of the paper's "Winning Rate by Context and Audio Type" for one model."""
    out = []
    for mode, label in (*METHOD_LABELS.items(), DIRECTIONAL_OURS):
        if mode in data.modes.get(model, []):
            out.append([label, mode, *(data.cell(model, mode, g) for g in GROUPS)])
    return out


def by_llm_rows(data: ReportData) -> list[list[Any]]:
    """Rows of the paper's "Winning Rate on Different LLMs": per model, transcript and Ours."""
    out = []
    for model in data.models:
        for mode, label in (("transcript", "Transcription Only"), ("cues", "Beyond Text")):
            if mode in data.modes[model]:
                out.append(
                    [
                        f"{model} ({label})",
                        model,
                        mode,
                        *(data.cell(model, mode, g) for g in GROUPS),
                    ]
                )
    return out


def ablation_rows(data: ReportData, model: str) -> list[list[Any]]:
    """The paper's ablation grid for one model: (P, L, D marks, 3 cells without, 3 with)."""
    present = set(data.modes.get(model, []))
    if not any((_mode_or_none(m) or Mode(False)).has_cues for m in present):
        return []
    out = []
    for subset in ABLATION_SUBSETS:
        marks = ["yes" if c in subset else "no" for c in CUE_KINDS]
        without = _subset_name(subset, False)
        with_r = _subset_name(subset, True)
        cells = [data.cell(model, without, g) for g in GROUPS] + [
            data.cell(model, with_r, g) for g in GROUPS
        ]
        out.append([*marks, without, with_r, *cells])
    return out


def attack_rows(data: ReportData, model: str) -> list[dict]:
    """Per attacked mode: the clean and attacked cells and the decrease ratio per group."""
    out = []
    for m in data.modes.get(model, []):
        mode = _mode_or_none(m)
        if mode is None or not mode.attack:
            continue
        clean = mode.clean().name
        entry = {"mode": clean, "attack_mode": m, "attack": mode.attack, "groups": {}}
        for g in GROUPS:
            a = data.cell(model, clean, g)
            b = data.cell(model, m, g)
            entry["groups"][g] = (
                a,
                b,
                metrics.decrease_ratio(a.winning_rate, b.winning_rate) if a and b else math.nan,
            )
        out.append(entry)
    return out


def sensitivity_rows(data: ReportData, model: str) -> list[list[Any]]:
    """The threshold study for one model: (loudness, pitch, mode, cells Total/LU/VU)."""
    out = []
    for m in data.modes.get(model, []):
        mode = _mode_or_none(m)
        if mode is None or mode.thresholds is None or mode.attack:
            continue
        loud, pitch = mode.thresholds
        out.append([loud, pitch, m, *(data.cell(model, m, g) for g in ("All", "LU", "VU"))])
    return sorted(out, key=lambda r: (r[1], r[0], r[2]))


def _markdown(data: ReportData, out_dir: Path) -> str:
    parts: list[str] = ["# dnia evaluation report", ""]
    n_clips = len({r["clip_id"] for r in data.rows})
    parts.append(
        f"Results in `{out_dir}`: {len(data.rows)} scored prompts, {n_clips} clips, "
        f"{len(data.models)} model(s): " + ", ".join(f"`{m}`" for m in data.models) + "."
    )
    parts += ["", ignored_note(data.ignored)]
    sources = sorted({r.get("label_source", "") for r in data.rows})
    parts += [
        "",
        "Winning rate = picks equal to the human label / clips (pick = argmax of the five "
        "next-token log-probabilities of A-E). Intervals are percentile bootstrap 95 % "
        f"intervals ({metrics.BOOTSTRAP_RESAMPLES} resamples, seeded).",
        "",
        SIGN_SLIP_NOTE + " rho* here: " + "; ".join(s for s in sources if s) + ".",
        "",
    ]
    if len(data.models) > 1:
        llm = by_llm_rows(data)
        if llm:
            parts += [
                "## Winning rate on different LLMs",
                "",
                _md_table(
                    ["LLM", "All", "VU", "LU"], [[r[0], *(_wr(c) for c in r[3:])] for r in llm]
                ),
                "",
            ]
    for model in data.models:
        parts += [f"## {model}", ""]
        rows = by_method_rows(data, model)
        if rows:
            parts += [
                "### Winning rate by method",
                "",
                _md_table(
                    ["Method", "All", "VU", "LU"], [[r[0], *(_wr(c) for c in r[2:])] for r in rows]
                ),
                "",
            ]
        abl = ablation_rows(data, model)
        if abl:
            parts += ["### Ablation: winning rate by vocal cue", ""]
            header = ["Pitch", "Loudness", "Duration"] + [
                f"{w} {g}" for w in ("Without reasoning", "With reasoning") for g in GROUPS
            ]
            parts += [
                _md_table(header, [[*r[:3], *(_wr(c, ci=False) for c in r[5:])] for r in abl]),
                "",
            ]
        att = attack_rows(data, model)
        if att:
            parts += ["### Under the adversarial attack", ""]
            table = []
            for e in att:
                g = e["groups"]
                table.append([e["mode"], *(_wr(g[x][0]) for x in GROUPS)])
                table.append(
                    [f"{e['mode']} (attack: {e['attack']})", *(_wr(g[x][1]) for x in GROUPS)]
                )
                table.append(["Decrease (in percentage)", *(_pct(g[x][2]) for x in GROUPS)])
                fb = data.attack_fallbacks.get((model, e["attack_mode"]))
                if e["attack"] == "llm" and fb:
                    table.append(
                        [f"(LLM answers unusable, rule paraphrase used: {fb})", "", "", ""]
                    )
            parts += [_md_table(["Method", "All", "VU", "LU"], table), ""]
        sens = sensitivity_rows(data, model)
        if sens:
            parts += ["### Threshold sensitivity (transcript, reasoning and cues)", ""]
            table = [
                [
                    f"Loudness {r[0]:g}, Pitch {r[1]:g} Hz"
                    + (
                        ""
                        if (_mode_or_none(r[2]) or Mode(True)).wording == "paper"
                        else " (directional wording)"
                    ),
                    *(_num(c.winning_rate) if c else "-" for c in r[3:]),
                ]
                for r in sens
            ]
            parts += [_md_table(["Condition", "Total", "LU", "VU"], table), ""]
        parts += ["### Every mode", ""]
        table = []
        for m in data.modes[model]:
            cells = [data.cell(model, m, g) for g in GROUPS]
            n = cells[0].n if cells[0] else 0
            table.append([f"`{m}`", str(n), *(_wr(c) for c in cells)])
        parts += [_md_table(["Mode", "Clips", "All", "VU", "LU"], table), ""]
        parts += ["### Confidence C(rho), mean +- standard deviation", ""]
        table = []
        for m in data.modes[model]:
            row = [f"`{m}`"]
            for g in GROUPS:
                c = data.cell(model, m, g)
                row.append(
                    "-"
                    if c is None
                    else f"{_num(c.confidence_mean)} +- {_num(c.confidence_std)}"
                    + (f" ({c.n_infinite} infinite)" if c.n_infinite else "")
                )
            table.append(row)
        parts += [_md_table(["Mode", "All", "VU", "LU"], table), ""]
        parts += _agree_markdown(data, model)
        parts += _change_markdown(data, model)
        parts += ["### Choice distribution (top log-probability choice, all clips)", ""]
        table = [["human labels", *(str(data.human["All"][x]) for x in "ABCDE")]]
        for m in data.modes[model]:
            c = data.cell(model, m, "All")
            table.append([f"`{m}`", *(str(getattr(c, x)) for x in "ABCDE")])
        parts += [_md_table(["Mode", "A", "B", "C", "D", "E"], table), ""]
        tests = [t for t in data.mcnemar if t["model"] == model]
        if tests:
            parts += ["### Paired tests (McNemar, same clips)", ""]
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
            parts += [
                _md_table(
                    ["Modes", "Clips", "WR a", "WR b", "Only a right / only b right", "p", "Test"],
                    table,
                ),
                "",
            ]
        srcs = {m: s for (mm, m), s in data.reasoning_sources.items() if mm == model}
        if srcs:
            parts += ["### How the reasonings were read from the generator's answers", ""]
            names = ("json", "json-lenient", "field", "text", "empty")
            table = [[f"`{m}`", *(str(s.get(x, 0)) for x in names)] for m, s in srcs.items()]
            parts += [_md_table(["Mode", *names], table), ""]
    parts += ["## Human choices (the clips' labels)", ""]
    parts += [
        _md_table(
            ["", "A", "B", "C", "D", "E"],
            [[g, *(str(data.human[g][x]) for x in "ABCDE")] for g in ("All", "LU", "VU")],
        ),
        "",
    ]
    return "\n".join(parts)


def _agree_markdown(data: ReportData, model: str) -> list[str]:
    """The paper's Figure 3a as a table: C(rho) over the clips picked as the humans did."""
    table = []
    for m in data.modes[model]:
        row = [f"`{m}`"]
        for g in GROUPS:
            a = data.agree.get((model, m, g))
            if a is None or not a.n_agree:
                row.append("-" if a is None else f"- (0 of {a.n})")
                continue
            text = f"{_num(a.mean.estimate)} +- {_num(a.std)}"
            if not math.isnan(a.mean.low):
                text += f" [{_num(a.mean.low)}, {_num(a.mean.high)}]"
            text += f" ({a.n_agree} of {a.n}"
            text += f", {a.n_infinite} infinite)" if a.n_infinite else ")"
            row.append(text)
        table.append(row)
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


def _change_markdown(data: ReportData, model: str) -> list[str]:
    """The paper's confidence change dC = C(vocal) - C(text), per pair of modes and group."""
    by_pair: dict[tuple[str, str], dict[str, metrics.ConfidenceChange]] = {}
    for e in data.changes:
        if e["model"] == model:
            by_pair.setdefault((e["text_mode"], e["vocal_mode"]), {})[e["group"]] = e["change"]
    if not by_pair:
        return []
    table = []
    for (text, vocal), groups in by_pair.items():
        row = [f"`{text}` -> `{vocal}`"]
        for g in GROUPS:
            c = groups.get(g)
            if c is None or not c.n:
                row.append("-")
                continue
            cell = f"{c.change.estimate:+.3f}"
            if not math.isnan(c.change.low):
                cell += f" [{c.change.low:+.3f}, {c.change.high:+.3f}]"
            cell += f" ({_num(c.text_mean)} -> {_num(c.vocal_mean)}; {c.n_increase} of {c.n} up)"
            row.append(cell)
        table.append(row)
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


def _csvs(data: ReportData) -> dict[str, str]:
    out: dict[str, str] = {}
    fields = [f for f in Cell.__dataclass_fields__]
    cells = sorted(
        data.cells.values(),
        key=lambda c: (
            data.models.index(c.model),
            data.modes[c.model].index(c.mode),
            GROUPS.index(c.group),
        ),
    )
    wr_fields = [f for f in fields if f not in set("ABCDE")]
    out["winning_rates.csv"] = _csv_text(
        wr_fields, [[getattr(c, f) for f in wr_fields] for c in cells]
    )
    cell_cols = ["n", "correct", "winning_rate", "ci_low", "ci_high"]

    def cell_values(c: Cell | None) -> list[Any]:
        return [getattr(c, k) for k in cell_cols] if c is not None else [None] * len(cell_cols)

    rows = []
    for model in data.models:
        for r in by_method_rows(data, model):
            for g, c in zip(GROUPS, r[2:]):
                rows.append([model, r[0], r[1], g, *cell_values(c)])
    out["by_method.csv"] = _csv_text(["model", "method", "mode", "group", *cell_cols], rows)
    rows = []
    for r in by_llm_rows(data):
        for g, c in zip(GROUPS, r[3:]):
            rows.append([r[0], r[1], r[2], g, *cell_values(c)])
    out["by_llm.csv"] = _csv_text(["row", "model", "mode", "group", *cell_cols], rows)
    rows = []
    for g in ("All", "LU", "VU"):
        rows.append(["human labels", "", g, *(data.human[g][x] for x in "ABCDE")])
    rows += [[c.model, c.mode, c.group, *(getattr(c, x) for x in "ABCDE")] for c in cells]
    out["choice_distribution.csv"] = _csv_text(
        ["model", "mode", "group", "A", "B", "C", "D", "E"], rows
    )
    rows = []
    for model in data.models:
        for r in ablation_rows(data, model):
            for reasoning, mode, cs in ((False, r[3], r[5:8]), (True, r[4], r[8:11])):
                for g, c in zip(GROUPS, cs):
                    values = [c.n, c.correct, c.winning_rate] if c else [None] * 3
                    rows.append([model, *r[:3], reasoning, mode, g, *values])
    out["ablation.csv"] = _csv_text(
        [
            "model",
            "pitch",
            "loudness",
            "duration",
            "reasoning",
            "mode",
            "group",
            "n",
            "correct",
            "winning_rate",
        ],
        rows,
    )
    rows = []
    for model in data.models:
        for e in attack_rows(data, model):
            for g in GROUPS:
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
    out["attack.csv"] = _csv_text(
        [
            "model",
            "mode",
            "attack",
            "group",
            "winning_rate",
            "winning_rate_attack",
            "decrease_ratio",
        ],
        rows,
    )
    rows = []
    for model in data.models:
        for r in sensitivity_rows(data, model):
            for g, c in zip(("All", "LU", "VU"), r[3:]):
                rows.append([model, r[0], r[1], r[2], g, c.winning_rate if c else None])
    out["sensitivity.csv"] = _csv_text(
        ["model", "loudness_threshold", "pitch_threshold_hz", "mode", "group", "winning_rate"],
        rows,
    )
    keys = [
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
    out["mcnemar.csv"] = _csv_text(keys, [[t[k] for k in keys] for t in data.mcnemar])
    rows = []
    for model in data.models:
        for m in data.modes[model]:
            for g in GROUPS:
                a = data.agree.get((model, m, g))
                if a is not None:
                    rows.append(
                        [
                            model,
                            m,
                            g,
                            a.n,
                            a.n_agree,
                            a.n_infinite,
                            a.mean.estimate,
                            a.mean.low,
                            a.mean.high,
                            a.std,
                        ]
                    )
    out["confidence_agree.csv"] = _csv_text(
        [
            "model",
            "mode",
            "group",
            "n",
            "n_agree",
            "n_infinite",
            "confidence_mean",
            "ci_low",
            "ci_high",
            "confidence_std",
        ],
        [[_csv_num(v) for v in r] for r in rows],
    )
    rows = [
        [
            e["model"],
            e["text_mode"],
            e["vocal_mode"],
            e["group"],
            c.n,
            c.n_infinite,
            c.text_mean,
            c.vocal_mean,
            c.change.estimate,
            c.change.low,
            c.change.high,
            c.n_increase,
        ]
        for e in data.changes
        for c in (e["change"],)
    ]
    out["confidence_change.csv"] = _csv_text(
        [
            "model",
            "text_mode",
            "vocal_mode",
            "group",
            "n",
            "n_infinite",
            "confidence_text",
            "confidence_vocal",
            "change",
            "ci_low",
            "ci_high",
            "n_increase",
        ],
        [[_csv_num(v) for v in r] for r in rows],
    )
    return out


def _csv_num(x: Any) -> Any:
    """A CSV cell: NaN (no clips) empty, as the other tables leave a missing value."""
    return None if isinstance(x, float) and math.isnan(x) else x


def _json_safe(x: Any) -> Any:
    if isinstance(x, float) and (math.isnan(x) or math.isinf(x)):
        return None if math.isnan(x) else ("inf" if x > 0 else "-inf")
    if isinstance(x, dict):
        return {k: _json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_json_safe(v) for v in x]
    return x


def ignored_note(ignored: int) -> str:
    """The report's sentence on the results it left out (see :mod:`dnia.eval.current`)."""
    if not ignored:
        return "Every result in the folder is current (the clips and inputs of the latest run)."
    s = "" if ignored == 1 else "s"
    return (
        f"Ignored {ignored} cached result{s} for clips or inputs not in this run "
        "(clips the annotation no longer has, or scored against another label, rho*, "
        "prompt or reasoning)."
    )


def _summary(data: ReportData) -> dict[str, Any]:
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
            "confidence_change": [
                {k: v for k, v in e.items() if k != "change"} | asdict(e["change"])
                for e in data.changes
            ],
        }
    )


# --- figures ------------------------------------------------------------------------------------


def _figure_modes(data: ReportData, model: str, limit: int = 6) -> list[str]:
    names = data.modes[model]
    preferred = [m for m in ("transcript", "reasoning", "cues") if m in names]
    rest = [m for m in names if m not in preferred]
    return (preferred + rest)[: max(limit, len(preferred))]


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight", metadata={"Software": None})
    return buf.getvalue()


def _plots(data: ReportData) -> dict[str, bytes]:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt
    import numpy as np

    out: dict[str, bytes] = {}
    n = len(data.models)
    letters = list("ABCDE")

    fig, axes = plt.subplots(n, 1, figsize=(9, 3.6 * n), squeeze=False)
    for ax, model in zip(axes[:, 0], data.models):
        names = _figure_modes(data, model)
        series = [("human labels", [data.human["All"][x] for x in letters])]
        series += [(m, [getattr(data.cell(model, m, "All"), x) for x in letters]) for m in names]
        width = 0.8 / len(series)
        x = np.arange(5)
        for i, (label, counts) in enumerate(series):
            color = "0.55" if i == 0 else None
            bars = ax.bar(
                x + (i - (len(series) - 1) / 2) * width, counts, width, label=label, color=color
            )
            ax.bar_label(bars, fontsize=7, padding=1)
        ax.set_xticks(x, [f"({c})" for c in letters])
        ax.set_ylabel("clips")
        ax.set_title(f"Top log-probability choice per clip: {model}", fontsize=10)
        ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        ax.margins(y=0.15)
    fig.tight_layout()
    out["choice_distribution.png"] = _png(fig)
    plt.close(fig)

    for name, what in (
        ("confidence.png", "confidence"),
        ("confidence_agree.png", "agree"),
        ("winning_rate.png", "winning_rate"),
    ):
        fig, axes = plt.subplots(n, 1, figsize=(9, 3.6 * n), squeeze=False)
        for ax, model in zip(axes[:, 0], data.models):
            names = _figure_modes(data, model)
            groups = ("All", "LU", "VU")
            width = 0.8 / max(1, len(names))
            x = np.arange(len(groups))
            for i, m in enumerate(names):
                cells = [data.cell(model, m, g) for g in groups]
                if what == "confidence":
                    vals = [c.confidence_mean if c else np.nan for c in cells]
                    err = [c.confidence_std if c else 0 for c in cells]
                    yerr = np.array([err, err])
                elif what == "agree":
                    agree = [data.agree.get((model, m, g)) for g in groups]
                    vals = [a.mean.estimate if a else np.nan for a in agree]
                    err = [a.std if a and not math.isnan(a.std) else 0 for a in agree]
                    yerr = np.array([err, err])
                else:
                    vals = [100 * c.winning_rate if c else np.nan for c in cells]
                    yerr = np.array(
                        [
                            [100 * (c.winning_rate - c.ci_low) if c else 0 for c in cells],
                            [100 * (c.ci_high - c.winning_rate) if c else 0 for c in cells],
                        ]
                    )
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
            if what == "confidence":
                ax.set_ylabel("C(rho) = 1 / KL(rho || rho*)")
                ax.set_title(
                    f"Mean confidence by audio type (error bars: 1 std): {model}", fontsize=10
                )
                ax.set_ylim(bottom=0)
            elif what == "agree":
                ax.set_ylabel("C(rho) = 1 / KL(rho || rho*)")
                ax.set_title(
                    f"Mean confidence where the model picks the human label (error bars: 1 "
                    f"std): {model}",
                    fontsize=10,
                )
                ax.set_ylim(bottom=0)
            else:
                ax.set_ylabel("winning rate (%)")
                ax.set_title(f"Winning rate with 95 % bootstrap intervals: {model}", fontsize=10)
                ax.set_ylim(0, 100)
            ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.0, 1.0))
        fig.tight_layout()
        out[name] = _png(fig)
        plt.close(fig)
    return out


# --- entry point --------------------------------------------------------------------------------


def load_rows(out_dir: str | Path) -> CurrentRows:
    """The current result rows of ``out_dir/results/`` (:func:`dnia.eval.current.current_rows`).

    Raises
    ------
    DniaError
        When the folder holds no results, or results without a run record.
    """
    from dnia.eval.current import current_rows
    from dnia.eval.results import RESULTS_DIR, read_results

    folder = Path(out_dir)
    if not folder.is_dir():
        raise DniaError(f"{folder}: no such folder; expected the --out folder of a dnia eval run")
    rows = read_results(folder)
    if not rows:
        raise DniaError(
            f"{folder / RESULTS_DIR}: no results; run 'dnia eval ROOT --model SPEC --out {folder}'"
        )
    found = current_rows(folder, rows)
    if not found.rows:
        raise DniaError(
            f"{folder / RESULTS_DIR}: none of its {found.ignored} results is current (the run "
            f"record names none of them); run 'dnia eval ROOT --model SPEC --out {folder}'"
        )
    return found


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
    atomic_write_text(folder / "report.md", _markdown(data, out_dir))
    files.append(folder / "report.md")
    for name, text in _csvs(data).items():
        atomic_write_text(folder / name, text)
        files.append(folder / name)
    atomic_write_text(
        folder / "summary.json", json.dumps(_summary(data), indent=1, sort_keys=True) + "\n"
    )
    files.append(folder / "summary.json")
    if plots:
        for name, png in _plots(data).items():
            atomic_write_bytes(folder / name, png)
            files.append(folder / name)
    return WrittenReport(folder, files, data)
