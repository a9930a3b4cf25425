"""The rows of the paper's tables, from a :class:`~dnia.eval.report.compute.ReportData`.

Each function returns one table's rows for one model (or for every model,
:func:`by_llm_rows`), holding :class:`~dnia.eval.report.compute.Cell` objects
(``None`` where a mode has no clips in a group); the Markdown and the CSV
files format the same rows.
"""

from __future__ import annotations

import math
from typing import Any

from dnia import vocabulary
from dnia.cue_kinds import paper_order
from dnia.eval import metrics
from dnia.eval.report.compute import REPORT_GROUPS, ReportData, mode_or_none
from dnia.prompting.modes import Mode, ablation_modes

METHOD_LABELS: dict[str, str] = {
    "transcript": "Transcription Only LLM",
    "reasoning": "With Chain-of-Thought Reasoning",
    "cues": "Ours (transcript, reasoning, vocal cues)",
}
#: "Ours" with the directional loudness wording (``--cue-wording directional``), when run.
DIRECTIONAL_OURS = ("cues+wording=directional", "Ours, directional loudness wording")

#: The cue block without reasoning (the ablation's first column), after the paper's methods.
NOREASON_CUES = ("cues-noreason", "Transcript and vocal cues, no reasoning")

#: The audio modes (a model that hears the clip), after the paper's methods, when run.
AUDIO_METHOD_LABELS: dict[str, str] = {
    "audio": "Audio only (the clip in place of the transcript)",
    "audio+transcript": "Audio and transcript",
    "audio+reasoning": "Audio, transcript and reasoning",
    "audio+cues-noreason": "Audio, transcript and vocal cues",
    "audio+cues": "Audio and Ours (transcript, reasoning, vocal cues)",
}

#: The rows of "Winning Rate on Different LLMs" per model: the paper's two, then the
#: cue block without reasoning and the audio modes, where a model ran them.
LLM_ROWS: tuple[tuple[str, str], ...] = (
    ("transcript", "Transcription Only"),
    ("cues-noreason", "Transcription + Cues, no reasoning"),
    ("cues", "Beyond Text"),
    ("audio", "Audio Only"),
    ("audio+transcript", "Audio + Transcription"),
    ("audio+cues-noreason", "Audio + Transcription + Cues, no reasoning"),
    ("audio+cues", "Audio + Beyond Text"),
)


def ablation_subsets() -> list[tuple[str, ...]]:
    """The cue subsets of the ablation grid, in the paper's table order (:func:`ablation_modes`),
    from the cue kinds' table as it stands when called."""
    return [m.cues for m in ablation_modes() if not m.reasoning]


def by_method_rows(data: ReportData, model: str) -> list[list[Any]]:
    """Rows of the paper's "Winning Rate by Context and Audio Type" for one model, then
    ``cues-noreason`` and its audio modes (:data:`AUDIO_METHOD_LABELS`)."""
    out = []
    rows = (*METHOD_LABELS.items(), DIRECTIONAL_OURS, NOREASON_CUES, *AUDIO_METHOD_LABELS.items())
    for mode, label in rows:
        if mode in data.modes.get(model, []):
            out.append([label, mode, *(data.cell(model, mode, g) for g in REPORT_GROUPS)])
    return out


def by_llm_rows(data: ReportData) -> list[list[Any]]:
    """Rows of the paper's "Winning Rate on Different LLMs": per model, transcript and Ours,
    and the other rows of :data:`LLM_ROWS` it ran."""
    out = []
    for model in data.models:
        for mode, label in LLM_ROWS:
            if mode in data.modes[model]:
                out.append(
                    [
                        f"{model} ({label})",
                        model,
                        mode,
                        *(data.cell(model, mode, g) for g in REPORT_GROUPS),
                    ]
                )
    return out


def ablation_rows(data: ReportData, model: str) -> list[list[Any]]:
    """The paper's ablation grid for one model, a row per cue subset: one yes/no mark per cue
    kind (paper order: P, L, D), the mode without and with reasoning, then a cell per
    group without reasoning and one per group with (:func:`ablation_layout` slices them)."""
    present = set(data.modes.get(model, []))
    if not any((mode_or_none(m) or Mode(False)).has_cues for m in present):
        return []
    out = []
    for subset in ablation_subsets():
        marks = ["yes" if c in subset else "no" for c in paper_order()]
        without = Mode(False, subset).name
        with_r = Mode(True, subset).name
        cells = [data.cell(model, without, g) for g in REPORT_GROUPS] + [
            data.cell(model, with_r, g) for g in REPORT_GROUPS
        ]
        out.append([*marks, without, with_r, *cells])
    return out


def ablation_layout() -> tuple[slice, int, int, slice, slice]:
    """Where the parts of an :func:`ablation_rows` row are: the marks, the index of the mode
    without and of the mode with reasoning, the cells without, the cells with."""
    k, g = len(paper_order()), len(REPORT_GROUPS)
    return slice(0, k), k, k + 1, slice(k + 2, k + 2 + g), slice(k + 2 + g, k + 2 + 2 * g)


def attack_rows(data: ReportData, model: str) -> list[dict]:
    """Per attacked mode: the clean and attacked cells and the decrease ratio per group."""
    out = []
    for m in data.modes.get(model, []):
        mode = mode_or_none(m)
        if mode is None or not mode.attack:
            continue
        clean = mode.clean().name
        entry = {"mode": clean, "attack_mode": m, "attack": mode.attack, "groups": {}}
        for g in REPORT_GROUPS:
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
        mode = mode_or_none(m)
        if mode is None or mode.thresholds is None or mode.attack:
            continue
        loud, pitch = mode.thresholds
        out.append([loud, pitch, m, *(data.cell(model, m, g) for g in vocabulary.GROUPS)])
    return sorted(out, key=lambda r: (r[1], r[0], r[2]))
