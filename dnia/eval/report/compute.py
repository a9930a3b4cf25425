"""The report's numbers: the current result rows of a folder, reduced to cells and tests.

:func:`load_rows` reads the current rows of ``DIR/results/``
(:mod:`dnia.eval.run.current`); :func:`compute` turns them into a
:class:`ReportData`: one :class:`Cell` per model, mode and group, the
McNemar tests between modes, the human choices, the confidence over the
agreeing clips (Figure 3a) and the confidence changes dC.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia import vocabulary
from dnia.errors import DniaError
from dnia.eval import metrics
from dnia.eval.calibration import Calibration, calibrate
from dnia.eval.results import RESULTS_DIR, read_results
from dnia.eval.run.current import CurrentRows, current_rows
from dnia.prompting.modes import Mode, ModeError, parse_mode
from dnia.vocabulary import LETTERS

#: The groups in the paper's column order (All, VU, LU), as the report's tables print them;
#: :data:`dnia.vocabulary.GROUPS` is the release order (All, LU, VU).
REPORT_GROUPS: tuple[str, ...] = ("All", "VU", "LU")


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
    #: (model, mode, group) -> NLL, Brier, ECE (and TV, JS where rho* came from votes)
    calibration: dict[tuple[str, str, str], Calibration] = field(default_factory=dict)

    def cell(self, model: str, mode: str, group: str) -> Cell | None:
        """The cell of ``model``, ``mode`` and ``group``, or ``None`` when it has no clips."""
        return self.cells.get((model, mode, group))


def mode_or_none(name: str) -> Mode | None:
    """The parsed mode ``name``, or ``None`` when it is not a mode name."""
    try:
        return parse_mode(name)
    except ModeError:
        return None


def load_rows(out_dir: str | Path, *, partial: bool = False) -> CurrentRows:
    """The current result rows of ``out_dir/results/`` (:func:`dnia.eval.run.current.current_rows`),
    its shards' merged (``partial``: a missing shard is a note, not an error).

    Raises
    ------
    DniaError
        When the folder holds no results, or results without a run record, or
        the latest run is sharded, a shard is missing and not ``partial``.
    """
    folder = Path(out_dir)
    if not folder.is_dir():
        raise DniaError(f"{folder}: no such folder; expected the --out folder of a dnia eval run")
    rows = read_results(folder)
    if not rows:
        raise DniaError(
            f"{folder / RESULTS_DIR}: no results; run 'dnia eval ROOT --model SPEC --out {folder}'"
        )
    found = current_rows(folder, rows, partial=partial)
    if not found.rows:
        raise DniaError(
            f"{folder / RESULTS_DIR}: none of its {found.ignored} results is current (the run "
            f"record names none of them); run 'dnia eval ROOT --model SPEC --out {folder}'"
        )
    return found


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
    models, modes, grouped = _group_rows(rows)
    cells: dict[tuple[str, str, str], Cell] = {}
    sources: dict[tuple[str, str], dict[str, int]] = {}
    fallbacks: dict[tuple[str, str], int] = {}
    for (model, mode), members in grouped.items():
        cells.update(_cells(model, mode, members, seed, resamples))
        src = _reasoning_sources(members)
        if src:
            sources[(model, mode)] = src
        if any("attack_transcription" in r for r in members):
            fallbacks[(model, mode)] = sum(1 for r in members if r.get("attack_fallback"))
    human = _human_choices(rows)
    tests = _mcnemar_pairs(grouped, modes)
    agree = {
        (model, mode, group): a
        for (model, mode), members in grouped.items()
        for group, a in _agreeing(members, seed, resamples).items()
    }
    changes = _changes(grouped, modes, seed, resamples)
    calibration = {
        (model, mode, group): calibrate(members_of_group, seed=seed, resamples=resamples)
        for (model, mode), members in grouped.items()
        for group, members_of_group in _group_members(members).items()
        if members_of_group
    }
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
        calibration=calibration,
    )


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
    """C(rho) = 1 / KL(rho || rho*) of one result row (``inf`` where the KL is 0)."""
    kl = row.get("kl")
    if kl is None:
        kl = metrics.kl_divergence(row["rho"], row["label_distribution"])
    return math.inf if kl == 0 else 1.0 / kl


def _group_rows(
    rows: list[dict],
) -> tuple[list[str], dict[str, list[str]], dict[tuple[str, str], list[dict]]]:
    """Label each row's model and confidence (in place); the models, their modes and the rows
    per (model, mode), all in first-seen order."""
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
    return models, modes, grouped


def _cells(
    model: str, mode: str, members: Sequence[Mapping[str, Any]], seed: int, resamples: int
) -> dict[tuple[str, str, str], Cell]:
    """The cells of one model and mode, per group with clips."""
    out = {}
    for group, s in metrics.summarise_by_group(members, seed=seed, resamples=resamples).items():
        if s.n == 0:
            continue
        out[(model, mode, group)] = Cell(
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
    return out


def _reasoning_sources(members: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    """How many reasonings were read each way (``json``, ``field``, ...)."""
    src: dict[str, int] = {}
    for r in members:
        if r.get("reasoning_source"):
            src[r["reasoning_source"]] = src.get(r["reasoning_source"], 0) + 1
    return src


def _group_members(rows: Sequence[Mapping[str, Any]]) -> dict[str, list[Mapping[str, Any]]]:
    """The rows of each group: All, then the rows of each uncertainty type."""
    groups: dict[str, list[Mapping[str, Any]]] = {g: [] for g in REPORT_GROUPS}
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
        mode = mode_or_none(m)
        if mode is None or not mode.has_cues:
            continue
        text = mode.with_cues(()).name
        if text in present and (text, m) not in pairs:
            pairs.append((text, m))
    return pairs


def _paired_modes(
    grouped: Mapping[tuple[str, str], list[dict]],
    modes: Mapping[str, list[str]],
    pairs: Callable[[Sequence[str]], list[tuple[str, str]]],
) -> Iterator[tuple[str, str, str, dict[str, dict], dict[str, dict]]]:
    """(model, mode a, mode b, a's rows by clip, b's rows by clip) for each model's ``pairs``."""
    for model, names in modes.items():
        for a, b in pairs(names):
            ra = {r["clip_id"]: r for r in grouped[(model, a)]}
            rb = {r["clip_id"]: r for r in grouped[(model, b)]}
            yield model, a, b, ra, rb


def _changes(
    grouped: Mapping[tuple[str, str], list[dict]],
    modes: Mapping[str, list[str]],
    seed: int,
    resamples: int,
) -> list[dict]:
    """dC = C(vocal) - C(text) per pair of modes and group, on the clips both modes scored."""
    out = []
    for model, text, vocal, rt, rv in _paired_modes(grouped, modes, change_pairs):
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
    """The human labels' letter counts per group (each clip once)."""
    by_clip: dict[str, tuple[int, str]] = {}
    for r in rows:
        by_clip.setdefault(r["clip_id"], (int(r["label"]), r["uncertainty"]))
    out = {}
    for group in vocabulary.GROUPS:
        picks = [lab for lab, u in by_clip.values() if group == "All" or u == group]
        out[group] = metrics.choice_distribution(picks) if picks else dict.fromkeys(LETTERS, 0)
    return out


#: The fixed pairs McNemar compares where both modes ran: the paper's methods, then
#: what hearing the clip adds (audio against the transcript and against "Ours").
FIXED_PAIRS: tuple[tuple[str, str], ...] = (
    ("transcript", "reasoning"),
    ("reasoning", "cues"),
    ("transcript", "cues"),
    ("cues-noreason", "cues"),
    ("transcript", "cues-noreason"),
    ("transcript", "audio"),
    ("audio", "audio+transcript"),
    ("cues", "audio"),
    ("cues", "audio+transcript"),
    ("cues-noreason", "audio+transcript"),
    ("audio+transcript", "audio+cues"),
    ("audio+transcript", "audio+cues-noreason"),
)


def _pairs_for(modes: Sequence[str]) -> list[tuple[str, str]]:
    """The pairs of modes McNemar compares: :data:`FIXED_PAIRS`, each attack against its
    clean mode, each cue wording against the paper's and each audio mode against its text
    mode."""
    present = set(modes)
    pairs = [(a, b) for a, b in FIXED_PAIRS if a in present and b in present]
    for m in modes:
        mode = mode_or_none(m)
        if mode is None:
            continue
        others = []
        if mode.attack:
            others.append(mode.clean().name)
        if mode.wording != "paper":  # the two cue wordings side by side
            others.append(mode.with_wording("paper").name)
        if mode.has_audio:  # the same prompt without the audio
            others.append(mode.without_audio().name)
        pairs += [(o, m) for o in others if o in present and (o, m) not in pairs]
    return pairs


def _mcnemar_pairs(
    grouped: Mapping[tuple[str, str], list[dict]], modes: Mapping[str, list[str]]
) -> list[dict]:
    """McNemar tests of each model's pairs of modes, on the clips both scored."""
    out = []
    for model, a, b, ra, rb in _paired_modes(grouped, modes, _pairs_for):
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
