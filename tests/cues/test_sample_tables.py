"""The embedded sample's shipped cue tables (dnia/sample/derived) and ``dnia plot``."""

from __future__ import annotations

import csv
import shutil

import numpy as np
import pytest
import soundfile as sf
from click.testing import CliRunner

from dnia.cli import main
from dnia.cues import measure, render_clip_block
from dnia.cues.clip import series_rows
from dnia.fsutil import sha256_file
from dnia.sources import read_annotation
from dnia.store import check_fresh, read_table

TABLES = ("words", "frames", "segments", "cues")


@pytest.fixture(scope="module")
def shipped(sample_root):
    derived = sample_root / "derived"
    if not all((derived / f"{n}.parquet").is_file() for n in TABLES):
        pytest.fail(f"{derived} lacks the shipped tables: run scripts/make_sample_derived.py")
    return {n: read_table(derived / f"{n}.parquet", n) for n in TABLES}


def test_shipped_tables_are_fresh_and_consistent(sample_root, shipped):
    records = read_annotation(sample_root / "annotation.csv")
    current = {r.clip_id: sha256_file(sample_root / "audio" / r.audio_name) for r in records}
    for name in TABLES:
        # Regenerate with scripts/make_sample_derived.py when the sample's audio changes.
        check_fresh(sample_root / "derived" / f"{name}.parquet", current)
        assert shipped[name][1]["audio_sha256"] == current
    words = shipped["words"][0].to_pylist()
    segments = shipped["segments"][0].to_pylist()
    for rec in records:
        assert [
            w["word"] for w in words if w["clip_id"] == rec.clip_id
        ] == rec.transcription.split()
    for cue in shipped["cues"][0].to_pylist():
        segs = [s for s in segments if s["clip_id"] == cue["clip_id"]]
        assert cue["cue_text"] == render_clip_block(cue, segs)


def test_shipped_frames_are_what_the_audio_gives(sample_root, shipped):
    frames = shipped["frames"][0].to_pylist()
    for cid in ("LU_001", "VU_002"):
        x, sr = sf.read(sample_root / "audio" / f"{cid}.wav", dtype="float32")
        fresh = series_rows(cid, measure(x, sr))
        stored = [f for f in frames if f["clip_id"] == cid]
        assert [f["t"] for f in fresh] == [f["t"] for f in stored]
        assert np.allclose([f["loudness"] for f in fresh], [f["loudness"] for f in stored])
        assert [f["pitch_hz"] is None for f in fresh] == [f["pitch_hz"] is None for f in stored]


def test_shipped_cues_hold_the_ground_truth(sample_root, shipped):
    cues = {c["clip_id"]: c for c in shipped["cues"][0].to_pylist()}
    segments = shipped["segments"][0].to_pylist()
    with (sample_root / "ground_truth.csv").open(newline="", encoding="utf-8") as fh:
        cued = [r for r in csv.DictReader(fh) if r["cue"] != "none"]
    assert {r["cue"] for r in cued} == {"loudness", "pitch", "duration"}
    for r in cued:
        start, end, c = float(r["start_s"]), float(r["end_s"]), cues[r["clip_id"]]
        if r["cue"] == "duration":
            longs = [s["text"] for s in segments if s["clip_id"] == r["clip_id"] and s["is_long"]]
            assert r["text"] in longs, (r["clip_id"], longs)
        else:
            kind = r["cue"]
            want = "decrease" if kind == "loudness" else "rise"
            t = c[f"{kind}_time"]
            assert t is not None and c[f"{kind}_direction"] == want, (r["clip_id"], c)
            assert t - 1.0 < end and t > start, (r["clip_id"], t, start, end)


def _plot(*args):
    return CliRunner().invoke(main, ["plot", *map(str, args)], catch_exceptions=False)


def test_plot_writes_a_png(sample_root, tmp_path):
    root = tmp_path / "sample"
    shutil.copytree(sample_root, root)
    out = tmp_path / "VU_004.png"
    res = _plot(root, "VU_004", "-o", out)
    assert res.exit_code == 0, res.output
    assert f"wrote {out}" in res.stdout
    data = out.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 50_000
    import matplotlib.image

    img = matplotlib.image.imread(str(out))
    assert img.shape[0] > 1000 and img.shape[1] > 1200
    # Without the audio the tables still plot (no waveform).
    (root / "audio" / "VU_004.wav").unlink()
    assert _plot(root, "VU_004", "-o", tmp_path / "no-audio.png").exit_code == 0


def test_plot_errors(sample_root, tmp_path):
    root = tmp_path / "sample"
    shutil.copytree(sample_root, root)
    res = _plot(root, "VU_999", "-o", tmp_path / "x.png")
    assert res.exit_code == 2 and "VU_999: not in" in res.stderr
    assert not (tmp_path / "x.png").exists()
    x, sr = sf.read(root / "audio" / "VU_001.wav", dtype="float32")
    sf.write(root / "audio" / "VU_001.wav", x * 0.5, sr, subtype="PCM_16")
    res = _plot(root, "VU_001", "-o", tmp_path / "x.png")
    assert res.exit_code == 2 and "computed from other audio" in res.stderr
    shutil.rmtree(root / "derived")
    res = _plot(root, "VU_002", "-o", tmp_path / "x.png")
    assert res.exit_code == 2 and "dnia precompute-cues" in res.stderr
    assert "Traceback" not in res.output
