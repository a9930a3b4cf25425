"""The report's section on sampled scoring: where ``--scoring sample:K`` ran, what was unparsed.

For each model and mode with current sampled rows (:mod:`dnia.eval.sampling`:
rows with a ``scoring`` input), over every current row of it (the paper's
order and, under ``--permute``, every rotation): the settings (K,
temperature, seed, alpha, how the backend answered), the prompts, the
answers drawn, how many of them the strict parser could not read
(``unparsed``, also as a fraction of the answers) and the prompts with at
least one unparsed answer (a mode with many of them measures the model's
answer format more than its judgment).

Written as its own section of ``report.md`` (:func:`sampled_markdown`) and
the ``sampling`` list of ``summary.json`` (:func:`sampled_summary`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

from dnia.eval.run.current import CurrentRows


@dataclass(frozen=True)
class SampledMode:
    """One model x mode scored by sampling (module docstring)."""

    model: str
    mode: str
    k: int
    temperature: float
    seed: int
    alpha: float
    answers_by: str
    prompts: int
    answers: int
    unparsed: int
    prompts_with_unparsed: int

    @property
    def unparsed_rate(self) -> float:
        """Unparsed answers as a fraction of all the answers drawn."""
        return self.unparsed / self.answers if self.answers else 0.0


def sampled_modes(found: CurrentRows, models: Mapping[str, str]) -> list[SampledMode]:
    """The section's figures per model and mode (``models``: scorer_key -> label); empty
    where no current row was sampled."""
    groups: dict[tuple[str, str, str], list[Mapping[str, Any]]] = {}
    for row in [*found.rows, *found.rotated]:
        method = row.get("scoring")
        if method:
            key = (row["scorer_key"], row["mode"], repr(sorted(method.items())))
            groups.setdefault(key, []).append(row)
    out = []
    for (scorer_key, mode, _), rows in groups.items():
        m = rows[0]["scoring"]
        how = m.get("answers", "")
        if m.get("max_tokens") or m.get("max_new_tokens"):
            how += f", at most {m.get('max_tokens') or m.get('max_new_tokens')} token(s)"
        unparsed = [int(r.get("unparsed", 0)) for r in rows]
        out.append(
            SampledMode(
                model=models.get(scorer_key, scorer_key[:10]),
                mode=mode,
                k=int(m["k"]),
                temperature=float(m["temperature"]),
                seed=int(m["seed"]),
                alpha=float(m["alpha"]),
                answers_by=how,
                prompts=len(rows),
                answers=len(rows) * int(m["k"]),
                unparsed=sum(unparsed),
                prompts_with_unparsed=sum(1 for u in unparsed if u),
            )
        )
    return out


def sampled_markdown(modes: Sequence[SampledMode]) -> list[str]:
    """The section's lines of ``report.md``."""
    lines = [
        "## Sampled scoring (--scoring sample:K)",
        "",
        "rho = the counts of the answers the strict parser read, with add-alpha smoothing "
        "((count + alpha) / (parsed + 5 alpha)); the pick = the most frequent answer (the "
        "earliest letter on a tie). Unparsed answers are left out of rho and counted here, "
        "over every current prompt of the mode (each rotation under --permute).",
        "",
        "| model | mode | K | temperature | seed | alpha | answers | prompts | answers drawn "
        "| unparsed | unparsed % | prompts with unparsed |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in modes:
        lines.append(
            f"| {m.model} | {m.mode} | {m.k} | {m.temperature:g} | {m.seed} | {m.alpha:g} "
            f"| {m.answers_by} | {m.prompts} | {m.answers} | {m.unparsed} "
            f"| {100 * m.unparsed_rate:.2f}% | {m.prompts_with_unparsed} |"
        )
    return [*lines, ""]


def sampled_summary(modes: Sequence[SampledMode]) -> list[dict[str, Any]]:
    """The ``sampling`` list of ``summary.json``."""
    return [{**asdict(m), "unparsed_rate": m.unparsed_rate} for m in modes]
