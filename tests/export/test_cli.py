"""``dnia export`` on the command line: what it writes, its errors, and atomic output."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

import dnia.export.hf
from dnia.cli import main
from dnia.errors import DniaError
from dnia.export import export
from tests.loader.derived import write_derived
from tests.synth import annotation_csv, make_root, row, speech_like, write_audio

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")


def _dnia(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dnia.cli", *args], cwd=cwd, capture_output=True, text=True
    )


def _root(tmp_path: Path) -> Path:
    rows = [row("LU_001"), row("VU_001", annotation="C")]
    audio = {r["audio_name"]: speech_like(4.0, 16000, seed=i) for i, r in enumerate(rows)}
    return make_root(tmp_path / "root", rows, audio=audio, sr=16000)


def _assert_one_line_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dnia: error: "), proc.stderr
    assert "Traceback" not in proc.stderr
    for n in needles:
        assert n in lines[0]


def test_cli_writes_every_format(tmp_path: Path) -> None:
    root = _root(tmp_path)
    write_derived(root)
    for fmt, expect in (
        ("hf", "README.md"),
        ("jsonl", "clips.jsonl"),
        ("csv", "clips.csv"),
        ("lhotse", "dnia_supervisions_train.jsonl.gz"),
        ("lm-eval", "dnia_transcript.yaml"),
    ):
        out = tmp_path / f"out-{fmt}"
        # In-process (click's runner) to keep the test fast; the error tests run real processes.
        res = CliRunner().invoke(main, ["export", str(root), "--format", fmt, "--out", str(out)])
        assert res.exit_code == 0, res.output
        assert f"wrote {fmt} export to {out}" in res.stdout
        assert (out / expect).is_file()
    assert not list(tmp_path.glob(".dnia-tmp-export-*")), "no staging folder is left behind"


def test_cli_errors_are_one_line(tmp_path: Path) -> None:
    out = str(tmp_path / "out")
    proc = _dnia("export", str(tmp_path / "missing"), "--format", "hf", "--out", out, cwd=tmp_path)
    _assert_one_line_error(proc, "no such folder")
    root = _root(tmp_path)
    (root / "annotation.csv").write_bytes(annotation_csv([row("LU_001", annotation="Z")]))
    proc = _dnia("export", str(root), "--format", "hf", "--out", out, cwd=tmp_path)
    _assert_one_line_error(proc, "annotation.csv row 2")
    (root / "annotation.csv").write_bytes(annotation_csv([row("LU_001"), row("VU_001")]))
    write_derived(root)
    write_audio(root / "audio" / "LU_001.wav", speech_like(4.0, 16000, seed=7), 16000)
    for fmt in ("hf", "jsonl", "csv", "lhotse", "lm-eval"):
        proc = _dnia("export", str(root), "--format", fmt, "--out", out, cwd=tmp_path)
        _assert_one_line_error(proc, "LU_001", "precompute-cues")
    assert not Path(out).exists()
    proc = _dnia("export", str(root), "--format", "parquet", "--out", out, cwd=tmp_path)
    assert proc.returncode == 2 and "Traceback" not in proc.stderr


def test_existing_output_needs_force_and_root_is_protected(tmp_path: Path) -> None:
    root = _root(tmp_path)
    out = tmp_path / "out"
    out.mkdir()
    (out / "keep.txt").write_text("mine")
    proc = _dnia("export", str(root), "--format", "csv", "--out", str(out), cwd=tmp_path)
    _assert_one_line_error(proc, "not empty")
    # --force replaces only a folder an export wrote: this one is the user's.
    proc = _dnia("export", str(root), "--format", "csv", "--out", str(out), "--force", cwd=tmp_path)
    _assert_one_line_error(proc, "not replaced", ".dnia-output.json")
    assert sorted(p.name for p in out.iterdir()) == ["keep.txt"]
    ours = tmp_path / "ours"
    proc = _dnia("export", str(root), "--format", "csv", "--out", str(ours), cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    proc = _dnia("export", str(root), "--format", "csv", "--out", str(ours), cwd=tmp_path)
    _assert_one_line_error(proc, "--force")
    proc = _dnia(
        "export", str(root), "--format", "csv", "--out", str(ours), "--force", cwd=tmp_path
    )
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in ours.iterdir()) == [
        ".dnia-output.json",
        "clips.csv",
        "schema.json",
    ]
    for target in (root, tmp_path):
        proc = _dnia(
            "export", str(root), "--format", "csv", "--out", str(target), "--force", cwd=tmp_path
        )
        _assert_one_line_error(
            proc, "holds the DNIA root" if target != root else "is the DNIA root"
        )
    assert (root / "annotation.csv").is_file() and (root / "audio" / "LU_001.wav").is_file()


def test_an_interrupted_export_leaves_the_old_output(tmp_path: Path, monkeypatch) -> None:
    root = _root(tmp_path)
    write_derived(root)
    out = tmp_path / "out"
    export(root, "hf", out)
    before = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    calls = {"n": 0}
    real = pq.write_table

    def dying_write(*a, **k):
        calls["n"] += 1
        if calls["n"] == 3:
            raise OSError(28, "No space left on device")
        return real(*a, **k)

    monkeypatch.setattr(dnia.export.hf.pq, "write_table", dying_write)
    with pytest.raises(OSError):
        export(root, "hf", out, force=True)
    after = {p.relative_to(out): p.read_bytes() for p in out.rglob("*") if p.is_file()}
    assert after == before
    assert not list(tmp_path.glob(".dnia-tmp-export-*"))
    with pytest.raises(DniaError, match="--force"):
        export(root, "hf", out)
