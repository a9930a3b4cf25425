"""The report's position-bias section: where ``--permute`` ran, what the option order did.

For each model, mode and group (All, VU, LU) whose latest run had
``--permute cyclic`` or ``all`` (:mod:`dnia.prompting.rotations`), over the
clips with a current row in every rotation:

* the pick rate **by position shown** (A..E as displayed, over every
  rotation's prompt) against the pick rate **by option** (the original
  options picked, over the same prompts): a model that picks by position
  has the first peaked and the second spread over the options;
* the winning rate and mean C = 1/KL(rho || rho*) of the **plain** rows (the
  paper's order, the identity rotation) beside the **debiased** ones (rho the
  mean over the rotations of each rotation's distribution mapped back to the
  options: :mod:`dnia.eval.permutation`), with McNemar's test between the
  plain and debiased picks on the same clips.

Written as its own section of ``report.md`` (:func:`position_markdown`), its
own CSV ``position_bias.csv`` (:func:`position_csv`) and the
``position_bias`` list of ``summary.json`` (:func:`position_summary`).
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from dnia.eval import metrics
from dnia.eval.permutation import average
from dnia.eval.run.current import CurrentRows
from dnia.prompting.rotations import IDENTITY, position_of, rotations
from dnia.vocabulary import LETTERS

#: The groups of the section, in the report's column order.
GROUPS: tuple[str, ...] = ("All", "VU", "LU")

#: The CSV file of the section.
CSV_NAME = "position_bias.csv"


@dataclass(frozen=True)
class PositionBias:
    """One model x mode x group under ``--permute`` (the module docstring).

    Rates are fractions of the ``n * rotations`` prompts; C means are over the
    clips whose C is finite.
    """

    model: str
    mode: str
    permute: str
    group: str
    n: int
    rotations: int
    by_position: dict[str, float]
    by_option: dict[str, float]
    plain_winning_rate: float
    debiased_winning_rate: float
    plain_confidence: float
    debiased_confidence: float
    mcnemar: metrics.McNemar


@dataclass(frozen=True)
class _Clip:
    """One clip of one model and mode: its plain row and every rotation's row."""

    plain: Mapping[str, Any]
    rows: list[Mapping[str, Any]]


def _complete_clips(
    found: CurrentRows,
) -> dict[tuple[str, str, str], list[_Clip]]:
    """(scorer_key, mode, permute) -> the clips with a row in every rotation of the permute."""
    rotated: dict[tuple[str, str], dict[str, dict[str, Mapping[str, Any]]]] = {}
    permutes: dict[tuple[str, str], str] = {}
    for r in found.rotated:
        key = (r["scorer_key"], r["mode"])
        rotated.setdefault(key, {}).setdefault(r["clip_id"], {})[r["rotation"]] = r
        permutes[key] = str(r.get("permute"))
    out: dict[tuple[str, str, str], list[_Clip]] = {}
    for plain in found.rows:
        key = (plain["scorer_key"], plain["mode"])
        if key not in permutes:
            continue
        wanted = rotations(permutes[key])[1:]
        have = rotated[key].get(plain["clip_id"], {})
        if all(w in have for w in wanted):
            clip = _Clip(plain, [plain, *(have[w] for w in wanted)])
            out.setdefault((*key, permutes[key]), []).append(clip)
    return out


def _confidence(dist: Sequence[float], rho_star: Sequence[float]) -> float:
    return metrics.confidence(dist, rho_star)


def _finite_mean(values: Sequence[float]) -> float:
    finite = [v for v in values if math.isfinite(v)]
    return float(np.mean(finite)) if finite else math.nan


def _rates(counts: Sequence[int], total: int) -> dict[str, float]:
    return {x: (c / total if total else math.nan) for x, c in zip(LETTERS, counts)}


def _bias(model: str, mode: str, permute: str, group: str, clips: list[_Clip]) -> PositionBias:
    """The figures of one model, mode and group from its complete clips."""
    shown = [0] * len(LETTERS)
    option = [0] * len(LETTERS)
    plain_ok, deb_ok, plain_c, deb_c = [], [], [], []
    for clip in clips:
        for r in clip.rows:
            option[int(r["pick"])] += 1
            shown[position_of(int(r["pick"]), r.get("rotation") or IDENTITY)] += 1
        label, rho_star = int(clip.plain["label"]), clip.plain["label_distribution"]
        deb = average([r["rho"] for r in clip.rows])
        plain_ok.append(int(clip.plain["pick"]) == label)
        deb_ok.append(int(np.argmax(deb)) == label)
        plain_c.append(_confidence(clip.plain["rho"], rho_star))
        deb_c.append(_confidence(deb, rho_star))
    prompts = sum(len(c.rows) for c in clips)
    return PositionBias(
        model=model,
        mode=mode,
        permute=permute,
        group=group,
        n=len(clips),
        rotations=len(rotations(permute)),
        by_position=_rates(shown, prompts),
        by_option=_rates(option, prompts),
        plain_winning_rate=float(np.mean(plain_ok)),
        debiased_winning_rate=float(np.mean(deb_ok)),
        plain_confidence=_finite_mean(plain_c),
        debiased_confidence=_finite_mean(deb_c),
        mcnemar=metrics.mcnemar(plain_ok, deb_ok),
    )


def position_bias(found: CurrentRows, models: Mapping[str, str]) -> list[PositionBias]:
    """The section's figures, per model, mode and group (``models``: scorer_key -> label).

    Empty where no current mode ran with ``--permute``.
    """
    out: list[PositionBias] = []
    for (key, mode, permute), clips in _complete_clips(found).items():
        model = models.get(key, key[:10])
        for group in GROUPS:
            members = [c for c in clips if group == "All" or c.plain["uncertainty"] == group]
            if members:
                out.append(_bias(model, mode, permute, group, members))
    return out


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.2f}"


def _num(x: float) -> str:
    return "-" if math.isnan(x) else f"{x:.3f}"


def _table(header: Sequence[str], rows: Sequence[Sequence[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return [*lines, *("| " + " | ".join(r) + " |" for r in rows), ""]


def position_markdown(biases: Sequence[PositionBias]) -> list[str]:
    """The section of ``report.md`` (no lines where ``--permute`` did not run)."""
    if not biases:
        return []
    parts = [
        "## Position bias (--permute)",
        "",
        "Each prompt scored under every rotation of its options (cyclic: the 4 rotations of "
        "A-D, E kept last; all: the 5 rotations of A-E). Pick rates in % of the prompts of "
        "every rotation: by the position shown (the letter the model answered) and by the "
        "option it meant (mapped back). Plain = the paper's order; debiased = each rotation's "
        "A-E distribution mapped back to the options and averaged, its argmax the pick. "
        "McNemar compares the plain and the debiased picks on the same clips.",
        "",
        "### Pick rate by position shown against by option (%)",
        "",
    ]
    head = ["model", "mode", "permute", "group", "clips"]
    head += [f"shown {x}" for x in LETTERS] + [f"option {x}" for x in LETTERS]
    rows = [
        [b.model, f"`{b.mode}`", b.permute, b.group, str(b.n)]
        + [_pct(b.by_position[x]) for x in LETTERS]
        + [_pct(b.by_option[x]) for x in LETTERS]
        for b in biases
    ]
    parts += _table(head, rows)
    parts += ["### Plain against debiased", ""]
    head = ["model", "mode", "permute", "group", "clips", "WR plain %", "WR debiased %"]
    head += ["C plain", "C debiased", "only plain", "only debiased", "McNemar p"]
    rows = [
        [
            b.model,
            f"`{b.mode}`",
            b.permute,
            b.group,
            str(b.n),
            _pct(b.plain_winning_rate),
            _pct(b.debiased_winning_rate),
            _num(b.plain_confidence),
            _num(b.debiased_confidence),
            str(b.mcnemar.only_a),
            str(b.mcnemar.only_b),
            f"{b.mcnemar.p_value:.4g}",
        ]
        for b in biases
    ]
    return parts + _table(head, rows)


#: The columns of :data:`CSV_NAME`.
CSV_COLUMNS: tuple[str, ...] = (
    "model",
    "mode",
    "permute",
    "group",
    "n",
    "rotations",
    *(f"shown_{x}" for x in LETTERS),
    *(f"option_{x}" for x in LETTERS),
    "plain_winning_rate",
    "debiased_winning_rate",
    "plain_confidence",
    "debiased_confidence",
    "mcnemar_only_plain",
    "mcnemar_only_debiased",
    "mcnemar_statistic",
    "mcnemar_p_value",
    "mcnemar_method",
)


def _csv_value(x: Any) -> Any:
    return "" if isinstance(x, float) and math.isnan(x) else x


def position_csv(biases: Sequence[PositionBias]) -> str:
    """The text of :data:`CSV_NAME` (a header only where ``--permute`` did not run)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for b in biases:
        m = b.mcnemar
        row = [b.model, b.mode, b.permute, b.group, b.n, b.rotations]
        row += [b.by_position[x] for x in LETTERS] + [b.by_option[x] for x in LETTERS]
        row += [b.plain_winning_rate, b.debiased_winning_rate]
        row += [b.plain_confidence, b.debiased_confidence]
        row += [m.only_a, m.only_b, m.statistic, m.p_value, m.method]
        w.writerow([_csv_value(v) for v in row])
    return buf.getvalue()


def position_summary(biases: Sequence[PositionBias]) -> list[dict[str, Any]]:
    """The ``position_bias`` list of ``summary.json`` (NaN as null)."""

    def clean(x: Any) -> Any:
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        return None if isinstance(x, float) and math.isnan(x) else x

    return [clean(asdict(b)) for b in biases]
