"""``dnia export --format csv``: the flat tables as CSV, one file per table.

``OUT/clips.csv`` has one row per clip and ``words.csv``, ``segments.csv``,
``frames.csv``, ``cues.csv`` the derived tables where the root has them: the
same tables, columns and order as the ``jsonl`` export
(:mod:`dnia.export.flat`: ``choice_A`` .. ``choice_E``, ``p_A`` .. ``p_E``,
``votes_A`` .. ``votes_E``, ``uncertainty`` as ``LU``/``VU``, ``label`` the
index 0-4 of ``answer``, ``cue_text`` with its line breaks inside a quoted
cell, the audio as ``--audio`` says, ``audio_path`` by default), with
``OUT/schema.json`` giving each column's type, unit, description and the
pandas and polars dtypes to read it with (a CSV file holds no types).

UTF-8, a header row, LF line ends, empty cells for nulls, ``true``/``false``
for booleans, floats written exactly (Python's shortest round-trip form).
"""

from __future__ import annotations

import csv
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia.errors import DniaError
from dnia.export.common import ExportResult, check_out, derived_available, load_built, staged_folder
from dnia.export.flat import AUDIO_MODES, SCHEMA_FILE, flat_tables, schema_json


def _cell(value: Any) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)
    return str(value)


def table_rows(table: pa.Table) -> tuple[list[str], list[list[str]]]:
    """Header and rows of a flat table (every column a scalar)."""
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
    audio: str = "path",
    force: bool = False,
    votes_path: str | os.PathLike | None = None,
    jobs: int | None = 1,
    **_: Any,
) -> ExportResult:
    """Write the flat tables of the DNIA root ``root`` as CSV into ``out`` (module docstring)."""
    from dnia.root import open_root

    if audio not in AUDIO_MODES:
        raise DniaError(f"--audio {audio!r}: expected one of {', '.join(AUDIO_MODES)}")
    rootp = Path(open_root(root).path).resolve()
    outp = check_out(out, rootp, force=force, reads=[votes_path])
    names = ["clips", *derived_available(rootp)]
    built = load_built(rootp, names, votes_path=votes_path, jobs=jobs)
    tables = flat_tables(rootp, built, audio)
    result = ExportResult(out=outp, format="csv")
    for b in built.values():
        result.notes += [t for _, t in b.messages]
    with staged_folder(outp) as tmp:
        for name, table in tables.items():
            header, rows = table_rows(table)
            _write(tmp / f"{name}.csv", header, rows)
            result.files.append(f"{name}.csv")
            result.counts[name] = len(rows)
        text = schema_json("csv", {n: (f"{n}.csv", t) for n, t in tables.items()})
        (tmp / SCHEMA_FILE).write_text(text, encoding="utf-8")
        result.files.append(SCHEMA_FILE)
    return result
