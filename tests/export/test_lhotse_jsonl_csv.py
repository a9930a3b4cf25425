"""lhotse manifests, JSONL records and CSV tables, read back by their own readers."""

from __future__ import annotations

import base64
import csv
import gzip
import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dnia import load_dataset
from dnia.export import export
from tests.loader.derived import write_derived

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")


def test_lhotse_manifests_load_and_alignments_match_words(early_copy: Path, tmp_path: Path) -> None:
    lhotse = pytest.importorskip("lhotse")
    written = write_derived(early_copy)
    out = tmp_path / "lhotse"
    result = export(early_copy, "lhotse", out)
    recs = lhotse.load_manifest(out / "dnia_recordings_train.jsonl.gz").with_path_prefix(out)
    sups = lhotse.load_manifest(out / "dnia_supervisions_train.jsonl.gz")
    assert isinstance(recs, lhotse.RecordingSet) and isinstance(sups, lhotse.SupervisionSet)
    lhotse.validate_recordings_and_supervisions(recs, sups)
    assert sorted(recs.ids) == ["LU_001", "LU_003", "VU_003"]  # the 3 clips with audio
    assert any("without audio" in n for n in result.notes)
    clips = {r["clip_id"]: r for r in load_dataset(early_copy, split="train")}
    for sup in sups:
        rec = recs[sup.recording_id]
        ref, sr = sf.read(clips[sup.id]["audio"]["path"], dtype="float32")
        assert rec.sampling_rate == sr and rec.num_samples == len(ref)
        np.testing.assert_allclose(rec.load_audio()[0], ref, atol=1e-6)
        assert sup.start == 0 and sup.duration == pytest.approx(len(ref) / sr)
        assert sup.text == clips[sup.id]["transcription"]
        assert sup.speaker is None
        assert sup.custom["answer"] == clips[sup.id]["answer"]
        assert sup.custom["cue_text"] == clips[sup.id]["cue_text"]
        words = [w for w in written["words"] if w["clip_id"] == sup.id]
        timed = [w for w in words if w["start"] is not None]
        items = sup.alignment["word"]
        assert [i.symbol for i in items] == [w["word"] for w in timed]
        for item, w in zip(items, timed):
            assert item.start == pytest.approx(w["start"])
            assert item.end == pytest.approx(w["end"])
            assert item.score == pytest.approx(w["score"])
        assert sup.custom["words_without_times"] == len(words) - len(timed) > 0
    cuts = lhotse.CutSet.from_manifests(recordings=recs, supervisions=sups)
    assert len(cuts) == 3
    # Deterministic bytes: the gzip header carries no time stamp.
    again = tmp_path / "again"
    export(early_copy, "lhotse", again)
    for name in result.files:
        assert (out / name).read_bytes() == (again / name).read_bytes()
    with gzip.open(out / "dnia_recordings_train.jsonl.gz", "rt") as fh:
        assert all(json.loads(line)["sources"][0]["type"] == "file" for line in fh)


def test_a_lhotse_export_travels(early_copy: Path, tmp_path: Path, monkeypatch) -> None:
    """The recordings point at the export's own copies by relative paths: moved to another
    folder and loaded from a third one with ``with_path_prefix``, every clip decodes to
    the root's samples, and no path names the root."""
    lhotse = pytest.importorskip("lhotse")
    out = tmp_path / "made-here"
    export(early_copy, "lhotse", out)
    moved = tmp_path / "elsewhere" / "shared"
    moved.parent.mkdir()
    shutil.move(str(out), moved)
    cwd = tmp_path / "a-third-folder"
    cwd.mkdir()
    monkeypatch.chdir(cwd)
    raw = lhotse.load_manifest(moved / "dnia_recordings_train.jsonl.gz")
    assert all(r.sources[0].source == f"audio/{r.id}.wav" for r in raw)
    recs = raw.with_path_prefix(moved)
    assert sorted(recs.ids) == ["LU_001", "LU_003", "VU_003"]
    for rec in recs:
        ref, _ = sf.read(early_copy / "audio" / f"{rec.id}.wav", dtype="float32")
        np.testing.assert_allclose(rec.load_audio()[0], ref, atol=1e-6)
    with gzip.open(moved / "dnia_recordings_train.jsonl.gz", "rt") as fh:
        assert str(early_copy) not in fh.read()


@pytest.mark.parametrize("audio", ["path", "base64", "none"])
def test_jsonl_records(early_copy: Path, tmp_path: Path, audio: str) -> None:
    written = write_derived(early_copy)
    out = tmp_path / audio
    export(early_copy, "jsonl", out, audio=audio)
    lines = (out / "clips.jsonl").read_text(encoding="utf-8").splitlines()
    recs = [json.loads(line) for line in lines]
    ds = load_dataset(early_copy, split="train")
    assert [r["clip_id"] for r in recs] == ds["clip_id"]
    cue = {c["clip_id"]: c["cue_text"] for c in written["cues"]}
    for rec, row in zip(recs, ds):
        assert rec["uncertainty"] == ("LU", "VU")[row["uncertainty"]]
        for key in ("transcription", "answer", "label", "peak_dbfs", "split"):
            assert rec[key] == row[key]
        assert [rec[f"choice_{x}"] for x in "ABCDE"] == row["choices"]
        assert [rec[f"p_{x}"] for x in "ABCDE"] == row["label_distribution"]
        assert [rec[f"votes_{x}"] for x in "ABCDE"] == [None] * 5
        assert rec["cue_text"] == cue.get(rec["clip_id"])
        file = early_copy / "audio" / rec["audio_name"]
        if audio == "path":
            assert rec["audio_path"] == (str(file.resolve()) if file.is_file() else None)
        elif audio == "base64":
            if file.is_file():
                assert base64.b64decode(rec["audio_base64"]) == file.read_bytes()
                assert rec["audio_mime"] == "audio/wav"
            else:
                assert rec["audio_base64"] is None
        else:
            assert not any(
                k.startswith("audio_") and k != "audio_name" and k != "audio_sha256" for k in rec
            )


def test_csv_tables_round_trip(early_copy: Path, tmp_path: Path) -> None:
    write_derived(early_copy)
    out = tmp_path / "csv"
    result = export(early_copy, "csv", out)
    assert sorted(result.files) == sorted(
        ["clips.csv", "words.csv", "segments.csv", "frames.csv", "cues.csv", "schema.json"]
    )
    with (out / "clips.csv").open(encoding="utf-8", newline="") as fh:
        rows = list(csv.DictReader(fh))
    ds = load_dataset(early_copy, split="train")
    assert [r["clip_id"] for r in rows] == ds["clip_id"]
    for r, row in zip(rows, ds):
        assert [r[f"choice_{x}"] for x in "ABCDE"] == row["choices"]
        assert [float(r[f"p_{x}"]) for x in "ABCDE"] == row["label_distribution"]
        assert r["uncertainty"] == ("LU", "VU")[row["uncertainty"]]
        assert (r["duration_s"] and float(r["duration_s"])) == (row["duration_s"] or "")
        assert r["cue_text"] == (row["cue_text"] or "")
    with (out / "words.csv").open(encoding="utf-8", newline="") as fh:
        words = list(csv.DictReader(fh))
    ref = load_dataset(early_copy, "words", split="train").to_list()
    assert len(words) == len(ref)
    for w, ref_w in zip(words, ref):
        assert w["word"] == ref_w["word"]
        assert (float(w["start"]) if w["start"] else None) == ref_w["start"]
