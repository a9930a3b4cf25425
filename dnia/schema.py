"""The Arrow schemas of every DNIA table, declared once (docs/tables.md).

Every writer builds its table with :func:`dnia.tables.table_from_rows` (or checks it with
:func:`dnia.tables.conform`) and every reader checks what it reads against the same
schema, so the tables cannot drift apart.  Keys are ``clip_id`` (``LU_001``)
plus an index where a clip has many rows.  Times are seconds (float64) from the
clip's start.

Every field carries, in its Arrow field metadata, a ``description`` and,
where the values have one, a ``unit`` (``s``, ``Hz``, ``dBFS``, ...), so a
Parquet file the toolkit writes describes its own columns
(``pyarrow.parquet.read_schema(path).field("t").metadata``); :func:`dnia.tables.describe`
gives them as text.

The Hugging Face ``datasets`` features of each table are derived from these
schemas by :func:`dnia.tables.hf_features`: ``uncertainty`` becomes
``ClassLabel(names=["LU", "VU"])``, ``label`` ``ClassLabel(names=["A", .., "E"])``
(null where a clip has no label yet), the audio a ``datasets.Audio``.
``datasets`` features hold no descriptions, so the loader puts them in
``DatasetInfo.description`` and the Arrow field metadata of its tables
(:func:`dnia.tables.with_descriptions`).

Building, checking and describing tables of these schemas (:func:`table_from_rows`,
:func:`conform`, :func:`describe`, :func:`hf_features`) is :mod:`dnia.tables`.

The module is over 500 lines because it declares every table, each column with
its description and unit, in one place: that is what keeps the tables in step.
"""

from __future__ import annotations

import pyarrow as pa

from dnia.cue_kinds import Column, cue_columns, frame_columns

#: Field metadata keys of every schema field.
DESCRIPTION_KEY = b"description"
UNIT_KEY = b"unit"


def _field(
    name: str, type_: pa.DataType, description: str, *, unit: str = "", nullable: bool = True
) -> pa.Field:
    """A schema field with its description (and unit) in the field metadata."""
    meta = {DESCRIPTION_KEY: description.encode("utf-8")}
    if unit:
        meta[UNIT_KEY] = unit.encode("utf-8")
    return pa.field(name, type_, nullable=nullable, metadata=meta)


_CLIP_ID = "Clip id: the audio file name without its extension (LU_001, VU_002)."
_UNCERTAINTY = (
    "The clip's uncertainty type: 'LU' (language uncertainty) or 'VU' (vocal-tone "
    "uncertainty); a ClassLabel (0 LU, 1 VU) in datasets; null on a clip of new recordings "
    "whose type is not filled in yet."
)
_CHOICES = "The five next-step options, A to E in order, without their letter prefixes."
_ANSWER = (
    "The human-chosen option as a letter 'A'..'E'; on new recordings without one, the "
    "majority of the listeners' votes; null where the clip has no label yet (nor a single "
    "most-voted option)."
)
_LABEL = (
    "The human-chosen option as an index 0..4 (A=0 .. E=4, the letter is in 'answer'); a "
    "ClassLabel(names=['A'..'E']) in datasets; null where the clip has no label yet."
)
_DISTRIBUTION = (
    "rho*, the human label distribution over A..E: five values > 0 summing to 1 "
    "(see label_source); null where the clip has no label and no votes."
)
_SPLIT = "The clip's split (train, validation, test, fold_0, ..) from dnia split; null without one."

CLIPS = pa.schema(
    [
        _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
        _field(
            "audio_name",
            pa.string(),
            "The audio file name as the annotation gives it, in ROOT/audio/ (LU_001.wav).",
            nullable=False,
        ),
        _field("uncertainty", pa.string(), _UNCERTAINTY),
        _field(
            "transcription",
            pa.string(),
            "The release transcription, whitespace collapsed (what the paper's prompts use).",
            nullable=False,
        ),
        _field("choices", pa.list_(pa.string()), _CHOICES, nullable=False),
        _field("answer", pa.string(), _ANSWER),
        _field("label", pa.int8(), _LABEL),
        _field("label_distribution", pa.list_(pa.float64()), _DISTRIBUTION, unit="probability"),
        _field(
            "label_source",
            pa.string(),
            "Which rule made label_distribution: 'majority, smoothed eps=0.05' (one label), "
            "'votes' or 'votes, smoothed eps=0.05' (listeners' vote counts), 'dawid-skene' or "
            "'dawid-skene, smoothed eps=0.05' (their Dawid-Skene posterior); null without either.",
        ),
        _field(
            "votes",
            pa.list_(pa.int32()),
            "Listeners' vote counts over A..E (the root's votes/ or a votes CSV); null where the "
            "clip has no votes.",
            unit="votes",
        ),
        _field(
            "audio_sha256",
            pa.string(),
            "sha256 of the audio file's bytes, hex; null where the audio is absent or unreadable.",
        ),
        _field(
            "duration_s",
            pa.float64(),
            "Duration of the audio (frames / sample rate); null without readable audio.",
            unit="s",
        ),
        _field(
            "sample_rate",
            pa.int32(),
            "Sample rate of the audio file; null without readable audio.",
            unit="Hz",
        ),
        _field(
            "channels",
            pa.int16(),
            "Channels of the audio file (never downmixed); null without readable audio.",
            unit="channels",
        ),
        _field(
            "peak_dbfs",
            pa.float64(),
            "Sample peak of the audio, 20*log10(max |x|) with full scale 1.0; null without "
            "readable audio.",
            unit="dBFS",
        ),
        _field("split", pa.string(), _SPLIT),
    ]
)

WORD_STATUSES: tuple[str, ...] = ("aligned", "interpolated", "missing")

WORDS = pa.schema(
    [
        _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
        _field(
            "word_index",
            pa.int32(),
            "Position of the word in the release transcription, from 0.",
            nullable=False,
        ),
        _field(
            "word",
            pa.string(),
            "The release transcription's word (split on whitespace, punctuation kept).",
            nullable=False,
        ),
        _field(
            "start",
            pa.float64(),
            "Start of the word from the clip's start; null where status is 'missing'.",
            unit="s",
        ),
        _field(
            "end",
            pa.float64(),
            "End of the word from the clip's start; null where status is 'missing'.",
            unit="s",
        ),
        _field(
            "score",
            pa.float64(),
            "The aligner's confidence for the word, 0..1 (mean over its backend words); null "
            "where the aligner gave none, and for interpolated and missing words.",
            unit="probability",
        ),
        _field(
            "status",
            pa.string(),
            "'aligned' (times from the aligner), 'interpolated' (times filled in between the "
            "timed neighbours) or 'missing' (no times).",
            nullable=False,
        ),
        _field(
            "segment_index",
            pa.int32(),
            "The sub-instruction (segments.segment_index) the word belongs to; null where none.",
        ),
    ]
)

SEGMENTS = pa.schema(
    [
        _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
        _field(
            "segment_index",
            pa.int32(),
            "Position of the sub-instruction in the clip, from 0.",
            nullable=False,
        ),
        _field("text", pa.string(), "The sub-instruction's text.", nullable=False),
        _field(
            "start",
            pa.float64(),
            "Start of the sub-instruction from the clip's start (the first starts at 0), "
            "rounded to the millisecond.",
            unit="s",
            nullable=False,
        ),
        _field(
            "end",
            pa.float64(),
            "End of the sub-instruction (the end of its last timed word; the last ends at the "
            "clip's end), rounded to the millisecond.",
            unit="s",
            nullable=False,
        ),
        _field(
            "duration_s",
            pa.float64(),
            "Duration of the sub-instruction: end - start.",
            unit="s",
            nullable=False,
        ),
        _field(
            "is_long",
            pa.bool_(),
            "True when duration_s is at least 1.5 times the median duration of the clip's "
            "other sub-instructions (a duration cue).",
            nullable=False,
        ),
        _field(
            "timing",
            pa.string(),
            "Where start and end came from: 'aligned' (both from words the aligner timed, or "
            "the clip's edges), 'interpolated' (an end estimated from the neighbouring words), "
            "'spread' (the aligner timed no word of the clip: spread by word count, and the "
            "cue block has no Duration lines unless --allow-estimated-durations); null in a "
            "table written before dnia recorded it.",
        ),
    ]
)


def _kind_field(column: Column) -> pa.Field:
    """The schema field of a column a cue kind declares (:class:`dnia.cue_kinds.Column`)."""
    return _field(
        column.name,
        getattr(pa, column.type)(),
        column.description,
        unit=column.unit,
        nullable=column.nullable,
    )


def frames_schema() -> pa.Schema:
    """The ``frames`` table: ``clip_id``, ``t``, then every cue kind's frame columns.

    Built from the kinds' table (:func:`dnia.cue_kinds.frame_columns`) when
    called; :data:`FRAMES` is it as the table stands at import.
    """
    return pa.schema(
        [
            _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
            _field(
                "t",
                pa.float64(),
                "End of the one-second segment [t-1, t] the row describes, from the clip's "
                "start (1, 2, 3, ..).",
                unit="s",
                nullable=False,
            ),
            *(_kind_field(c) for c in frame_columns()),
        ]
    )


def cues_schema() -> pa.Schema:
    """The ``cues`` table: ``clip_id``, every cue kind's columns and parameters, the edge, the block.

    Built from the kinds' table (:func:`dnia.cue_kinds.cue_columns`) when
    called; :data:`CUES` is it as the table stands at import.
    """
    return pa.schema(
        [
            _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
            *(_kind_field(c) for c in cue_columns()),
            _field(
                "edge_exclusion_s",
                pa.float64(),
                "Changes in the first and last this many seconds are ignored (paper: 3).",
                unit="s",
                nullable=False,
            ),
            _field(
                "cue_text",
                pa.string(),
                "The clip's cue block in the paper's format (loudness, pitch and duration "
                "lines, newline-separated), the text the prompts embed.",
                nullable=False,
            ),
        ]
    )


FRAMES = frames_schema()
CUES = cues_schema()

SPLITS = pa.schema(
    [
        _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
        _field(
            "split",
            pa.string(),
            "The clip's split: train, validation, test, or fold_0 .. with K folds.",
            nullable=False,
        ),
        _field("seed", pa.int64(), "The seed the split was drawn with.", nullable=False),
        _field(
            "strategy",
            pa.string(),
            "How it was drawn, e.g. 'ratios=0.8,0.1,0.1;stratify=uncertainty,label'.",
            nullable=False,
        ),
    ]
)

#: The ``prompts`` config of the loader: one row per clip and prompt mode,
#: ready for a model (``prompt`` = ``system`` + the join + ``user``).
PROMPTS = pa.schema(
    [
        _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
        _field(
            "mode",
            pa.string(),
            "The prompt mode (transcript, cues-noreason, ..; see 'dnia eval --help').",
            nullable=False,
        ),
        _field("uncertainty", pa.string(), _UNCERTAINTY),
        _field(
            "prompt",
            pa.string(),
            "The whole prompt as the paper gives it: system, a blank line, user.",
            nullable=False,
        ),
        _field("system", pa.string(), "The paper's system prompt.", nullable=False),
        _field(
            "user",
            pa.string(),
            "The user turn: the instruction (and cue block) and the five options.",
            nullable=False,
        ),
        _field("choices", pa.list_(pa.string()), _CHOICES, nullable=False),
        _field("answer", pa.string(), _ANSWER),
        _field("label", pa.int8(), _LABEL),
        _field("label_distribution", pa.list_(pa.float64()), _DISTRIBUTION, unit="probability"),
        _field("split", pa.string(), _SPLIT),
    ]
)

#: ``derived/transcripts.parquet`` (``dnia transcribe``): Whisper's own transcript of each clip.
TRANSCRIPT_WORD = pa.struct(
    [
        ("word", pa.string()),
        ("start", pa.float64()),
        ("end", pa.float64()),
        ("probability", pa.float64()),
    ]
)

TRANSCRIPTS = pa.schema(
    [
        _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
        _field(
            "text",
            pa.string(),
            "Whisper's transcript of the clip, its segments joined with single spaces.",
            nullable=False,
        ),
        _field(
            "words",
            pa.list_(TRANSCRIPT_WORD),
            "Whisper's words in order: the word as decoded (punctuation attached), its start "
            "and end in seconds from the clip's start, and its probability (0..1).",
            nullable=False,
        ),
        _field(
            "model",
            pa.string(),
            "The Whisper model (tiny.en, small, or the folder given).",
            nullable=False,
        ),
        _field(
            "initial_prompt",
            pa.string(),
            "The initial prompt given to Whisper (the paper's by default); null without one.",
        ),
        _field("beam_size", pa.int16(), "Beam width of the decoding.", nullable=False),
        _field(
            "reference_words",
            pa.int32(),
            "Words of the annotation's transcription after the WER normalisation "
            "(dnia.transcribe.wer); null where the annotation has no transcription.",
            unit="words",
        ),
        _field(
            "edits",
            pa.int32(),
            "Word-level edit distance (substitutions + deletions + insertions) between the "
            "normalised annotation transcription and this transcript; null without a reference.",
            unit="words",
        ),
        _field(
            "wer",
            pa.float64(),
            "edits / reference_words for this clip (pool edits and reference_words over clips "
            "for a corpus WER); null without a reference.",
            unit="ratio",
        ),
        _field(
            "hesitations",
            pa.list_(pa.string()),
            "The hesitation tokens (um, uh, hmm, ..: dnia.transcribe.wer.HESITATIONS) Whisper "
            "kept in this transcript, lowercased, in order.",
            nullable=False,
        ),
        _field(
            "audio_sha256",
            pa.string(),
            "sha256 of the audio file the transcript was computed from, hex.",
            nullable=False,
        ),
    ]
)

#: ``derived/options.parquet`` (``dnia options``): the paper's stage 1 per clip.
OPTIONS = pa.schema(
    [
        _field("clip_id", pa.string(), _CLIP_ID, nullable=False),
        _field("reasoning", pa.string(), "The generator's reasoning.", nullable=False),
        _field(
            "choices",
            pa.list_(pa.string()),
            "The five generated next-step options, A to E, without letter prefixes; E is "
            "always 'Ask another person near you for direction'.",
            nullable=False,
        ),
        _field(
            "generator", pa.string(), "The generator spec (hf:smollm2, openai:..).", nullable=False
        ),
        _field(
            "prompt_sha256",
            pa.string(),
            "sha256 of the generation prompt (system prompt and user prompt), hex.",
            nullable=False,
        ),
        _field(
            "shape",
            pa.string(),
            "Which generation prompt of the paper: 'cue' (with the clip's cue block) or 'no-cue'.",
            nullable=False,
        ),
        _field(
            "attempts",
            pa.int16(),
            "Generations it took to pass the mechanical checks (1 = the first).",
            nullable=False,
        ),
        _field(
            "warnings",
            pa.list_(pa.string()),
            "What the checks noticed but do not enforce (e.g. A does not paraphrase the "
            "instruction).",
            nullable=False,
        ),
    ]
)

#: Columns the loader adds to a config beyond its table's schema.
EXTRA_FIELDS: dict[str, pa.Field] = {
    "audio": _field(
        "audio",
        pa.struct([("bytes", pa.binary()), ("path", pa.string())]),
        "The clip's audio: {bytes: null, path: the file's absolute path} (embed_audio / an hf "
        "export: the file's bytes and its name); null where the file is absent. "
        "datasets.Audio(decode=False); decode with dnia.audio.decode.",
    ),
    "cue_text": _field(
        "cue_text",
        pa.string(),
        "The clip's cue block from derived/cues.parquet (see the cues table); null where the "
        "cues table has no row for the clip.",
    ),
}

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
    "transcripts": TRANSCRIPTS,
    "options": OPTIONS,
}

#: The tables whose columns the cue kinds declare, and how to build them.
_KIND_TABLES = {"frames": frames_schema, "cues": cues_schema}


def schema_of(name: str) -> pa.Schema:
    """The schema of table ``name``; ``frames`` and ``cues`` built from the kinds' table now.

    :data:`SCHEMAS` holds every table as it stood at import; a kind registered
    since (a row added to :data:`dnia.cue_kinds.KINDS`) is in what this gives.

    Raises
    ------
    KeyError
        For a name no table has.
    """
    build = _KIND_TABLES.get(name)
    return build() if build is not None else SCHEMAS[name]
