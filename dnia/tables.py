"""Tables of the declared schemas (:mod:`dnia.schema`): built from rows, checked, described.

:func:`table_from_rows` builds a table of a schema from row dicts,
:func:`conform` checks a table read from disk against its schema,
:func:`describe` and :func:`columns_markdown` give each column's unit and
description (docs/tables.md is generated from them), and :func:`hf_features`
derives the Hugging Face ``datasets`` features of a table.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any, NamedTuple

import pyarrow as pa

from dnia.schema import DESCRIPTION_KEY, EXTRA_FIELDS, SCHEMAS, UNIT_KEY, schema_of
from dnia.vocabulary import LETTERS, UNCERTAINTY_TYPES


class ColumnDoc(NamedTuple):
    """What a column is: its name, Arrow type, nullability, unit and description."""

    name: str
    type: pa.DataType
    nullable: bool
    unit: str
    description: str


def field_doc(f: pa.Field) -> ColumnDoc:
    """The :class:`ColumnDoc` of a field carrying the toolkit's field metadata."""
    meta = f.metadata or {}
    return ColumnDoc(
        f.name,
        f.type,
        f.nullable,
        meta.get(UNIT_KEY, b"").decode("utf-8"),
        meta.get(DESCRIPTION_KEY, b"").decode("utf-8"),
    )


def describe(name: str) -> list[ColumnDoc]:
    """The columns of table ``name``, in order, with their units and descriptions."""
    return [field_doc(f) for f in schema_of(name)]


def description_of(column: str, table: str | None = None) -> pa.Field | None:
    """The schema field (with its metadata) of ``column`` in ``table``, or in any table.

    Looks in :data:`EXTRA_FIELDS` too; ``None`` when no schema declares it.
    """
    tables = [schema_of(table)] if table is not None else [schema_of(n) for n in SCHEMAS]
    for schema in tables:
        if column in schema.names:
            return schema.field(column)
    return EXTRA_FIELDS.get(column)


def with_descriptions(schema: pa.Schema, table: str) -> pa.Schema:
    """``schema`` with the field metadata (description, unit) of table ``table``'s columns.

    Used where the schema comes from elsewhere (``datasets.Features.arrow_schema``
    keeps no field metadata); a column no schema declares is left as it is.
    """
    fields = []
    for f in schema:
        known = description_of(f.name, table)
        fields.append(f.with_metadata(known.metadata) if known is not None else f)
    return pa.schema(fields, metadata=schema.metadata)


def columns_text(schema: pa.Schema) -> str:
    """One line per column of ``schema``: ``name (unit): description`` (for a data set's info)."""
    lines = []
    for f in schema:
        doc = field_doc(f)
        unit = f" ({doc.unit})" if doc.unit else ""
        lines.append(f"- {doc.name}{unit}: {doc.description}")
    return "\n".join(lines)


def columns_markdown(fields: Iterable[pa.Field]) -> list[str]:
    """A Markdown table of ``fields``: column, type, nullable, unit, description.

    What docs/tables.md prints per table; a dataset card can print the same
    (``columns_markdown(SCHEMAS["frames"])``).
    """
    lines = ["| column | type | nullable | unit | description |", "|---|---|---|---|---|"]
    for f in fields:
        doc = field_doc(f)
        unit = doc.unit.replace("|", "\\|")
        text = doc.description.replace("|", "\\|")
        lines.append(
            f"| `{f.name}` | `{f.type}` | {'yes' if f.nullable else 'no'} | {unit} | {text} |"
        )
    return lines


def table_from_rows(name: str, rows: Iterable[Mapping[str, Any]]) -> pa.Table:
    """Build table ``name`` from dict rows, with exactly its schema's columns.

    Missing keys become nulls (an error for a non-nullable column); keys the
    schema does not know are an error, so a typo cannot slip through.
    """
    schema = schema_of(name)
    rows = list(rows)
    known = set(schema.names)
    for i, row in enumerate(rows):
        unknown = set(row) - known
        if unknown:
            raise ValueError(f"{name} row {i}: unknown column(s) {sorted(unknown)}")
    columns = {f.name: [row.get(f.name) for row in rows] for f in schema}
    return pa.Table.from_pydict(columns, schema=schema)


def conform(name: str, table: pa.Table) -> pa.Table:
    """Return ``table`` with the schema of ``name``, or raise naming the difference.

    Extra columns are an error; a missing nullable column is added as nulls;
    types are cast where Arrow can cast them safely.  The result carries the
    schema's field metadata (descriptions, units) and ``table``'s schema
    metadata (its provenance).
    """
    schema = schema_of(name)
    extra = [c for c in table.column_names if c not in schema.names]
    if extra:
        raise ValueError(f"{name} table has unknown column(s) {extra}")
    arrays = []
    for f in schema:
        if f.name in table.column_names:
            arrays.append(table.column(f.name).cast(f.type))
        elif f.nullable:
            arrays.append(pa.nulls(table.num_rows, f.type))
        else:
            raise ValueError(f"{name} table lacks the required column {f.name!r}")
    return pa.Table.from_arrays(arrays, schema=schema.with_metadata(table.schema.metadata))


def hf_features(name: str, *, with_audio: bool = False, decode_audio: bool = False) -> Any:
    """The ``datasets.Features`` of table ``name`` (imports ``datasets`` lazily).

    ``uncertainty`` becomes ``ClassLabel(names=["LU", "VU"])`` so a model sees
    0/1, and ``label`` ``ClassLabel(names=["A", "B", "C", "D", "E"])`` (null
    where a clip has no label yet; ``answer`` keeps the letter), so
    ``train_test_split(stratify_by_column="label")`` works and
    ``features["label"].int2str`` names the options.  With ``with_audio`` an
    ``audio`` column of ``datasets.Audio`` is appended (``decode=False``
    unless ``decode_audio``: decoding needs torchcodec and FFmpeg,
    docs/architecture.md).
    """
    import datasets  # deferred: datasets (and torch where installed)

    features = datasets.Features.from_arrow_schema(schema_of(name))
    if "uncertainty" in features:
        features["uncertainty"] = datasets.ClassLabel(names=list(UNCERTAINTY_TYPES))
    if "label" in features:
        features["label"] = datasets.ClassLabel(names=list(LETTERS))
    if with_audio:
        features["audio"] = datasets.Audio(decode=decode_audio)
    return features
