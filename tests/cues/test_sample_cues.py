"""Algorithm 1 and is_long against the embedded sample's ground truth (dnia/sample).

The sample's VU clips carry vocal cues synthesised at recorded times (see
dnia/sample/README.md): loudness drops (VU_001, VU_005), pitch rises to
~440 Hz (VU_002, VU_004) and slowed phrases (VU_003, VU_004).  The report
below lists, per ground-truth cue, what the method finds.  The test holds
what it can honestly detect:

* every loudness drop: the loudness cue is a decrease whose later second
  overlaps the quiet phrase;
* every pitch rise: the pitch cue is a rise whose later second overlaps it;
* no clip without a pitch rise has a pitch cue (plain speech never changes
  its per-second mean F0 by 300 Hz);
* every slowed phrase is a long sub-instruction, and no VU clip without one
  has a long sub-instruction (word times from the ground-truth phrase spans).

It does not hold that clips without a loudness drop have no loudness cue:
plain speech changes its per-second mean RMS by more than theta_l = 0.03 from
one second to the next, so Algorithm 1 reports a loudness change in most
clips (the report shows them).
"""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dnia.cues import build_segments, detect_cues, measure
from dnia.sources import read_annotation


def _ground_truth(root: Path) -> dict[str, list[dict]]:
    out: dict[str, list[dict]] = {}
    with (root / "ground_truth.csv").open(newline="", encoding="utf-8") as fh:
        for r in csv.DictReader(fh):
            r["start_s"], r["end_s"] = float(r["start_s"]), float(r["end_s"])
            out.setdefault(r["clip_id"], []).append(r)
    return out


def _words_from_phrases(phrases: list[dict]) -> list[dict]:
    words = []
    for p in phrases:
        n = len(p["text"].split())
        e = np.linspace(p["start_s"], p["end_s"], n + 1)
        words += [{"start": float(e[k]), "end": float(e[k + 1])} for k in range(n)]
    return words


def _overlaps(t: float, phrase: dict) -> bool:
    """The later second [t-1, t] of a change overlaps the phrase."""
    return t - 1.0 < phrase["end_s"] and t > phrase["start_s"]


@pytest.fixture(scope="module")
def analysed(sample_root):
    records = {r.clip_id: r for r in read_annotation(sample_root / "annotation.csv")}
    gt = _ground_truth(sample_root)
    out = {}
    for cid, rec in records.items():
        x, sr = sf.read(sample_root / "audio" / rec.audio_name, dtype="float32")
        s = measure(x, sr)
        d = detect_cues(s.t, s.loudness, s.pitch_hz, duration_s=s.duration_s)
        phrases = gt[cid]
        assert " ".join(p["text"] for p in phrases) == rec.transcription
        segs = build_segments(rec.transcription, _words_from_phrases(phrases), s.duration_s)
        out[cid] = (d, segs, phrases)
    return out


def test_sample_ground_truth_cues(analysed):
    report, misses = [], []
    for cid, (d, segs, phrases) in analysed.items():
        cued = [p for p in phrases if p["cue"] != "none"]
        lc = (
            f"{d.loudness.direction} at {d.loudness.time:g} s ({d.loudness.delta:.3f})"
            if d.loudness
            else "none"
        )
        pc = (
            f"{d.pitch.direction} at {d.pitch.time:g} s ({d.pitch.delta:.0f} Hz)"
            if d.pitch
            else "none"
        )
        longs = [s.text for s in segs if s.is_long]
        report.append(f"{cid}: loudness cue {lc}; pitch cue {pc}; long: {longs or 'none'}")
        for p in cued:
            span = f"[{p['start_s']:.3f}, {p['end_s']:.3f}]"
            if p["cue"] == "loudness":
                ok = (
                    d.loudness is not None
                    and d.loudness.direction == "decrease"
                    and _overlaps(d.loudness.time, p)
                )
            elif p["cue"] == "pitch":
                ok = (
                    d.pitch is not None
                    and d.pitch.direction == "rise"
                    and _overlaps(d.pitch.time, p)
                )
            else:
                ok = any(s.is_long and p["text"] in s.text for s in segs)
            report.append(f"    ground truth {p['cue']} {span}: {'detected' if ok else 'MISSED'}")
            if not ok:
                misses.append(f"{cid} {p['cue']} {span}")
        kinds = {p["cue"] for p in cued}
        if "pitch" not in kinds and d.pitch is not None:
            misses.append(f"{cid}: a pitch cue without a pitch rise ({pc})")
        if cid.startswith("VU") and "duration" not in kinds and longs:
            misses.append(f"{cid}: long sub-instructions without a slowed phrase: {longs}")
    print("\n".join(["", "per-cue detection on the embedded sample:", *report]))
    assert not misses, "\n".join([*report, "missed: " + "; ".join(misses)])


def test_sample_loudness_changes_in_plain_clips_are_reported_not_hidden(analysed):
    # Honest about the method: theta_l = 0.03 is below plain speech's second-to-second
    # variation, so clips without a drop mostly have a loudness cue too.
    plain = [cid for cid, (_, _, ph) in analysed.items() if all(p["cue"] != "loudness" for p in ph)]
    with_cue = [cid for cid in plain if analysed[cid][0].loudness is not None]
    assert len(plain) == 8
    assert with_cue, "expected plain-speech loudness changes above 0.03"
