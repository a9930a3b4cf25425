"""``dnia export --format jsonl``: the flat tables as JSON Lines, one file per table.

``OUT/clips.jsonl`` holds one JSON record per clip and ``words.jsonl``,
``segments.jsonl``, ``frames.jsonl``, ``cues.jsonl`` the derived tables
where the root has them: the same tables, columns and order as the ``csv``
export (:mod:`dnia.export.flat`), with ``OUT/schema.json`` giving each
column's type, unit and description.  Every record has every key of its
table, in order, ``null`` for a null; ``label`` is the index 0-4 of
``answer``.  The audio is as ``--audio`` says:

``path``
    ``audio_path``: the absolute path of the clip's file in the root.
``base64``
    ``audio_base64`` (the file's bytes, standard base64) and ``audio_mime``.
``none``
    no audio field.

A clip without audio has ``audio_path`` / ``audio_base64`` null.  Records are
UTF-8, one per line; floats are written exactly (Python's shortest
round-trip form).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia.export.flat import AUDIO_MODES, flat_exporter

__all__ = ["AUDIO_MODES", "export_jsonl", "records"]


def records(table: pa.Table) -> list[dict[str, Any]]:
    """The JSON records of a flat table: every column, in order, ``None`` for null."""
    return table.to_pylist()


def _write_table(path: Path, table: pa.Table) -> None:
    with path.open("w", encoding="utf-8") as fh:
        for rec in records(table):
            fh.write(json.dumps(rec, ensure_ascii=False) + "\n")


#: The ``jsonl`` export (:data:`dnia.export.FORMATS`).
export_jsonl = flat_exporter("jsonl", _write_table)
