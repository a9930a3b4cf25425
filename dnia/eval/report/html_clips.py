"""The clips of ``report.html``: what the page shows of each clip, and where its audio is.

:func:`clip_entries` joins the report's current result rows with the DNIA
root they were run on (the root the folder's latest run recorded in
``DIR/results/current.json``, or the one given): each clip's transcription,
options, cue block (``ROOT/derived/cues.parquet``), its human label and
rho*, and per model and mode the model's rho, pick, reasoning and attack
paraphrase.  The audio player's source is a path **relative** to the report's
folder, so the results folder and the root can move together.  Where the
root is gone (moved or deleted since the run), is not a DNIA root, or has
no audio for some clips, the clips have no player and :attr:`ClipEntries.notes`
says why, in one line each (the page and stderr show them).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any
from urllib.parse import quote

from dnia.errors import DniaError, few
from dnia.eval.run.current import record_path
from dnia.eval.run.record_merge import folder_record
from dnia.root import Root, open_root
from dnia.vocabulary import LETTERS


@dataclass
class ClipEntries:
    """The clips of the page and the notes on what it could not show.

    Attributes
    ----------
    clips:
        One JSON-safe dict per clip, in the latest run's order (see :func:`clip_entries`).
    notes:
        One line per thing missing (no root, no audio, no cues table).
    root:
        The root read, or ``None`` where none could be.
    """

    clips: list[dict[str, Any]]
    notes: list[str] = field(default_factory=list)
    root: Path | None = None


def recorded_root(out_dir: str | Path) -> str:
    """The root the latest run into ``out_dir`` read, as its run record (or its shards') says
    ("" for none)."""
    data = folder_record(out_dir, partial=True)[0] or {}
    run = data.get("runs", {}).get(data.get("latest"), {})
    return str(run.get("root") or "")


def _open(out_dir: Path, root: str | Path | None) -> tuple[Root | None, list[str]]:
    """The root to read (given, or recorded by the run), or ``None`` and the line saying why."""
    given = root is not None
    where = str(root) if given else recorded_root(out_dir)
    if not where:
        return None, [
            f"{record_path(out_dir)} names no root: no audio players, transcriptions or "
            "options (give the root with --root ROOT)"
        ]
    path = Path(where)
    if given:
        return open_root(path), []  # a root the user named must be one (RootError, exit 2)
    if not path.exists():
        return None, [
            f"{path}: the root no longer exists (moved or deleted since the run): no audio "
            "players, transcriptions or options; give its new place with --root ROOT"
        ]
    try:
        return open_root(path), []
    except DniaError as exc:
        return None, [f"{exc}: no audio players, transcriptions or options"]


def _records(root: Root) -> tuple[dict[str, Any], list[str]]:
    """clip id -> annotation record of ``root``, or nothing and the line saying why."""
    try:
        return {r.clip_id: r for r in root.records()}, []
    except DniaError as exc:
        return {}, [f"{exc}: no transcriptions or options on the page"]


def _cue_texts(root: Root) -> tuple[dict[str, str], list[str]]:
    """clip id -> the cue block of ``ROOT/derived/cues.parquet`` (empty where there is none)."""
    path = root.derived("cues")
    if not path.is_file():
        return {}, []
    from dnia.store import read_table  # deferred: pyarrow

    try:
        table, _ = read_table(path, "cues")
    except DniaError as exc:
        return {}, [f"{exc}: no cue blocks on the page"]
    ids = table.column("clip_id").to_pylist()
    return dict(zip(ids, table.column("cue_text").to_pylist())), []


def _audio_links(
    root: Root, records: Mapping[str, Any], clips: Sequence[str], folder: Path
) -> tuple[dict[str, str], list[str]]:
    """clip id -> its audio's URL relative to ``folder``, and a line for clips without audio."""
    links: dict[str, str] = {}
    missing: list[str] = []
    for clip in clips:
        rec = records.get(clip)
        path = root.audio_path(rec) if rec is not None else None
        if path is None or not path.is_file():
            missing.append(clip)
            continue
        rel = os.path.relpath(path.resolve(), folder.resolve())
        links[clip] = quote(Path(rel).as_posix())
    if not missing:
        return links, []
    if not links:
        return links, [f"{root.audio_dir}: no audio for any clip of the report: no audio players"]
    n = len(missing)
    return links, [
        f"{root.audio_dir}: no audio for {n} clip{'s' if n != 1 else ''} "
        f"({few(missing)}): no player for {'them' if n != 1 else 'it'}"
    ]


def _result(row: Mapping[str, Any]) -> dict[str, Any]:
    """What the page shows of one result row: model, mode, rho, pick, reasoning, paraphrase."""
    out: dict[str, Any] = {
        "model": row["_model"],
        "mode": row["mode"],
        "rho": [round(float(x), 6) for x in row["rho"]],
        "pick": int(row["pick"]),
        "agree": int(row["pick"]) == int(row["label"]),
    }
    if row.get("reasoning"):
        out["reasoning"] = str(row["reasoning"])
    if row.get("attack_transcription"):
        out["attack"] = str(row["attack_transcription"])
    return out


def clip_entries(
    out_dir: str | Path,
    rows: Sequence[Mapping[str, Any]],
    clips: Sequence[str],
    folder: str | Path,
    *,
    root: str | Path | None = None,
) -> ClipEntries:
    """The clips of ``report.html`` in ``folder`` from the report's rows (labelled with ``_model``).

    Each clip is ``{"id", "group", "label", "rho_star", "label_source",
    "transcription", "options", "cues", "audio", "results"}``; ``audio`` is
    the URL of the clip relative to ``folder`` (``None`` without a player),
    ``results`` one :func:`_result` per model and mode.  ``root`` overrides
    the root the run recorded (a root moved since).

    Raises
    ------
    RootError
        When ``root`` is given and is not a DNIA root (the recorded root is only noted).
    """
    out_dir, folder = Path(out_dir), Path(folder)
    by_clip: dict[str, list[Mapping[str, Any]]] = {}
    for r in rows:
        by_clip.setdefault(r["clip_id"], []).append(r)
    order = [c for c in clips if c in by_clip] + [c for c in by_clip if c not in clips]
    opened, notes = _open(out_dir, root)
    records: dict[str, Any] = {}
    cues: dict[str, str] = {}
    links: dict[str, str] = {}
    if opened is not None:
        records, more = _records(opened)
        notes += more
        cues, more = _cue_texts(opened)
        notes += more
        if records:
            links, more = _audio_links(opened, records, order, folder)
            notes += more
    entries = []
    for clip in order:
        first, rec = by_clip[clip][0], records.get(clip)
        entries.append(
            {
                "id": clip,
                "group": str(first["uncertainty"]),
                "label": LETTERS[int(first["label"])],
                "rho_star": [round(float(x), 6) for x in first["label_distribution"]],
                "label_source": str(first.get("label_source", "")),
                "transcription": rec.transcription if rec is not None else None,
                "options": list(rec.choices) if rec is not None else None,
                "cues": cues.get(clip),
                "audio": links.get(clip),
                "results": [_result(r) for r in by_clip[clip]],
            }
        )
    return ClipEntries(entries, notes, opened.path if opened is not None else None)
