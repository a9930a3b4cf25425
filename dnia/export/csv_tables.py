"""``dnia export --format csv``: flat tables for spreadsheets.

``OUT/clips.csv`` has one row per clip and only scalar cells: the five
options become ``choice_A`` .. ``choice_E``, the label distribution ``p_A`` ..
``p_E``, the votes ``votes_A`` .. ``votes_E``; ``uncertainty`` is ``LU``/``VU``;
``audio_path`` is the absolute path of the clip's file (empty where absent);
``cue_text`` (where a cues table exists) keeps its line breaks inside a quoted
cell.  ``words.csv``, ``segments.csv``, ``frames.csv`` and ``cues.csv`` are the
derived tables as they are, where the root has them.

UTF-8, a header row, LF line ends, empty cells for nulls, floats written
exactly (Python's shortest round-trip form).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dnia.export.common import (
    ExportResult,
    check_out,
    concat_splits,
    derived_available,
    load_built,
    staged_folder,
    uncertainty_names,
)
from dnia.schema import LETTERS


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def clip_rows(root: Path, clips: Any) -> tuple[list[str], list[list[str]]]:
    """Header and rows of ``clips.csv``."""
    cols = clips.to_pydict()
    header = ["clip_id", "audio_name", "uncertainty", "transcription"]
    header += [f"choice_{x}" for x in LETTERS]
    header += ["answer", "label"]
    header += [f"p_{x}" for x in LETTERS]
    header += ["label_source"]
    header += [f"votes_{x}" for x in LETTERS]
    header += ["audio_sha256", "duration_s", "sample_rate", "channels", "peak_dbfs", "split"]
    header += ["audio_path"]
    has_cues = "cue_text" in cols
    if has_cues:
        header.append("cue_text")
    kinds = uncertainty_names(cols["uncertainty"])
    audio_dir = Path(root) / "audio"
    rows = []
    for i in range(clips.num_rows):
        votes = cols["votes"][i] or [None] * len(LETTERS)
        row: list[Any] = [cols["clip_id"][i], cols["audio_name"][i], kinds[i]]
        row += [cols["transcription"][i], *cols["choices"][i]]
        row += [cols["answer"][i], cols["label"][i], *cols["label_distribution"][i]]
        row += [cols["label_source"][i], *votes]
        row += [cols[c][i] for c in ("audio_sha256", "duration_s", "sample_rate", "channels")]
        row += [cols["peak_dbfs"][i], cols["split"][i]]
        row.append(str((audio_dir / cols["audio_name"][i]).resolve()) if cols["audio"][i] else None)
        if has_cues:
            row.append(cols["cue_text"][i])
        rows.append([_cell(v) for v in row])
    return header, rows


def table_rows(table: Any) -> tuple[list[str], list[list[str]]]:
    """Header and rows of a table whose columns are all scalars."""
    cols = table.to_pydict()
    header = list(cols)
    return header, [[_cell(cols[c][i]) for c in header] for i in range(table.num_rows)]


def _write(path: Path, header: Sequence[str], rows: Sequence[Sequence[str]]) -> None:
    with path.open("w", encoding="utf-8", newline="") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(header)
        w.writerows(rows)


def export_csv(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    force: bool = False,
    votes_path: str | os.PathLike | None = None,
    jobs: int | None = 1,
    **_: Any,
) -> ExportResult:
    """Write ``clips.csv`` and the derived tables as CSV into ``out``."""
    from dnia.root import open_root

    rootp = Path(open_root(root).path).resolve()
    outp = check_out(out, rootp, force=force, reads=[votes_path])
    names = ["clips", *derived_available(rootp)]
    built = load_built(rootp, names, votes_path=votes_path, jobs=jobs)
    result = ExportResult(out=outp, format="csv")
    with staged_folder(outp) as tmp:
        for name, b in built.items():
            table = concat_splits(b)
            if name == "clips":
                header, rows = clip_rows(rootp, table)
            else:
                header, rows = table_rows(table)
            _write(tmp / f"{name}.csv", header, rows)
            result.files.append(f"{name}.csv")
            result.counts[name] = len(rows)
            result.notes += [t for _, t in b.messages]
    return result
