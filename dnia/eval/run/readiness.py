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

from dnia.clips_table import SUPPLIED_BY as CLIP_SOURCES
from dnia.clips_table import lacking, lacking_line
from dnia.errors import DniaError

#: What supplies each thing an evaluated clip needs.
SUPPLIED_BY: dict[str, str] = {
    **CLIP_SOURCES,
    "choices": CLIP_SOURCES["choices"] + " (then --choices-from generated)",
}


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
    if missing:
        raise DniaError(f"{annotation}: cannot evaluate: " + lacking_line(missing, SUPPLIED_BY))


__all__ = ["SUPPLIED_BY", "check_ready", "lacking"]
