"""What a clip must have before it can be evaluated, and the one-line error when it has not.

A release's clips have everything.  Clips of new recordings (``dnia ingest
--recordings``) start with nothing but audio; the evaluation needs each
clip's transcription, its LU/VU type, a label (the release's, or the
majority of listeners' votes) and, unless the choices come from
``dnia options`` (``--choices-from generated``), the annotation's five choices.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dnia.errors import DniaError

#: What supplies each thing an evaluated clip needs.
SUPPLIED_BY: dict[str, str] = {
    "transcription": "dnia transcribe ROOT --fill",
    "type": "the type column of the annotation (LU or VU)",
    "label": "listeners' votes (dnia annotate), or the annotation's label column",
    "choices": "dnia options ROOT --generator SPEC (then --choices-from generated)",
}


def lacking(record: Any, label_row: Mapping[str, Any], *, need_choices: bool = True) -> list[str]:
    """What of :data:`SUPPLIED_BY` ``record`` (with its label row) does not have."""
    out = []
    if not record.transcription:
        out.append("transcription")
    if record.uncertainty is None:
        out.append("type")
    if label_row.get("label") is None:
        out.append("label")
    if need_choices and not record.choices:
        out.append("choices")
    return out


def check_ready(
    annotation: Path,
    records: Sequence[Any],
    labels: Mapping[str, Mapping[str, Any]],
    *,
    need_choices: bool = True,
) -> None:
    """Refuse, in one line, a run over clips that lack what the evaluation needs.

    Raises
    ------
    DniaError
        Naming the first clips and, for each thing missing, what supplies it.
    """
    missing: dict[str, list[str]] = {}
    for rec in records:
        for what in lacking(rec, labels[rec.clip_id], need_choices=need_choices):
            missing.setdefault(what, []).append(rec.clip_id)
    if not missing:
        return
    parts = []
    for what, ids in missing.items():
        shown = ", ".join(ids[:3]) + (f" and {len(ids) - 3} more" if len(ids) > 3 else "")
        parts.append(f"{len(ids)} clips have no {what} ({shown}; from {SUPPLIED_BY[what]})")
    raise DniaError(f"{annotation}: cannot evaluate: " + "; ".join(parts))
