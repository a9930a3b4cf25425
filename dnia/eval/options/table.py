"""The options table, ``ROOT/derived/options.parquet``: read, rewritten, and put into prompts.

:func:`write_options` is the last step of ``dnia options`` (the clips of a
run replace their rows, the other rows are kept); :func:`with_generated_choices`
is what ``dnia eval --choices-from generated`` does with the table.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

from dnia.errors import DniaError, few
from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT
from dnia.prompting.prompts import prompt_sha256
from dnia.root import Root

if TYPE_CHECKING:
    from dnia.eval.options.outcome import OptionsOutcome


def read_options(path: str | Path) -> dict[str, dict[str, Any]]:
    """The rows of an options table by clip id (an absent file reads as no rows)."""
    from dnia.store import read_table  # deferred: pyarrow

    path = Path(path)
    if not path.is_file():
        return {}
    table, _ = read_table(path, "options")
    return {row["clip_id"]: row for row in table.to_pylist()}


def write_options(
    root: Root,
    records: Sequence[Any],
    outcome: OptionsOutcome,
    identity: Mapping[str, Any],
    parameters: Mapping[str, Any],
) -> dict[str, dict[str, Any]]:
    """Rewrite ``ROOT/derived/options.parquet`` with this run's clips; the rows it replaced.

    Rows of clips not in the run are kept (annotation order first, then the
    rest by id); a failed clip's earlier row is removed (``outcome.removed``).
    The caller holds the root's lock.
    """
    from dnia.store import make_provenance, write_table  # deferred: pyarrow
    from dnia.tables import table_from_rows  # deferred: pyarrow

    before = read_options(outcome.path)
    rows = dict(before)
    for c in outcome.clips:
        if c.options is None:
            if rows.pop(c.clip_id, None) is not None:
                outcome.removed.append(c.clip_id)
            continue
        rows[c.clip_id] = {
            "clip_id": c.clip_id,
            "reasoning": c.options.reasoning,
            "choices": list(c.options.choices),
            "generator": outcome.generator,
            "prompt_sha256": c.prompt_sha256,
            "shape": outcome.shape,
            "attempts": len(c.attempts),
            "warnings": list(c.warnings),
        }
    order = {rec.clip_id: i for i, rec in enumerate(records)}
    ids = sorted(rows, key=lambda cid: (order.get(cid, len(order)), cid))
    prov = make_provenance(
        "options",
        generator=outcome.generator,
        generator_identity=dict(identity),
        shape=outcome.shape,
        system_prompt_sha256=prompt_sha256(GENERATION_SYSTEM_PROMPT),
        parameters=dict(parameters),
        failed={c.clip_id: c.reason for c in outcome.failed},
    )
    outcome.path.parent.mkdir(parents=True, exist_ok=True)
    write_table(outcome.path, table_from_rows("options", [rows[c] for c in ids]), prov)
    return before


def with_generated_choices(root: Root, records: Sequence[Any]) -> list[Any]:
    """The records with the choices of ``ROOT/derived/options.parquet`` instead of their own.

    Raises
    ------
    DniaError
        Naming the clips the table has no row for (none generated yet, or
        their options failed the checks).
    """
    rows = read_options(root.derived("options"))
    missing = [rec.clip_id for rec in records if rec.clip_id not in rows]
    if missing:
        where = root.derived("options")
        what = "has no options for" if where.is_file() else "not found: no options for"
        raise DniaError(
            f"{where} {what} {few(missing)}; generate them with 'dnia options {root.path} "
            f"--generator SPEC' (a clip whose options failed the checks has no row)"
        )
    return [replace(rec, choices=tuple(rows[rec.clip_id]["choices"])) for rec in records]


__all__ = ["read_options", "with_generated_choices", "write_options"]
