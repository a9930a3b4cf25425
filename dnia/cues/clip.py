"""The cue stage of one clip: from its words and per-second series to table rows.

Given a clip's word alignment (one entry per release word) and its audio (or
its stored per-second series), :func:`clip_cues` computes everything the
``segments``, ``frames`` and ``cues`` tables hold for it, and the
``segment_index`` of each word.  Nothing here aligns or reads files: the
root-level runner (:mod:`dnia.cues.pipeline`) does that.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, field, replace
from typing import Any

import numpy as np

from dnia.cue_kinds import cue_columns, in_block_order
from dnia.cues.detect import (
    EDGE_EXCLUSION_S,
    LOUDNESS_THRESHOLD,
    PITCH_THRESHOLD_HZ,
    Detection,
    detect_cues,
)
from dnia.cues.features import FeatureSettings, SecondSeries, measure
from dnia.cues.segments import (
    LONG_RATIO,
    Segment,
    build_segments,
    has_aligned_word,
    segment_rows,
    word_segment_index,
)
from dnia.cues.text import CUE_WORDINGS, DEFAULT_CUE_WORDING, render_cue_text


@dataclass(frozen=True)
class CueSettings:
    """Every parameter of the cue stage.

    Attributes
    ----------
    loudness_threshold:
        theta_l, linear loudness (mean frame RMS); the paper's 0.03.
    pitch_threshold_hz:
        theta_p in Hz; the paper's 300.
    edge_exclusion_s:
        Seconds at each end in which changes are ignored; the paper's 3.
    long_ratio:
        ``is_long`` rule (:func:`dnia.cues.segments.mark_long`).
    features:
        How the per-second series are measured (the pitch tracker among them).
    cue_wording:
        How ``cue_text`` names the loudness change: ``"paper"`` (always
        "decrease", as the paper prints it) or ``"directional"``
        (:func:`dnia.cues.text.loudness_line`).
    allow_estimated_durations:
        Give a clip none of whose words the aligner timed its ``Duration:``
        lines anyway (spread by word count); by default its block has none.
    """

    loudness_threshold: float = LOUDNESS_THRESHOLD
    pitch_threshold_hz: float = PITCH_THRESHOLD_HZ
    edge_exclusion_s: float = EDGE_EXCLUSION_S
    long_ratio: float = LONG_RATIO
    features: FeatureSettings = field(default_factory=FeatureSettings)
    cue_wording: str = DEFAULT_CUE_WORDING
    allow_estimated_durations: bool = False

    def __post_init__(self) -> None:
        for name in ("loudness_threshold", "pitch_threshold_hz", "edge_exclusion_s"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, not {v!r}")
        if not self.long_ratio > 0:
            raise ValueError(f"long_ratio must be > 0, not {self.long_ratio!r}")
        if self.cue_wording not in CUE_WORDINGS:
            raise ValueError(
                f"cue_wording must be one of {', '.join(CUE_WORDINGS)}, not {self.cue_wording!r}"
            )

    def detection_parameters(self) -> dict[str, float]:
        """Algorithm 1's parameters (and the ``is_long`` rule), for provenance."""
        return {
            "loudness_threshold": float(self.loudness_threshold),
            "pitch_threshold_hz": float(self.pitch_threshold_hz),
            "edge_exclusion_s": float(self.edge_exclusion_s),
            "long_ratio": float(self.long_ratio),
        }

    def text_parameters(self) -> dict[str, Any]:
        """How ``cue_text`` is written from the numbers, for provenance."""
        return {
            "cue_wording": self.cue_wording,
            "allow_estimated_durations": bool(self.allow_estimated_durations),
        }

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["features"] = self.features.as_dict()
        return d


@dataclass
class ClipCues:
    """Everything the cue stage computed for one clip."""

    clip_id: str
    series: SecondSeries
    segments: list[Segment]
    detection: Detection
    cue_text: str
    word_segments: list[int | None]
    #: False when the aligner timed none of the clip's words (its durations are spread).
    aligned: bool = True
    #: Every kind's ``cues`` columns, as their detectors gave them (:data:`dnia.cue_kinds.KINDS`).
    values: dict[str, Any] = field(default_factory=dict)

    def frames_rows(self) -> list[dict[str, Any]]:
        """Rows of the ``frames`` table (:data:`dnia.schema.FRAMES`)."""
        return series_rows(self.clip_id, self.series)

    def segments_rows(self) -> list[dict[str, Any]]:
        """Rows of the ``segments`` table."""
        return segment_rows(self.clip_id, self.segments)

    def cues_row(self) -> dict[str, Any]:
        """The clip's row of the ``cues`` table: each kind's detected columns, the block."""
        return {
            "clip_id": self.clip_id,
            **{c.name: self.values.get(c.name) for c in cue_columns()},
            "edge_exclusion_s": self.detection.edge_exclusion_s,
            "cue_text": self.cue_text,
        }

    def words_rows(self, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
        """``rows`` (the clip's ``words`` rows, in word order) with ``segment_index`` set."""
        return [{**r, "segment_index": s} for r, s in zip(rows, self.word_segments)]


def series_rows(clip_id: str, series: SecondSeries) -> list[dict[str, Any]]:
    """Per-second series as ``frames`` rows (NaN pitch stored as null)."""
    return [
        {
            "clip_id": clip_id,
            "t": float(t),
            "loudness": float(lv),
            "pitch_hz": None if not math.isfinite(p) else float(p),
        }
        for t, lv, p in zip(series.t, series.loudness, series.pitch_hz)
    ]


def series_from_rows(rows: Sequence[Mapping[str, Any]], duration_s: float) -> SecondSeries:
    """The per-second series of a clip from its ``frames`` rows."""
    rows = sorted(rows, key=lambda r: r["t"])
    return SecondSeries(
        t=np.array([r["t"] for r in rows], dtype=np.float64),
        loudness=np.array(
            [math.nan if r["loudness"] is None else r["loudness"] for r in rows], dtype=np.float64
        ),
        pitch_hz=np.array(
            [math.nan if r["pitch_hz"] is None else r["pitch_hz"] for r in rows], dtype=np.float64
        ),
        duration_s=float(duration_s),
    )


def clip_cues(
    clip_id: str,
    text: str,
    words: Sequence[Any],
    series: SecondSeries,
    settings: CueSettings | None = None,
) -> ClipCues:
    """The cue stage of one clip from its words and its per-second series.

    Parameters
    ----------
    clip_id:
        The clip's id.
    text:
        The release transcription.
    words:
        One entry per release word: ``words`` rows, or objects with
        ``start``/``end`` (seconds or None).
    series:
        The clip's per-second loudness and pitch (:func:`dnia.cues.features.measure`).
    settings:
        Thresholds and rules (the paper's defaults), the cue wording and
        whether a clip with no aligned word gets ``Duration:`` lines.
    """
    settings = settings or CueSettings()
    segments = build_segments(text, words, series.duration_s, long_ratio=settings.long_ratio)
    aligned = has_aligned_word(words) or not words
    detection = detect_cues(
        series.t,
        series.loudness,
        series.pitch_hz,
        duration_s=series.duration_s,
        loudness_threshold=settings.loudness_threshold,
        pitch_threshold_hz=settings.pitch_threshold_hz,
        edge_s=settings.edge_exclusion_s,
    )
    values: dict[str, Any] = {}
    for kind in in_block_order():
        values.update(kind.detect(series, settings))
    cue_text = render_cue_text(
        values=values,
        # A clip the aligner timed no word of has durations made up by word count:
        # no Duration lines unless asked for (segments.timing says "spread").
        segments=segments if aligned or settings.allow_estimated_durations else (),
        wording=settings.cue_wording,
    )
    return ClipCues(
        clip_id=clip_id,
        series=series,
        segments=segments,
        detection=detection,
        cue_text=cue_text,
        word_segments=word_segment_index(segments, len(words)),
        aligned=aligned,
        values=values,
    )


def audio_clip_cues(
    clip_id: str,
    samples: np.ndarray,
    sample_rate: int,
    text: str,
    words: Sequence[Any],
    settings: CueSettings | None = None,
    *,
    pitch_tracker: str | None = None,
) -> ClipCues:
    """The cue stage of one clip from its audio and its word alignment.

    Parameters
    ----------
    samples:
        Mono samples in [-1, 1), shape (frames,).
    sample_rate:
        Hz.
    pitch_tracker:
        A tracker name replacing the settings' (:data:`dnia.cues.trackers.PITCH_TRACKERS`);
        ``None`` keeps it (Praat's by default).
    (others as :func:`clip_cues`)
    """
    settings = settings or CueSettings()
    if pitch_tracker is not None:
        settings = replace(settings, features=settings.features.with_tracker(pitch_tracker))
    series = measure(samples, sample_rate, settings.features)
    return clip_cues(clip_id, text, words, series, settings)
