"""The paper's vocal cues: sub-instructions, Algorithm 1, durations and the cue block.

"Beyond Text" (TMLR 2024) gives an LLM, beside the transcript, the largest
loudness change and the largest pitch change of the clip (its Algorithm 1)
and the duration of every sub-instruction.  This package computes them:

- :mod:`dnia.cues.subinstructions`: :func:`split_sub_instructions`, the cut
  into sub-instructions that reproduces the paper's examples.
- :mod:`dnia.cues.features`: per-second loudness (mean frame RMS) and pitch
  (Praat, with a voicing decision).
- :mod:`dnia.cues.detect`: Algorithm 1 on those series (or on a stored
  ``frames`` table, at any thresholds).
- :mod:`dnia.cues.segments`: sub-instruction times from a word alignment and
  ``is_long``.
- :mod:`dnia.cue_kinds`: the cue kinds (pitch, loudness, duration), one
  table with each kind's line prefix and place in the block; adding a kind
  is a row there plus the feature that measures it (see that module).
- :mod:`dnia.cues.text`: the cue block in the paper's exact format
  (:func:`render_cue_text`, :func:`render_clip_block`), in the paper's
  wording or the directional one (:data:`CUE_WORDINGS`).
- :mod:`dnia.cues.clip`: one clip's cue stage; :mod:`dnia.cues.pipeline`:
  ``dnia precompute-cues`` over a root (what to reuse, what to run), with
  :mod:`dnia.cues.previous` (what an earlier run left to reuse),
  :mod:`dnia.cues.worker` (one clip read, aligned and measured),
  :mod:`dnia.cues.writer` (the four tables and their provenance) and
  :mod:`dnia.cues.report` (each clip's outcome), run by :mod:`dnia.stages`;
  :mod:`dnia.cues.plot`: ``dnia plot``.

Importing this package imports none of its modules: each name below is
imported from its module when first used (so :mod:`dnia.cue_kinds`, which
the prompts read, loads no numpy).  Most modules import numpy; Praat,
matplotlib and the aligners are imported by the functions that use them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from dnia.lazy import LazyExports

if TYPE_CHECKING:  # the names for type checkers; at run time __getattr__ imports them
    from dnia.cue_kinds import CUE_KINDS, PREFIXES
    from dnia.cues.clip import ClipCues, CueSettings, audio_clip_cues, clip_cues
    from dnia.cues.detect import (
        EDGE_EXCLUSION_S,
        LOUDNESS_THRESHOLD,
        PITCH_THRESHOLD_HZ,
        Change,
        Detection,
        detect_cues,
        detect_from_frames,
    )
    from dnia.cues.features import FeatureSettings, SecondSeries, measure
    from dnia.cues.segments import LONG_RATIO, Segment, build_segments, mark_long
    from dnia.cues.subinstructions import split_sub_instructions, sub_instruction_spans
    from dnia.cues.text import (
        CUE_WORDINGS,
        DEFAULT_CUE_WORDING,
        filter_cue_text,
        render_clip_block,
        render_cue_text,
        replace_cue_lines,
    )

#: The public names, by the module that defines them.
_NAMES: dict[str, tuple[str, ...]] = {
    "dnia.cues.clip": ("ClipCues", "CueSettings", "audio_clip_cues", "clip_cues"),
    "dnia.cues.detect": (
        "EDGE_EXCLUSION_S",
        "LOUDNESS_THRESHOLD",
        "PITCH_THRESHOLD_HZ",
        "Change",
        "Detection",
        "detect_cues",
        "detect_from_frames",
    ),
    "dnia.cues.features": ("FeatureSettings", "SecondSeries", "measure"),
    "dnia.cue_kinds": ("CUE_KINDS", "PREFIXES"),
    "dnia.cues.segments": ("LONG_RATIO", "Segment", "build_segments", "mark_long"),
    "dnia.cues.subinstructions": ("split_sub_instructions", "sub_instruction_spans"),
    "dnia.cues.text": (
        "CUE_WORDINGS",
        "DEFAULT_CUE_WORDING",
        "filter_cue_text",
        "render_clip_block",
        "render_cue_text",
        "replace_cue_lines",
    ),
}
_EXPORTS = LazyExports(__name__, _NAMES)
__getattr__ = _EXPORTS.getattr
__dir__ = _EXPORTS.dir

__all__ = [
    "CUE_KINDS",
    "CUE_WORDINGS",
    "DEFAULT_CUE_WORDING",
    "EDGE_EXCLUSION_S",
    "LONG_RATIO",
    "LOUDNESS_THRESHOLD",
    "PITCH_THRESHOLD_HZ",
    "PREFIXES",
    "Change",
    "ClipCues",
    "CueSettings",
    "Detection",
    "FeatureSettings",
    "SecondSeries",
    "Segment",
    "audio_clip_cues",
    "build_segments",
    "clip_cues",
    "detect_cues",
    "detect_from_frames",
    "filter_cue_text",
    "mark_long",
    "measure",
    "render_clip_block",
    "render_cue_text",
    "replace_cue_lines",
    "split_sub_instructions",
    "sub_instruction_spans",
]
