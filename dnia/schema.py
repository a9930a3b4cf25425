"""The Arrow schemas of every DNIA table, declared once (docs/tables.md).

Every writer builds its table with :func:`table_from_rows` (or checks it with
:func:`conform`) and every reader checks what it reads against the same
schema, so the tables cannot drift apart.  Keys are ``clip_id`` (``LU_001``)
plus an index where a clip has many rows.  Times are seconds (float64) from the
clip's start.

The Hugging Face ``datasets`` features of each table are derived from these
schemas by :func:`hf_features` (the ``uncertainty`` column becomes a
``ClassLabel(names=["LU", "VU"])``, the audio a ``datasets.Audio``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import pyarrow as pa

UNCERTAINTY_NAMES: tuple[str, ...] = ("LU", "VU")
LETTERS: tuple[str, ...] = ("A", "B", "C", "D", "E")

CLIPS = pa.schema(
    [
        pa.field("clip_id", pa.string(), nullable=False),
        pa.field("audio_name", pa.string(), nullable=False),
        pa.field("uncertainty", pa.string(), nullable=False),  # "LU" | "VU"
        pa.field("transcription", pa.string(), nullable=False),
        pa.field("choices", pa.list_(pa.string()), nullable=False),  # 5 options, A..E
        pa.field("answer", pa.string(), nullable=False),  # "A".."E"
        pa.field("label", pa.int8(), nullable=False),  # 0..4
        pa.field("label_distribution", pa.list_(pa.float64()), nullable=False),  # 5 floats > 0
        pa.field("label_source", pa.string(), nullable=False),
        pa.field("votes", pa.list_(pa.int32())),  # 5 counts, or null
        pa.field("audio_sha256", pa.string()),
        pa.field("duration_s", pa.float64()),
        pa.field("sample_rate", pa.int32()),
        pa.field("channels", pa.int16()),
        pa.field("peak_dbfs", pa.float64()),
        pa.field("split", pa.string()),
    ]
)

WORDS = pa.schema(
    [
        pa.field("clip_id", pa.string(), nullable=False),
        pa.field("word_index", pa.int32(), nullable=False),
        pa.field("word", pa.string(), nullable=False),
        pa.field("start", pa.float64()),  # null where the aligner gave no time
        pa.field("end", pa.float64()),
        pa.field("score", pa.float64()),
        pa.field("status", pa.string(), nullable=False),  # aligned | interpolated | missing
        pa.field("segment_index", pa.int32()),
    ]
)

WORD_STATUSES: tuple[str, ...] = ("aligned", "interpolated", "missing")

SEGMENTS = pa.schema(
    [
        pa.field("clip_id", pa.string(), nullable=False),
        pa.field("segment_index", pa.int32(), nullable=False),
        pa.field("text", pa.string(), nullable=False),
        pa.field("start", pa.float64(), nullable=False),
        pa.field("end", pa.float64(), nullable=False),
        pa.field("duration_s", pa.float64(), nullable=False),
        pa.field("is_long", pa.bool_(), nullable=False),
        # aligned | interpolated | spread (dnia.cues.segments); null in an older table
        pa.field("timing", pa.string()),
    ]
)

FRAMES = pa.schema(
    [
        pa.field("clip_id", pa.string(), nullable=False),
        pa.field("t", pa.float64(), nullable=False),  # end of the one-second segment [t-1, t]
        pa.field("loudness", pa.float64()),
        pa.field("pitch_hz", pa.float64()),  # null where the second has no voiced frame
    ]
)

CUES = pa.schema(
    [
        pa.field("clip_id", pa.string(), nullable=False),
        pa.field("loudness_time", pa.float64()),  # null: no change above the threshold
        pa.field("loudness_delta", pa.float64()),
        pa.field("loudness_direction", pa.string()),  # "decrease" | "increase" | null
        pa.field("pitch_time", pa.float64()),
        pa.field("pitch_delta", pa.float64()),
        pa.field("pitch_direction", pa.string()),  # "rise" | "fall" | null
        pa.field("loudness_threshold", pa.float64(), nullable=False),
        pa.field("pitch_threshold_hz", pa.float64(), nullable=False),
        pa.field("edge_exclusion_s", pa.float64(), nullable=False),
        pa.field("cue_text", pa.string(), nullable=False),
    ]
)

SPLITS = pa.schema(
    [
        pa.field("clip_id", pa.string(), nullable=False),
        pa.field("split", pa.string(), nullable=False),
        pa.field("seed", pa.int64(), nullable=False),
        pa.field("strategy", pa.string(), nullable=False),
    ]
)

#: The ``prompts`` config of the loader: one row per clip and prompt mode,
#: ready for a model (``prompt`` = ``system`` + the join + ``user``).
PROMPTS = pa.schema(
    [
        pa.field("clip_id", pa.string(), nullable=False),
        pa.field("mode", pa.string(), nullable=False),
        pa.field("uncertainty", pa.string(), nullable=False),  # "LU" | "VU"
        pa.field("prompt", pa.string(), nullable=False),
        pa.field("system", pa.string(), nullable=False),
        pa.field("user", pa.string(), nullable=False),
        pa.field("choices", pa.list_(pa.string()), nullable=False),
        pa.field("answer", pa.string(), nullable=False),
        pa.field("label", pa.int8(), nullable=False),
        pa.field("label_distribution", pa.list_(pa.float64()), nullable=False),
        pa.field("split", pa.string()),
    ]
)

#: Columns of a root's ``data_manifest.csv`` and of the repository's release
#: manifest, in order.  Audio columns are empty where the audio is absent.
MANIFEST_COLUMNS: tuple[str, ...] = (
    "clip_id",
    "audio_name",
    "uncertainty",
    "annotation_sha256",
    "sha256",
    "bytes",
    "duration_s",
    "sample_rate",
    "channels",
    "subtype",
    "frames",
    "peak_dbfs",
)

SCHEMAS: dict[str, pa.Schema] = {
    "clips": CLIPS,
    "words": WORDS,
    "segments": SEGMENTS,
    "frames": FRAMES,
    "cues": CUES,
    "splits": SPLITS,
    "prompts": PROMPTS,
}


def table_from_rows(name: str, rows: Iterable[Mapping[str, Any]]) -> pa.Table:
    """Build table ``name`` from dict rows, with exactly its schema's columns.

    Missing keys become nulls (an error for a non-nullable column); keys the
    schema does not know are an error, so a typo cannot slip through.
    """
    schema = SCHEMAS[name]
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
    types are cast where Arrow can cast them safely.
    """
    schema = SCHEMAS[name]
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
    0/1; with ``with_audio`` an ``audio`` column of ``datasets.Audio`` is
    appended (``decode=False`` unless ``decode_audio``: decoding needs
    torchcodec and FFmpeg, docs/architecture.md).
    """
    import datasets

    features = datasets.Features.from_arrow_schema(SCHEMAS[name])
    if "uncertainty" in features:
        features["uncertainty"] = datasets.ClassLabel(names=list(UNCERTAINTY_NAMES))
    if with_audio:
        features["audio"] = datasets.Audio(decode=decode_audio)
    return features
