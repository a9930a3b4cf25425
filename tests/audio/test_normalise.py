"""``dnia normalise`` on synthetic roots: levels, formats, edge cases, idempotence, safety."""

from __future__ import annotations

import csv
import io
import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf
from click.testing import CliRunner

from dnia.audio.facts import measure, read_native, to_dbfs
from dnia.audio.gain import true_peak
from dnia.cli import main
from dnia.manifest import build, render
from dnia.normalise import AUDIT_COLUMNS, normalise_root
from dnia.root import open_root
from dnia.validate import validate_root
from tests.audio.conftest import build_root, clipped, quiet, sha, tree_bytes
from tests.synth import annotation_csv, speech_like

TOL = 0.01


def run_cli(*args: str):
    result = CliRunner().invoke(main, ["normalise", *args], catch_exceptions=False)
    return result


def audit(folder: Path) -> dict[str, dict[str, str]]:
    text = (folder / "normalise_audit.csv").read_text(encoding="utf-8")
    reader = csv.DictReader(io.StringIO(text))
    assert tuple(reader.fieldnames) == AUDIT_COLUMNS
    return {r["clip_id"]: r for r in reader}


def headroom(root: Path) -> list[str]:
    report = validate_root(root, jobs=1)
    return [f.clip_id for f in report.findings if f.check == "audio.headroom"]


def test_out_normalises_every_format_and_keeps_the_format(mixed_root, tmp_path):
    before = tree_bytes(mixed_root)
    out = tmp_path / "new"
    result = run_cli(str(mixed_root), "--out", str(out), "--jobs", "1")
    assert result.exit_code == 0, result.output
    assert tree_bytes(mixed_root) == before  # ROOT only read
    for name in ("LU_001.wav", "LU_002.wav", "VU_001.wav", "VU_002.flac", "VU_003.wav"):
        src, dst = measure(mixed_root / "audio" / name), measure(out / "audio" / name)
        assert abs(dst.peak_dbfs - -2.0) <= TOL, name
        same = ("format", "subtype", "sample_rate", "channels", "frames")
        assert [getattr(dst, k) for k in same] == [getattr(src, k) for k in same], name
    assert measure(out / "audio" / "VU_001.wav").subtype == "FLOAT"
    assert measure(out / "audio" / "VU_002.flac").format == "FLAC"
    assert measure(out / "audio" / "VU_003.wav").subtype == "PCM_24"
    # Already at the target: copied byte for byte.
    assert sha(out / "audio" / "LU_003.wav") == sha(mixed_root / "audio" / "LU_003.wav")
    assert headroom(out) == []
    rows = audit(out)
    assert rows["LU_001"]["action"] == "normalised"
    assert float(rows["LU_001"]["peak_before_dbfs"]) == pytest.approx(-12.0, abs=0.01)
    assert float(rows["LU_001"]["gain_db"]) == pytest.approx(10.0, abs=0.01)
    assert float(rows["LU_001"]["peak_after_dbfs"]) == pytest.approx(-2.0, abs=TOL)
    assert rows["LU_003"]["action"] == "unchanged" and rows["LU_003"]["gain_db"] == "0.000"
    assert rows["LU_004"]["action"] == "missing"
    assert int(rows["LU_002"]["clipped_samples_before"]) > 0
    assert int(rows["LU_001"]["clipped_samples_before"]) == 0
    assert "clipping in the source cannot be undone" in result.output
    assert "audio.missing" in result.output


def test_out_writes_a_complete_root(mixed_root, tmp_path):
    # An annotation with CRLF line ends and a BOM must be copied as the same bytes.
    rows = list(csv.DictReader(io.StringIO((mixed_root / "annotation.csv").read_text())))
    (mixed_root / "annotation.csv").write_bytes(annotation_csv(rows, crlf=True, bom=True))
    out = tmp_path / "new"
    normalise_root(mixed_root, out=out, jobs=1)
    assert (out / "annotation.csv").read_bytes() == (mixed_root / "annotation.csv").read_bytes()
    r = open_root(out)
    assert (out / "data_manifest.csv").read_text() == render(build(r, r.records()))
    assert sorted(p.name for p in (out / "audio").iterdir()) == sorted(
        p.name for p in (mixed_root / "audio").iterdir()
    )
    report = validate_root(out, jobs=1)
    assert not [f for f in report.findings if f.check.startswith("manifest.")]


def test_second_run_changes_no_byte_and_reports_zero_gain(mixed_root, tmp_path):
    first, second = tmp_path / "first", tmp_path / "second"
    normalise_root(mixed_root, out=first, jobs=1)
    run = normalise_root(first, out=second, jobs=1)
    assert tree_bytes(second / "audio") == tree_bytes(first / "audio")
    for cid, r in audit(second).items():
        if r["action"] != "missing":
            assert r["action"] == "unchanged" and r["gain_db"] == "0.000", cid
            assert r["sha256_before"] == r["sha256_after"]
    assert run.counts["normalised"] == 0
    # A third run into the same output (a resume with nothing left) writes no file.
    again = normalise_root(first, out=second, jobs=1)
    assert sum(r.written for r in again.results) == 0


def test_parallel_jobs_give_the_same_bytes(mixed_root, tmp_path):
    normalise_root(mixed_root, out=tmp_path / "one", jobs=1)
    normalise_root(mixed_root, out=tmp_path / "two", jobs=2)
    assert tree_bytes(tmp_path / "one") == tree_bytes(tmp_path / "two")


def test_silent_unreadable_and_damaged_clips_are_errors_and_the_rest_go_on(tmp_path):
    good = quiet(seed=7)
    buf = io.BytesIO()
    sf.write(buf, quiet(seed=8), 16000, subtype="PCM_16", format="WAV")
    truncated = buf.getvalue()[: len(buf.getvalue()) // 2]
    root = build_root(
        tmp_path / "root",
        {
            "LU_001.wav": (good, 16000, "PCM_16"),
            "LU_002.wav": (np.zeros(16000), 16000, "PCM_16"),
            "LU_003.wav": (speech_like(1.0, 16000, peak_dbfs=-70.0), 16000, "FLOAT"),
            "VU_001.wav": b"RIFF\x00\x00\x00\x00WAVEnot really audio",
            "VU_004.wav": b"not audio at all",
            "VU_002.wav": truncated,
            "VU_003.wav": (quiet(seed=9), 16000, "ULAW"),
        },
    )
    before = tree_bytes(root)
    out = tmp_path / "new"
    json_path = tmp_path / "report.json"
    result = run_cli(str(root), "--out", str(out), "--jobs", "1", "--json", str(json_path))
    assert result.exit_code == 1, result.output
    report = json.loads(json_path.read_text())
    by_clip = {f["clip_id"]: f["check"] for f in report["findings"] if f["severity"] == "error"}
    assert by_clip == {
        "LU_002": "audio.silent",
        "LU_003": "audio.silent",
        "VU_001": "audio.unreadable",
        "VU_004": "audio.unreadable",
        "VU_002": "audio.truncated",
        "VU_003": "audio.subtype",
    }
    assert abs(measure(out / "audio" / "LU_001.wav").peak_dbfs - -2.0) <= TOL
    for name in (
        "LU_002.wav",
        "LU_003.wav",
        "VU_001.wav",
        "VU_002.wav",
        "VU_003.wav",
        "VU_004.wav",
    ):
        assert (out / "audio" / name).read_bytes() == before[f"audio/{name}"], name
    assert {r["action"] for cid, r in audit(out).items() if cid != "LU_001"} == {"skipped"}
    assert tree_bytes(root) == before


def test_clipped_source_is_a_warning_and_fails_under_strict(tmp_path):
    root = build_root(tmp_path / "root", {"LU_001.wav": (clipped(), 16000, "PCM_16")})
    ok = run_cli(str(root), "--out", str(tmp_path / "a"), "--jobs", "1")
    assert ok.exit_code == 0, ok.output
    assert "audio.clipping" in ok.output
    strict = run_cli(str(root), "--out", str(tmp_path / "b"), "--jobs", "1", "--strict")
    assert strict.exit_code == 1
    assert abs(measure(tmp_path / "b" / "audio" / "LU_001.wav").peak_dbfs - -2.0) <= TOL


def test_dry_run_writes_nothing_and_prints_the_plan(mixed_root, tmp_path):
    before = tree_bytes(mixed_root)
    out = tmp_path / "new"
    result = run_cli(str(mixed_root), "--out", str(out), "--dry-run", "--jobs", "1")
    assert result.exit_code == 0, result.output
    assert not out.exists()
    assert "LU_001" in result.output and "+10.00" in result.output
    assert "-12.00" in result.output
    result = run_cli(str(mixed_root), "--in-place", "--dry-run", "--jobs", "1")
    assert result.exit_code == 0, result.output
    assert tree_bytes(mixed_root) == before
    assert not (mixed_root / ".originals").exists()


def test_in_place_keeps_originals_and_a_second_run_changes_nothing(mixed_root):
    before = tree_bytes(mixed_root / "audio")
    result = run_cli(str(mixed_root), "--in-place", "--jobs", "1")
    assert result.exit_code == 0, result.output
    kept = tree_bytes(mixed_root / ".originals" / "audio")
    # Originals of every changed clip kept byte for byte; the unchanged one needs none.
    assert kept == {k: v for k, v in before.items() if k != "LU_003.wav"}
    assert headroom(mixed_root) == []
    assert not [f for f in validate_root(mixed_root, jobs=1).findings if "manifest" in f.check]
    after = tree_bytes(mixed_root)
    first = audit(mixed_root)
    again = run_cli(str(mixed_root), "--in-place", "--jobs", "1")
    assert again.exit_code == 0, again.output
    assert "0 normalised" in again.output
    # A second run changes no byte: audio, backups, manifest and the audit, which
    # still says how each file came to be (the first run's gains).
    assert tree_bytes(mixed_root) == after
    assert audit(mixed_root) == first
    assert first["LU_001"]["action"] == "normalised"
    assert abs(float(first["LU_001"]["gain_db"]) - 10.0) < 0.01


def test_in_place_keeps_an_earlier_manifest(mixed_root):
    assert CliRunner().invoke(main, ["manifest", str(mixed_root)]).exit_code == 0
    old = (mixed_root / "data_manifest.csv").read_bytes()
    normalise_root(mixed_root, in_place=True, jobs=1)
    assert (mixed_root / ".originals" / "data_manifest.csv").read_bytes() == old
    assert (mixed_root / "data_manifest.csv").read_bytes() != old


def test_in_place_no_backup(mixed_root):
    result = run_cli(str(mixed_root), "--in-place", "--no-backup", "--jobs", "1")
    assert result.exit_code == 0, result.output
    assert not (mixed_root / ".originals").exists()
    assert headroom(mixed_root) == []


def test_in_place_resume_takes_the_gain_from_the_backup(tmp_path):
    x = quiet(seed=3)
    root = build_root(tmp_path / "root", {"LU_001.wav": (x, 16000, "PCM_16")})
    ref = build_root(tmp_path / "ref", {"LU_001.wav": (x, 16000, "PCM_16")})
    normalise_root(ref, in_place=True, jobs=1)
    # A run killed after writing the backup, before replacing the file:
    original = (root / "audio" / "LU_001.wav").read_bytes()
    (root / ".originals" / "audio").mkdir(parents=True)
    (root / ".originals" / "audio" / "LU_001.wav").write_bytes(original)
    (root / "audio" / ".dnia-tmp-LU_001.wav.half").write_bytes(original[:100])
    normalise_root(root, in_place=True, jobs=1)
    assert tree_bytes(root / "audio") == tree_bytes(ref / "audio")
    assert tree_bytes(root / ".originals") == tree_bytes(ref / ".originals")


def test_in_place_refuses_a_file_changed_since_its_backup(tmp_path):
    root = build_root(tmp_path / "root", {"LU_001.wav": (quiet(seed=3), 16000, "PCM_16")})
    normalise_root(root, in_place=True, jobs=1)
    sf.write(str(root / "audio" / "LU_001.wav"), quiet(seed=4, peak_dbfs=-9.0), 16000)
    changed = (root / "audio" / "LU_001.wav").read_bytes()
    run = normalise_root(root, in_place=True, jobs=1)
    assert [f.check for f in run.report.errors] == ["normalise.backup"]
    assert (root / "audio" / "LU_001.wav").read_bytes() == changed


def test_true_peak_mode(tmp_path):
    sr = 16000
    t = np.arange(sr) / sr
    fade = np.minimum(1.0, np.minimum(t, t[::-1]) / 0.05)
    x = 0.3 * fade * np.sin(2 * np.pi * (sr / 4) * t + np.pi / 4)
    root = build_root(tmp_path / "root", {"LU_001.wav": (x, sr, "PCM_16")})
    out = tmp_path / "new"
    result = run_cli(str(root), "--out", str(out), "--true-peak", "--jobs", "1")
    assert result.exit_code == 0, result.output
    samples, _, subtype = read_native(out / "audio" / "LU_001.wav")
    assert abs(to_dbfs(true_peak(samples, subtype)) - -2.0) <= TOL
    # Every sample sits 3 dB below the true peak here.
    assert measure(out / "audio" / "LU_001.wav").peak_dbfs == pytest.approx(-5.0, abs=0.05)
    assert audit(out)["LU_001"]["peak"] == "true"
    again = normalise_root(out, out=tmp_path / "again", true_peak=True, jobs=1)
    assert again.counts["unchanged"] == 1


def test_other_target(mixed_root, tmp_path):
    out = tmp_path / "new"
    result = run_cli(str(mixed_root), "--out", str(out), "--target-db", "-6", "--jobs", "1")
    assert result.exit_code == 0, result.output
    for p in (out / "audio").iterdir():
        assert abs(measure(p).peak_dbfs - -6.0) <= TOL, p.name


def test_extra_audio_files_are_reported_not_copied(mixed_root, tmp_path):
    shutil.copy(mixed_root / "audio" / "LU_001.wav", mixed_root / "audio" / "stray.wav")
    out = tmp_path / "new"
    run = normalise_root(mixed_root, out=out, jobs=1)
    assert [f.file for f in run.report.warnings if f.check == "audio.extra"] == ["audio/stray.wav"]
    assert not (out / "audio" / "stray.wav").exists()


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--in-place", "--out", "OUT"], "not both"),
        ([], "--in-place"),
        (["--out", "ROOT"], "is the DNIA root"),
        (["--out", "ROOT/audio"], "is /"),
        (["--out", "ROOT/audio/sub"], "lies inside"),
        (["--out", "OUT", "--target-db", "0"], "dBFS"),
        (["--out", "OUT", "--target-db", "nan"], "--target-db nan: expected a finite number"),
        (["--out", "FOREIGN"], "not empty"),
    ],
)
def test_usage_errors_exit_2_and_write_nothing(mixed_root, tmp_path, args, message):
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("mine")
    subst = {"ROOT": str(mixed_root), "OUT": str(tmp_path / "out"), "FOREIGN": str(foreign)}
    args = [
        a.replace("ROOT", subst["ROOT"]) if a.startswith("ROOT") else subst.get(a, a) for a in args
    ]
    before = tree_bytes(mixed_root)
    result = CliRunner().invoke(main, ["normalise", str(mixed_root), *args])
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert "Traceback" not in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert tree_bytes(mixed_root) == before
    assert not (tmp_path / "out").exists()
    assert [p.name for p in foreign.iterdir()] == ["notes.txt"]


def test_missing_root_is_a_one_line_error(tmp_path):
    result = CliRunner().invoke(main, ["normalise", str(tmp_path / "nope"), "--out", "x"])
    assert result.exit_code == 2
    assert "no such folder" in result.output


def test_help_says_how_rounding_is_done():
    out = subprocess.run(
        [sys.executable, "-m", "dnia.cli", "normalise", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    for words in ("ties to", "even", "--in-place", ".originals", "normalise_audit.csv"):
        assert words in " ".join(out.split()), words


def test_a_clip_that_cannot_be_written_is_an_error_and_the_rest_go_on(mixed_root, tmp_path):
    out = tmp_path / "new"
    normalise_root(mixed_root, out=out, jobs=1, dry_run=False)
    (out / "audio" / "LU_001.wav").unlink()
    (out / "audio" / "LU_001.wav").mkdir()  # something in the way
    (out / "audio" / "VU_001.wav").unlink()
    result = run_cli(str(mixed_root), "--out", str(out), "--jobs", "1")
    assert result.exit_code == 1, result.output
    assert "normalise.write" in result.output and "Traceback" not in result.output
    assert abs(measure(out / "audio" / "VU_001.wav").peak_dbfs - -2.0) <= TOL
    assert audit(out)["LU_001"]["action"] == "skipped"


def test_an_unwritable_root_file_is_a_one_line_error(mixed_root, tmp_path):
    out = tmp_path / "new"
    normalise_root(mixed_root, out=out, jobs=1)
    (out / "data_manifest.csv").unlink()
    (out / "data_manifest.csv").mkdir()
    result = CliRunner().invoke(main, ["normalise", str(mixed_root), "--out", str(out), "-j", "1"])
    assert result.exit_code == 2, result.output
    assert "cannot write" in result.output and "data_manifest.csv" in result.output


def test_float_beyond_full_scale_is_not_clipping_but_flat_tops_are(tmp_path):
    over = speech_like(1.0, 16000, peak_dbfs=3.0, seed=2)  # above 1.0, nothing lost
    flat = np.clip(speech_like(1.0, 16000, peak_dbfs=3.0, seed=3), -1.0, 1.0)  # flat tops
    root = build_root(
        tmp_path / "root",
        {"VU_001.wav": (over, 16000, "FLOAT"), "VU_002.wav": (flat, 16000, "FLOAT")},
    )
    out = tmp_path / "new"
    run = normalise_root(root, out=out, jobs=1)
    assert [f.clip_id for f in run.report.warnings if f.check == "audio.clipping"] == ["VU_002"]
    rows = audit(out)
    assert rows["VU_001"]["clipped_samples_before"] == "0"
    assert int(rows["VU_002"]["clipped_samples_before"]) > 10
    for name in ("VU_001.wav", "VU_002.wav"):
        assert abs(measure(out / "audio" / name).peak_dbfs - -2.0) <= TOL
    # The float clip over full scale comes back exactly, scaled.
    x, _, _ = read_native(root / "audio" / "VU_001.wav")
    y, _, _ = read_native(out / "audio" / "VU_001.wav")
    gain = 10 ** (-2.0 / 20) / np.abs(x).max()
    assert np.allclose(y, x * gain, rtol=1e-6, atol=1e-8)
