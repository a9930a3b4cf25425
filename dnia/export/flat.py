"""The flat tables of the ``jsonl`` and ``csv`` exports: one layout, the schema's types.

Both formats write the same tables with the same columns, in the same order:
``clips`` always, and ``words``, ``segments``, ``frames``, ``cues`` where the
root has them (docs/tables.md), one file per table (``clips.csv`` /
``clips.jsonl``, ...), plus ``schema.json``, which gives every column's
Arrow type, nullability, unit, description and the dtype to read it as with
pandas and polars.  Every cell is a scalar:

* ``clips``: the table of :data:`dnia.schema.CLIPS` with its lists spread
  over five columns each, ``choice_A`` .. ``choice_E`` (``choices``),
  ``p_A`` .. ``p_E`` (``label_distribution``) and ``votes_A`` .. ``votes_E``
  (``votes``); ``uncertainty`` is the name ``"LU"``/``"VU"``, ``answer`` the
  letter and ``label`` its index 0-4 (a flat file has no class labels; both
  are null for a clip without a label); then ``cue_text`` (null without a
  cues table) and the audio as ``--audio`` says: ``audio_path`` (``path``,
  the file's absolute path), ``audio_base64`` and ``audio_mime``
  (``base64``), or nothing (``none``); null where a clip has no audio.
* the derived tables: their schema's columns as they are.

Read back with the types the schema says (all-null columns and nullable
integers included) through ``schema.json``::

    import json, pandas as pd, polars as pl
    meta = json.load(open("OUT/schema.json"))["tables"]["clips"]
    df = pd.read_csv("OUT/clips.csv", dtype=meta["pandas"],
                     keep_default_na=False, na_values=[""])                  # csv
    df = pd.read_json("OUT/clips.jsonl", lines=True, dtype=meta["pandas"],
                      precise_float=True)                                   # jsonl
    schema = {c: getattr(pl, t) for c, t in meta["polars"].items()}
    df = pl.read_csv("OUT/clips.csv", schema=schema)                                 # csv
    df = pl.read_ndjson("OUT/clips.jsonl", infer_schema_length=None).cast(schema)   # jsonl

pandas reads integers as its nullable ``Int8``/``Int16``/``Int32``/``Int64``,
text as ``string``, booleans as ``boolean`` and floats as ``float64`` (NaN
for null).  ``keep_default_na=False`` keeps a word such as ``None`` or
``NA`` a word; ``precise_float=True`` reads each float back exactly as
written (pandas' default JSON reader gives 0.9500000000000001 for 0.95).
polars' JSON reader cannot read ``Int8``/``Int16`` directly (it panics),
hence the ``cast``.  Both libraries then give the same frame for the csv
and the jsonl files.
"""

from __future__ import annotations

import base64
import inspect
import json
import os
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia.errors import DniaError
from dnia.export.built import concat_splits, derived_available, load_built
from dnia.export.folder import ExportResult, check_out, staged_folder
from dnia.root import Root, open_root
from dnia.schema import DESCRIPTION_KEY, EXTRA_FIELDS, SCHEMAS, UNIT_KEY, schema_of
from dnia.tables import conform, field_doc
from dnia.vocabulary import LETTERS, UNCERTAINTY_TYPES

#: How ``--audio`` puts a clip's audio into the ``clips`` table.
AUDIO_MODES: tuple[str, ...] = ("path", "base64", "none")

#: The derived tables a flat export holds where the root has them.
DERIVED_TABLES: tuple[str, ...] = ("words", "segments", "frames", "cues")

#: The sidecar naming every column's type.
SCHEMA_FILE = "schema.json"

_MIME = {".wav": "audio/wav", ".flac": "audio/flac", ".ogg": "audio/ogg", ".aif": "audio/aiff"}
_MIME[".aiff"] = "audio/aiff"

#: Arrow type -> (pandas dtype, polars dtype name) of a flat column.
_DTYPES: dict[pa.DataType, tuple[str, str]] = {
    pa.string(): ("string", "String"),
    pa.int8(): ("Int8", "Int8"),
    pa.int16(): ("Int16", "Int16"),
    pa.int32(): ("Int32", "Int32"),
    pa.int64(): ("Int64", "Int64"),
    pa.float64(): ("float64", "Float64"),
    pa.bool_(): ("boolean", "Boolean"),
}

#: Columns of the flat ``clips`` table spread from a list column, by the list's name.
_SPREAD: dict[str, str] = {"choices": "choice", "label_distribution": "p", "votes": "votes"}


def _meta(description: str, unit: str = "") -> dict[bytes, bytes]:
    meta = {DESCRIPTION_KEY: description.encode("utf-8")}
    if unit:
        meta[UNIT_KEY] = unit.encode("utf-8")
    return meta


def _spread_fields(f: pa.Field) -> list[pa.Field]:
    doc = field_doc(f)
    prefix = _SPREAD[f.name]
    item = f.type.value_type
    return [
        pa.field(
            f"{prefix}_{x}",
            item,
            nullable=f.nullable,
            metadata=_meta(f"{doc.description} This column: option {x}.", doc.unit),
        )
        for x in LETTERS
    ]


def _audio_fields(audio: str) -> list[pa.Field]:
    if audio == "path":
        return [
            pa.field(
                "audio_path",
                pa.string(),
                metadata=_meta(
                    "Absolute path of the clip's audio file in ROOT/audio/; null where absent."
                ),
            )
        ]
    if audio == "base64":
        return [
            pa.field(
                "audio_base64",
                pa.string(),
                metadata=_meta(
                    "The audio file's bytes, standard base64; null where the file is absent."
                ),
            ),
            pa.field(
                "audio_mime",
                pa.string(),
                metadata=_meta("MIME type of audio_base64 (audio/wav, ..); null with it."),
            ),
        ]
    return []


def flat_schema(name: str, audio: str = "path") -> pa.Schema:
    """The columns of flat table ``name`` (see the module docstring), with descriptions."""
    if name != "clips":
        return schema_of(name)
    fields: list[pa.Field] = []
    for f in SCHEMAS["clips"]:
        fields += _spread_fields(f) if f.name in _SPREAD else [f]
    return pa.schema([*fields, EXTRA_FIELDS["cue_text"], *_audio_fields(audio)])


def _mime(path: Path) -> str:
    return _MIME.get(path.suffix.lower(), "application/octet-stream")


def _audio_columns(root: Path, clips: pa.Table, audio: str) -> dict[str, list[Any]]:
    audio_dir = Root(root).audio_dir
    names = clips.column("audio_name").to_pylist()
    present = [v is not None for v in clips.column("audio").to_pylist()]
    if audio == "path":
        return {
            "audio_path": [
                str((audio_dir / n).resolve()) if have else None for n, have in zip(names, present)
            ]
        }
    if audio == "base64":
        data: list[str | None] = []
        mime: list[str | None] = []
        for n, have in zip(names, present):
            if not have:
                data.append(None)
                mime.append(None)
                continue
            path = audio_dir / n
            try:
                raw = path.read_bytes()
            except OSError as exc:
                raise DniaError(f"{path}: cannot read ({exc.strerror or exc})") from None
            data.append(base64.b64encode(raw).decode("ascii"))
            mime.append(_mime(path))
        return {"audio_base64": data, "audio_mime": mime}
    return {}


def flat_clips(root: Path, clips: pa.Table, audio: str = "path") -> pa.Table:
    """The flat ``clips`` table of a built clips config (``uncertainty`` and ``label`` indices).

    Parameters
    ----------
    root:
        The DNIA root (for the audio paths and bytes).
    clips:
        The loader's clips table: class-label ``uncertainty`` and ``label``,
        an ``audio`` struct column and, where a cues table exists, ``cue_text``.
    audio:
        One of :data:`AUDIO_MODES`.
    """
    if audio not in AUDIO_MODES:
        raise DniaError(f"--audio {audio!r}: expected one of {', '.join(AUDIO_MODES)}")
    schema = flat_schema("clips", audio)
    n = clips.num_rows
    columns: dict[str, list[Any]] = {}
    for f in SCHEMAS["clips"]:
        values = clips.column(f.name).to_pylist()
        if f.name == "uncertainty":
            values = [None if v is None else UNCERTAINTY_TYPES[v] for v in values]
        if f.name in _SPREAD:
            prefix = _SPREAD[f.name]
            for i, x in enumerate(LETTERS):
                # An empty list (new recordings without choices yet) spreads to nulls.
                columns[f"{prefix}_{x}"] = [v[i] if v else None for v in values]
        else:
            columns[f.name] = values
    cues = clips.column("cue_text").to_pylist() if "cue_text" in clips.column_names else None
    columns["cue_text"] = cues if cues is not None else [None] * n
    columns.update(_audio_columns(root, clips, audio))
    return pa.Table.from_pydict({f.name: columns[f.name] for f in schema}, schema=schema)


def flat_table(name: str, table: pa.Table) -> pa.Table:
    """Derived table ``name`` of a built config with exactly its schema's types."""
    return conform(name, table.replace_schema_metadata(None))


def column_types(schema: pa.Schema) -> list[dict[str, Any]]:
    """Each column of a flat table for ``schema.json``: type, nullability, unit, description."""
    out = []
    for f in schema:
        doc = field_doc(f)
        pandas, polars = _DTYPES[f.type]
        out.append(
            {
                "name": f.name,
                "type": str(f.type),
                "nullable": f.nullable,
                "unit": doc.unit or None,
                "description": doc.description,
                "pandas": pandas,
                "polars": polars,
            }
        )
    return out


def schema_json(fmt: str, tables: Mapping[str, tuple[str, pa.Table]]) -> str:
    """The text of ``schema.json`` for tables ``name -> (file name, table)``.

    Per table: its file, row count, the column list of :func:`column_types`
    and two maps, column -> pandas dtype and column -> polars dtype name
    (``getattr(polars, name)``), ready for ``dtype=`` and ``schema=``.
    """
    doc: dict[str, Any] = {
        "format": fmt,
        "about": "Column types of this export (docs/tables.md); see the module docstring of "
        "dnia.export.flat for how to read the files with pandas and polars.",
        "tables": {},
    }
    for name, (file, table) in tables.items():
        cols = column_types(table.schema)
        doc["tables"][name] = {
            "file": file,
            "rows": table.num_rows,
            "columns": cols,
            "pandas": {c["name"]: c["pandas"] for c in cols},
            "polars": {c["name"]: c["polars"] for c in cols},
        }
    return json.dumps(doc, indent=2, ensure_ascii=False) + "\n"


def flat_tables(root: Path, built: Mapping[str, Any], audio: str = "path") -> dict[str, pa.Table]:
    """The flat tables of built configs (``clips`` and the derived ones), by name, in order."""
    out = {}
    for name, b in built.items():
        table = concat_splits(b)
        out[name] = flat_clips(root, table, audio) if name == "clips" else flat_table(name, table)
    return out


def export_flat(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    fmt: str,
    write: Callable[[Path, pa.Table], None],
    audio: str = "path",
    force: bool = False,
    votes_path: str | os.PathLike | None = None,
    keep_unheard: bool = False,
    rho: str = "votes",
    jobs: int | None = 1,
    **_: Any,
) -> ExportResult:
    """Write the flat tables of the DNIA root ``root`` into ``out``, one file per table.

    What the ``jsonl`` and ``csv`` exports share: each table goes to
    ``OUT/<table>.<fmt>`` through ``write(path, table)``, then
    :data:`SCHEMA_FILE` describes them all.

    Raises
    ------
    DniaError
        An ``audio`` not in :data:`AUDIO_MODES`, a missing root, a broken
        annotation, stale derived tables, or an ``out`` that may not be written.
    """
    if audio not in AUDIO_MODES:
        raise DniaError(f"--audio {audio!r}: expected one of {', '.join(AUDIO_MODES)}")
    rootp = Path(open_root(root).path).resolve()
    outp = check_out(out, rootp, force=force, reads=[votes_path])
    names = ["clips", *derived_available(rootp)]
    built = load_built(
        rootp, names, votes_path=votes_path, keep_unheard=keep_unheard, rho=rho, jobs=jobs
    )
    tables = flat_tables(rootp, built, audio)
    result = ExportResult(out=outp, format=fmt)
    for b in built.values():
        result.notes += [t for _, t in b.messages]
    with staged_folder(outp) as tmp:
        for name, table in tables.items():
            file = f"{name}.{fmt}"
            write(tmp / file, table)
            result.files.append(file)
            result.counts[name] = table.num_rows
        text = schema_json(fmt, {n: (f"{n}.{fmt}", t) for n, t in tables.items()})
        (tmp / SCHEMA_FILE).write_text(text, encoding="utf-8")
        result.files.append(SCHEMA_FILE)
    return result


def flat_exporter(fmt: str, write: Callable[[Path, pa.Table], None]) -> Callable[..., ExportResult]:
    """The export function of a flat format (:data:`dnia.export.FORMATS`): :func:`export_flat`
    with its format name and table writer, taking the options every format takes."""

    def export(root: str | os.PathLike, out: str | os.PathLike, **options: Any) -> ExportResult:
        return export_flat(root, out, fmt=fmt, write=write, **options)

    signature = inspect.signature(export_flat)
    export.__signature__ = signature.replace(  # type: ignore[attr-defined]
        parameters=[p for n, p in signature.parameters.items() if n not in ("fmt", "write")]
    )
    export.__name__ = export.__qualname__ = f"export_{fmt}"
    export.__doc__ = (
        f"Write the flat tables of the DNIA root ``root`` as {fmt} into ``out`` "
        "(:func:`dnia.export.flat.export_flat`)."
    )
    return export
