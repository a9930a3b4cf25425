"""The four cue tables of ``dnia precompute-cues`` and their provenance.

Each clip's ``words`` and ``frames`` rows (computed this run or reused) are
assembled into its cue stage (:func:`dnia.cues.clip.clip_cues`, milliseconds)
and written with :func:`dnia.store.write_table`; a table whose bytes did not
change is not rewritten.
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia.cues.clip import ClipCues, CueSettings, clip_cues, series_from_rows
from dnia.cues.features import FeatureSettings
from dnia.cues.trackers import get_pitch_tracker
from dnia.root import Root
from dnia.sources import ClipRecord
from dnia.store import make_provenance, table_bytes, with_provenance, write_table
from dnia.tables import table_from_rows

#: The tables this stage writes, in the order they are written.
TABLES: tuple[str, ...] = ("words", "frames", "segments", "cues")

#: The parameters each table depends on (the ``cue_stage`` of its provenance), so a
#: new threshold rewrites only the cues and a new aligner leaves the frames alone.
_DEPENDS: dict[str, tuple[str, ...]] = {
    "words": ("align",),
    "frames": ("features",),
    "segments": ("align", "detection"),
    "cues": ("align", "features", "detection", "text"),
}

#: What the frames' columns hold (in their provenance), by whether the tracker decides voicing.
_FRAMES_COLUMNS = {
    True: {
        "loudness": "mean frame RMS per second (linear amplitude, samples in [-1, 1))",
        "pitch": "mean voiced F0 per second, Hz; null with less than min_voiced_s voiced",
    },
    False: {
        "loudness": "mean frame RMS per second (linear amplitude, samples in [-1, 1))",
        "pitch": "mean F0 estimate per second, Hz, from every frame (no voicing decision: "
        "pauses have estimates too); null with less than min_voiced_s of frames with one",
    },
}

#: How segments are cut and timed (in their provenance).
_SEGMENTS_RULES = {
    "rule": "sub-instructions of dnia.cues.split_sub_instructions; boundary = end of "
    "the last timed word; first starts at 0, last ends at the clip's end",
    "timing": "aligned: both ends from words the aligner timed (or the clip's edges); "
    "interpolated: an end estimated from the neighbouring words; spread: the aligner "
    "timed no word of the clip, every boundary spread by word count",
}


def text_sha256(text: str) -> str:
    """The checksum of a transcription (a changed text is re-aligned)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


@dataclass
class ClipInputs:
    """A clip's inputs for the cheap stages: its ``words`` and ``frames`` rows and facts."""

    record: ClipRecord
    sha256: str | None
    duration_s: float
    sample_rate: int | None
    words: list[dict[str, Any]]
    frames: list[dict[str, Any]]
    warnings: list[str] = field(default_factory=list)


def assemble(inputs: ClipInputs, settings: CueSettings) -> ClipCues:
    """The cue stage of one clip from its rows."""
    series = series_from_rows(inputs.frames, inputs.duration_s)
    record = inputs.record
    return clip_cues(record.clip_id, record.transcription, inputs.words, series, settings)


@dataclass
class _Facts:
    """Per clip facts the provenances record, clip id -> value."""

    shas: dict[str, str] = field(default_factory=dict)
    durations: dict[str, float] = field(default_factory=dict)
    rates: dict[str, int] = field(default_factory=dict)
    texts: dict[str, str] = field(default_factory=dict)
    warnings: dict[str, list[str]] = field(default_factory=dict)

    def add(self, cid: str, inputs: ClipInputs) -> None:
        if inputs.sha256 is not None:
            self.shas[cid] = inputs.sha256
        self.durations[cid] = inputs.duration_s
        if inputs.sample_rate is not None:
            self.rates[cid] = inputs.sample_rate
        self.texts[cid] = text_sha256(inputs.record.transcription)
        if inputs.warnings:
            self.warnings[cid] = list(inputs.warnings)


def _table_rows(
    order: Sequence[str], ready: Mapping[str, ClipInputs], settings: CueSettings
) -> tuple[dict[str, list[dict[str, Any]]], _Facts]:
    """The rows of the four tables for the clips in ``order``, and their facts."""
    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in TABLES}
    facts = _Facts()
    for cid in order:
        d = ready[cid]
        cc = assemble(d, settings)
        rows["words"].extend(cc.words_rows(sorted(d.words, key=lambda r: r["word_index"])))
        rows["frames"].extend(cc.frames_rows())
        rows["segments"].extend(cc.segments_rows())
        rows["cues"].append(cc.cues_row())
        facts.add(cid, d)
    return rows, facts


def _tracker(features: FeatureSettings) -> dict[str, Any]:
    """The pitch tracker (its provenance label) and the versions of what it runs."""
    entry = get_pitch_tracker(features.pitch_tracker)
    return {"pitch_tracker": entry.label, **entry.versions()}


def _provenances(
    facts: _Facts,
    settings: CueSettings,
    request: Mapping[str, Any],
    features_key: Mapping[str, Any],
    aligner_prov: Mapping[str, Any],
) -> dict[str, dict[str, Any]]:
    """Each table's provenance: what it depends on and the facts of its clips."""
    stage = {
        "align": dict(request),
        "features": dict(features_key),
        "detection": settings.detection_parameters(),
        "text": settings.text_parameters(),
    }
    common = {"audio_sha256": facts.shas, "durations_s": facts.durations}
    staged = {
        name: {"cue_stage": {k: stage[k] for k in keys}, **common}
        for name, keys in _DEPENDS.items()
    }
    aligner_summary = {"aligner": dict(aligner_prov)}
    tracker = _tracker(settings.features)
    columns = _FRAMES_COLUMNS[get_pitch_tracker(settings.features.pitch_tracker).voicing]
    return {
        "words": make_provenance(
            "words", **aligner_prov, **staged["words"], text_sha256=facts.texts
        ),
        "frames": make_provenance(
            "frames",
            **tracker,
            parameters=dict(features_key),
            sample_rates=facts.rates,
            **columns,
            # What is wrong with a clip's audio (truncated, all-silent), kept so
            # that a later run that reuses its rows warns again; absent when none.
            **({"audio_warnings": facts.warnings} if facts.warnings else {}),
            **staged["frames"],
        ),
        "segments": make_provenance(
            "segments",
            **aligner_summary,
            parameters={"long_ratio": settings.long_ratio},
            **_SEGMENTS_RULES,
            **staged["segments"],
        ),
        "cues": make_provenance(
            "cues",
            **aligner_summary,
            **tracker,
            parameters={
                **settings.detection_parameters(),
                **settings.text_parameters(),
                "features": dict(features_key),
            },
            # How cue_text names the loudness change (paper | directional).
            cue_wording=settings.cue_wording,
            **staged["cues"],
        ),
    }


def write_tables(
    root: Root,
    order: Sequence[str],
    ready: Mapping[str, ClipInputs],
    settings: CueSettings,
    request: Mapping[str, Any],
    features_key: Mapping[str, Any],
    aligner_prov: Mapping[str, Any],
) -> list[Path]:
    """Write the four tables for the clips in ``order`` (skipping unchanged files).

    Parameters
    ----------
    root:
        Where to write (``root.derived(name)``).
    order, ready:
        The clip ids to write, in order, and their inputs.
    settings:
        Thresholds and feature settings.
    request, features_key:
        The cache keys of the words and frames (:func:`dnia.cues.pipeline.align_request`,
        the feature settings as a dict).
    aligner_prov:
        The aligner's own provenance fields.

    Returns
    -------
    list of Path
        The files written (those whose bytes changed).
    """
    rows, facts = _table_rows(order, ready, settings)
    provs = _provenances(facts, settings, request, features_key, aligner_prov)
    written = []
    for name in TABLES:
        path = root.derived(name)
        table = with_provenance(table_from_rows(name, rows[name]), provs[name])
        if path.is_file() and path.read_bytes() == table_bytes(table):
            continue
        write_table(path, table, provs[name], name=name)
        written.append(path)
    return written
