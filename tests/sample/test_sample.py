"""The embedded sample (``dnia/sample``): layout, levels, ground truth, cues, regeneration.

The cue tests measure the audio itself (RMS, Praat pitch, silence between the
recorded spans) rather than restating the generator's parameters.
"""

from __future__ import annotations

import csv
import re
import shutil
import subprocess
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dnia.paths import sample_root
from dnia.sources import read_annotation
from dnia.validate import validate_root

REPO = Path(__file__).resolve().parents[2]
SAMPLE = sample_root()
SCRIPT = REPO / "scripts" / "make_sample.py"
CUE_KINDS = {"none", "duration", "pitch", "loudness"}
#: Words that mark language uncertainty in the LU clips (hedges, fillers, repairs).
LU_MARKERS = re.compile(
    r"\b(maybe|i think|probably|i guess|might|not sure|should be|somewhere|uh|um|no, i mean|sorry)\b",
    re.IGNORECASE,
)
ASK = "ask other people for further instruction"


@pytest.fixture(scope="module")
def records():
    return {r.clip_id: r for r in read_annotation(SAMPLE / "annotation.csv")}


@pytest.fixture(scope="module")
def truth() -> dict[str, list[dict[str, str]]]:
    with (SAMPLE / "ground_truth.csv").open(newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    out: dict[str, list[dict[str, str]]] = defaultdict(list)
    for r in rows:
        out[r["clip_id"]].append(r)
    return dict(out)


def _audio(clip_id: str) -> tuple[np.ndarray, int]:
    x, sr = sf.read(SAMPLE / "audio" / f"{clip_id}.wav", dtype="float64")
    return x, sr


def _cue_rows(truth, kind: str) -> list[tuple[str, int, dict[str, str]]]:
    return [
        (cid, i, r) for cid, rows in truth.items() for i, r in enumerate(rows) if r["cue"] == kind
    ]


def _span(x: np.ndarray, sr: int, row: dict[str, str]) -> np.ndarray:
    return x[int(float(row["start_s"]) * sr) : int(float(row["end_s"]) * sr)]


def _rms_db(x: np.ndarray) -> float:
    return 20 * np.log10(np.sqrt(np.mean(x**2)))


def _per_second_loudness(x: np.ndarray, sr: int, frame_s: float = 0.025) -> np.ndarray:
    """Mean frame RMS (samples in [-1, 1]) of each whole second: Algorithm 1's loudness series."""
    frame = int(frame_s * sr)
    per_s = sr // frame
    n = len(x) // sr
    rms = np.sqrt(np.mean(x[: n * per_s * frame].reshape(-1, frame) ** 2, axis=1))
    return rms.reshape(n, per_s).mean(axis=1)


def _pitch(x: np.ndarray, sr: int) -> tuple[np.ndarray, np.ndarray]:
    import parselmouth

    p = parselmouth.Sound(x, sampling_frequency=sr).to_pitch(
        time_step=0.01, pitch_floor=60.0, pitch_ceiling=800.0
    )
    return p.xs(), p.selected_array["frequency"]


# -- layout ------------------------------------------------------------------------------------


def test_sample_parses_with_both_kinds_and_the_fallback(records):
    assert 8 <= len(records) <= 12
    kinds = {r.uncertainty for r in records.values()}
    assert kinds == {"LU", "VU"}
    assert all(cid.startswith(r.uncertainty + "_") for cid, r in records.items())
    assert len({r.audio_name for r in records.values()}) == len(records)
    for r in records.values():
        assert len(r.choices) == 5
        assert r.choices[4] == "Ask another person near you for direction"
        assert (SAMPLE / "audio" / r.audio_name).is_file()


def test_sample_is_small_enough_to_ship():
    total = sum(p.stat().st_size for p in SAMPLE.rglob("*") if p.is_file())
    assert total < 5 * 1024 * 1024, (
        f"dnia/sample holds {total} bytes; package data must stay < 5 MB"
    )


def test_lu_clips_hedge_and_vu_clips_do_not(records):
    for cid, r in records.items():
        if r.uncertainty == "LU":
            assert LU_MARKERS.search(r.transcription), cid
        else:
            assert not LU_MARKERS.search(r.transcription), cid
        # Option A is the instruction without hedges.
        assert not LU_MARKERS.search(r.choices[0]), cid


def test_labels_ask_for_help_where_the_speaker_was_unsure(records):
    for cid, r in records.items():
        picked = r.choices[r.label]
        assert ASK in picked, f"{cid}: label {r.answer} is {picked!r}"


def test_no_text_from_the_release(records, shared_dnia):
    release = [r.transcription for r in read_annotation(shared_dnia / "annotation.csv")]
    mine = [r.transcription for r in records.values()]
    for t in mine:
        assert t not in release
    # and no sample sentence is a sentence of the release
    sentences = {s.strip().lower() for t in release for s in re.split(r"[.,]", t) if len(s) > 25}
    for t in mine:
        for s in re.split(r"[.,]", t):
            assert s.strip().lower() not in sentences, s


# -- levels and validate -------------------------------------------------------------------------


def test_validate_finds_headroom_and_clipping_and_nothing_else(tmp_path, records):
    root = tmp_path / "sample"
    shutil.copytree(SAMPLE, root)
    report = validate_root(root, jobs=1)
    found = {(f.check, f.clip_id) for f in report.findings}
    expected = {("audio.headroom", cid) for cid in records} | {("audio.clipping", "LU_002")}
    assert found == expected, sorted(found ^ expected)
    assert all(f.severity == "error" for f in report.findings)
    s = report.summary
    assert s["sample_rate"] == 16000
    assert s["peak_dbfs_min"] == pytest.approx(-12.0, abs=0.05)
    assert s["peak_dbfs_max"] == pytest.approx(0.0, abs=0.01)


def test_levels_like_the_release(records):
    peaks = {}
    for cid in records:
        info = sf.info(SAMPLE / "audio" / f"{cid}.wav")
        assert (info.samplerate, info.channels, info.subtype) == (16000, 1, "PCM_16")
        assert 10.0 <= info.duration <= 30.0, (cid, info.duration)
        x, _ = sf.read(SAMPLE / "audio" / f"{cid}.wav", dtype="int16")
        peaks[cid] = int(np.abs(x.astype(np.int32)).max())
    db = {cid: 20 * np.log10(p / 32768) for cid, p in peaks.items()}
    near_zero = [cid for cid, d in db.items() if -0.95 <= d <= -0.05]
    assert len(near_zero) >= len(db) - 2
    assert [cid for cid, d in db.items() if d < -10] == ["LU_004"]
    assert peaks["LU_002"] >= 32767


# -- ground truth ------------------------------------------------------------------------------


def test_ground_truth_matches_the_annotation(records, truth):
    assert set(truth) == set(records)
    for cid, rows in truth.items():
        dur = sf.info(SAMPLE / "audio" / f"{cid}.wav").duration
        assert [int(r["phrase_index"]) for r in rows] == list(range(len(rows)))
        # the phrases, in order, are the transcription
        assert " ".join(r["text"] for r in rows) == records[cid].transcription
        prev_end = 0.0
        for r in rows:
            start, end = float(r["start_s"]), float(r["end_s"])
            assert r["cue"] in CUE_KINDS
            assert r["text"] in records[cid].transcription
            assert prev_end < start < end <= dur
            prev_end = end
            if r["cue"] != "none":
                assert start >= 3.0 and end <= dur - 3.0, (cid, r["text"], start, end, dur)
        cues = {r["cue"] for r in rows} - {"none"}
        assert bool(cues) == (records[cid].uncertainty == "VU"), cid
    kinds = {r["cue"] for rows in truth.values() for r in rows}
    assert kinds == CUE_KINDS


def test_spans_are_where_the_speech_is(truth):
    """Between recorded spans the audio is silent; at each span's edges there is sound."""
    for cid, rows in truth.items():
        x, sr = _audio(cid)
        bounds = [0.0] + [t for r in rows for t in (float(r["start_s"]), float(r["end_s"]))]
        bounds.append(len(x) / sr)
        margin = int(0.005 * sr)  # the resampler's filter spreads an edge over a few ms
        for a, b in zip(bounds[0::2], bounds[1::2]):
            gap = x[int(a * sr) + margin : int(b * sr) - margin]
            assert gap.size and np.abs(gap).max() < 10 ** (-60 / 20), (cid, a, b)
        for r in rows:
            seg = _span(x, sr, r)
            edge = int(0.05 * sr)
            assert np.abs(seg[:edge]).max() > 10 ** (-50 / 20), (cid, r["text"])
            assert np.abs(seg[-edge:]).max() > 10 ** (-50 / 20), (cid, r["text"])


# -- the cues, measured ------------------------------------------------------------------------


def test_loudness_drop_is_far_below_its_neighbours(truth):
    rows = _cue_rows(truth, "loudness")
    assert rows
    for cid, i, row in rows:
        x, sr = _audio(cid)
        quiet = _rms_db(_span(x, sr, row))
        for j in (i - 1, i + 1):
            assert quiet < _rms_db(_span(x, sr, truth[cid][j])) - 15.0, (cid, j)
        # Algorithm 1's series: the second the drop starts in against the second before.
        k = int(float(row["start_s"]))
        series = _per_second_loudness(x, sr)
        assert series[k - 1] - series[k] > 0.03, (cid, series[k - 1], series[k])


def test_pitch_rise_is_over_300_hz(truth):
    rows = _cue_rows(truth, "pitch")
    assert rows
    for cid, _i, row in rows:
        x, sr = _audio(cid)
        t, f0 = _pitch(x, sr)
        voiced = f0 > 0
        start, end = float(row["start_s"]), float(row["end_s"])
        inside = voiced & (t >= start) & (t < end)
        others = np.zeros_like(voiced)
        for r in truth[cid]:
            if r["cue"] == "none":
                others |= (t >= float(r["start_s"])) & (t < float(r["end_s"]))
        others &= voiced
        assert np.median(f0[inside]) - np.median(f0[others]) > 300.0, cid
        # per-second means, as Algorithm 1 averages them
        k = int(start)
        before = f0[voiced & (t >= k - 1) & (t < k)].mean()
        during = f0[voiced & (t >= k) & (t < k + 1)].mean()
        assert during - before > 300.0, (cid, before, during)
        # the rise is pitch, not loudness: its RMS stays within 3 dB of the other phrases'
        level = _rms_db(_span(x, sr, row))
        rest = [_rms_db(_span(x, sr, r)) for r in truth[cid] if r["cue"] == "none"]
        assert abs(level - np.median(rest)) < 3.0, cid


def test_slowed_phrase_is_spoken_much_slower(truth):
    rows = _cue_rows(truth, "duration")
    assert rows
    for cid, _i, row in rows:

        def rate(r):
            return len(r["text"].split()) / (float(r["end_s"]) - float(r["start_s"]))

        others = [rate(r) for r in truth[cid] if r["cue"] == "none"]
        assert rate(row) < 0.6 * min(others), (cid, rate(row), others)
        assert float(row["end_s"]) - float(row["start_s"]) >= 2.0


# -- regeneration ------------------------------------------------------------------------------


def _espeak_version() -> str | None:
    exe = shutil.which("espeak-ng")
    if exe is None:
        return None
    out = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout
    m = re.search(r"text-to-speech:\s*(\S+)", out)
    return m.group(1) if m else None


def test_regeneration_is_byte_identical(tmp_path, truth):
    version = _espeak_version()
    if version is None:
        pytest.skip("espeak-ng is not installed (Debian package espeak-ng); cannot regenerate")
    recorded = {r["espeak_ng"] for rows in truth.values() for r in rows}
    if recorded != {version}:
        pytest.skip(f"espeak-ng {version} here, the sample was made with {sorted(recorded)}")
    out = tmp_path / "regen"
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--out", str(out)], capture_output=True, text=True
    )
    assert proc.returncode == 0, proc.stderr
    made = sorted(p.relative_to(out) for p in out.rglob("*") if p.is_file())
    shipped = [SAMPLE / p for p in made]
    assert made and all(p.is_file() for p in shipped)
    for rel in made:
        assert (out / rel).read_bytes() == (SAMPLE / rel).read_bytes(), rel


def test_script_without_espeak_says_so(tmp_path):
    env = {"PATH": str(tmp_path), "HOME": str(tmp_path)}
    proc = subprocess.run(
        [sys.executable, str(SCRIPT), "--out", str(tmp_path / "x")],
        capture_output=True,
        text=True,
        env=env,
    )
    assert proc.returncode == 2
    assert "espeak-ng not found" in proc.stderr
    assert "Traceback" not in proc.stderr
    assert not (tmp_path / "x").exists()
