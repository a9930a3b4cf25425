"""Frames measured one way are never reused, plotted or described as measured another way.

The class of bug: a setting that changes what ``frames.parquet`` holds but is
not part of its cache key (the frames' provenance ``parameters``), so a rerun
keeps stale frames and cues computed from them.  The pitch tracker is such a
setting; so is every other field of :class:`dnia.cues.features.FeatureSettings`.
"""

from __future__ import annotations

from dataclasses import fields, replace
from pathlib import Path

import pytest

from dnia.cues.features import FeatureSettings
from dnia.cues.trackers import PITCH_TRACKERS
from dnia.store import read_table
from tests.safety.conftest import copy_sample, dnia, one_line_error, tree

#: A changed value for each numeric field, still valid.
_CHANGED = {
    "frame_s": 0.03,
    "hop_s": 0.02,
    "pitch_floor_hz": 60.0,
    "pitch_ceiling_hz": 500.0,
    "pitch_time_step_s": 0.005,
    "pitch_rate_hz": 8000,
    "min_voiced_s": 0.1,
}


def test_every_feature_setting_and_every_tracker_is_in_the_frames_key():
    base = FeatureSettings()
    names = {f.name for f in fields(FeatureSettings)} - {"pitch_tracker"}
    assert names == set(_CHANGED), "a new FeatureSettings field needs a value here"
    keys = [base.as_dict()]
    keys += [replace(base, **{n: v}).as_dict() for n, v in _CHANGED.items()]
    keys += [replace(base, pitch_tracker=t).as_dict() for t in PITCH_TRACKERS if t != "praat"]
    assert all(a != b for i, a in enumerate(keys) for b in keys[i + 1 :])
    # What the provenance records reads back as the same settings (dnia plot redraws them).
    for tracker in PITCH_TRACKERS:
        settings = replace(base, pitch_tracker=tracker, min_voiced_s=0.08)
        assert FeatureSettings.from_dict(settings.as_dict()) == settings


def _prov(root: Path, name: str) -> dict:
    return read_table(root / "derived" / f"{name}.parquet", name)[1]


@pytest.mark.slow
@pytest.mark.parametrize("tracker", ["pyin-filled", "piptrack"])
def test_a_new_tracker_recomputes_frames_and_cues_and_keeps_the_words(tmp_path, tracker):
    root = copy_sample(tmp_path / "ROOT", clips=3)
    args = ["precompute-cues", str(root), "--aligner", "faster-whisper"]
    first = dnia(*args)
    assert first.returncode == 0, first.stderr
    words = read_table(root / "derived" / "words.parquet", "words")
    done = dnia(*args, "--pitch-tracker", tracker)
    assert done.returncode == 0, done.stderr
    assert "3 computed" in done.stdout + done.stderr
    label = PITCH_TRACKERS[tracker].label
    assert _prov(root, "frames")["pitch_tracker"] == label
    assert _prov(root, "cues")["cue_stage"]["features"]["pitch_tracker"] == label
    now = read_table(root / "derived" / "words.parquet", "words")
    assert now[0].equals(words[0]) and now[1]["cue_stage"] == words[1]["cue_stage"]
    again = dnia(*args, "--pitch-tracker", tracker)
    assert "3 up to date" in again.stdout + again.stderr


def test_an_unknown_tracker_is_a_usage_error_that_writes_nothing(root):
    before = tree(root)
    proc = dnia("precompute-cues", str(root), "--pitch-tracker", "Praat")
    assert proc.returncode == 2 and "praat" in proc.stderr and "Traceback" not in proc.stderr
    assert tree(root) == before
    one_line_error(dnia("decide", str(root / "audio" / "VU_002.wav"), "--pitch-tracker", "x"))
