"""Which clips ``--limit N`` and ``--limit-total N`` evaluate.

``--limit N`` keeps the first ``N`` clips of each uncertainty group (LU and
VU), in annotation order: the clips lm-evaluation-harness evaluates with
``--limit N`` on the tasks of ``dnia export --format lm-eval``, whose
``limit`` applies to each task and whose tasks are one per LU/VU group, each
in annotation order.  ``--limit-total N`` keeps the first ``N`` clips of the
annotation, whatever their group.  ``dnia eval``, ``dnia eval grid`` and
``scripts/bench_eval.py`` all select through :func:`select_clips`.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, TypeVar

from dnia.errors import DniaError

T = TypeVar("T")


def select_clips(
    records: Sequence[T],
    *,
    limit: int | None = None,
    limit_total: int | None = None,
    group_of: Any = None,
) -> list[T]:
    """The records ``--limit`` / ``--limit-total`` keep, in annotation order.

    Parameters
    ----------
    records:
        The clips in annotation order (:class:`dnia.sources.ClipRecord` or
        anything with an ``uncertainty`` attribute).
    limit:
        Keep the first ``limit`` clips of each uncertainty group (LU, VU).
    limit_total:
        Keep the first ``limit_total`` clips.
    group_of:
        A function of a record giving its group (default its ``uncertainty``).

    Raises
    ------
    DniaError
        When both limits are given, or either is below 1.
    """
    if limit is not None and limit_total is not None:
        raise DniaError(
            "--limit (clips per LU/VU group) and --limit-total (first clips) are exclusive: "
            "give one"
        )
    for name, value in (("--limit", limit), ("--limit-total", limit_total)):
        if value is not None and (isinstance(value, bool) or int(value) != value or value < 1):
            raise DniaError(f"{name} must be a positive integer, got {value!r}")
    if limit_total is not None:
        return list(records[:limit_total])
    if limit is None:
        return list(records)
    group = group_of or (lambda r: r.uncertainty)
    seen: dict[Any, int] = {}
    out = []
    for r in records:
        g = group(r)
        if seen.get(g, 0) < limit:
            out.append(r)
        seen[g] = seen.get(g, 0) + 1
    return out
