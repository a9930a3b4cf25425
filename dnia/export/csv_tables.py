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
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia.export.flat import flat_exporter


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


def _write_table(path: Path, table: pa.Table) -> None:
    header, rows = table_rows(table)
    _write(path, header, rows)


#: The ``csv`` export (:data:`dnia.export.FORMATS`).
export_csv = flat_exporter("csv", _write_table)
