"""`dnia ingest SOURCE --to ROOT` from the command line."""

from __future__ import annotations

import os
from pathlib import Path

from click.testing import CliRunner

from dnia.cli import main
from tests.ingest.archives import clips, make_zip
from tests.ingest.conftest import NAMES


def _zip(tmp_path: Path, annotation_bytes: bytes, **extra: bytes) -> Path:
    files = {"DNIA/annotation.csv": annotation_bytes, **clips(NAMES, "DNIA/audio/", seconds=12.0)}
    return make_zip(tmp_path / "dnia.zip", {**files, **extra})


def test_ingest_lays_out_validates_and_says_how_to_use_it(tmp_path, annotation_bytes):
    src = _zip(tmp_path, annotation_bytes, **{"DNIA/README.md": b"hi"})
    before = src.read_bytes()
    root = tmp_path / "root"
    res = CliRunner().invoke(main, ["ingest", str(src), "--to", str(root), "-j", "1"])
    assert res.exit_code == 0, res.output
    lines = res.output.splitlines()
    assert f"root        {root}" in lines
    assert "annotation  from dnia.zip:DNIA/annotation.csv" in lines
    assert f"audio       3 files from the zip {src}; 1 other entries left out" in lines
    assert f"manifest    {root / 'data_manifest.csv'} (3 clips)" in lines
    assert "clips      3 (LU 2, VU 1); labels A 1, B 1, C 1, D 0, E 0" in lines
    assert "validate    OK: 0 errors, 0 warnings" in lines
    assert (
        f"use it      DNIA_DATA_DIR={root}  or  dnia.load_dataset('dnia', data_dir='{root}')"
        in lines
    )
    assert sorted(p.name for p in root.iterdir()) == [
        ".dnia-output.json",
        "annotation.csv",
        "audio",
        "data_manifest.csv",
    ]
    assert src.read_bytes() == before  # SOURCE is only read


def test_default_root_is_the_download_folder(tmp_path, annotation_bytes):
    src = _zip(tmp_path, annotation_bytes)
    res = CliRunner().invoke(main, ["ingest", str(src), "-j", "1"])
    assert res.exit_code == 0, res.output
    root = Path(os.environ["XDG_DATA_HOME"]) / "dnia" / "DNIA"
    assert (root / "annotation.csv").read_bytes() == annotation_bytes
    assert "use it      dnia.load_dataset('dnia') and every command find it here" in res.output


def test_refused_archive_is_one_line_and_exit_2(tmp_path, annotation_bytes):
    src = _zip(tmp_path, annotation_bytes, **{"../../etc/cron.d/x": b"* * * * * root id"})
    root = tmp_path / "root"
    res = CliRunner().invoke(main, ["ingest", str(src), "--to", str(root)])
    assert res.exit_code == 2
    assert res.stderr == (
        f"dnia: error: {src}: entry '../../etc/cron.d/x': '..' in the path (would write outside "
        "the root); refused, nothing was written\n"
    )
    assert not root.exists()


def test_existing_root_and_force(tmp_path, annotation_bytes):
    src = _zip(tmp_path, annotation_bytes)
    root = tmp_path / "root"
    assert (
        CliRunner().invoke(main, ["ingest", str(src), "--to", str(root), "-j", "1"]).exit_code == 0
    )
    res = CliRunner().invoke(main, ["ingest", str(src), "--to", str(root)])
    assert (
        res.exit_code == 2 and "already holds annotation.csv and audio; pass --force" in res.stderr
    )
    res = CliRunner().invoke(main, ["ingest", str(src), "--to", str(root), "--force", "-j", "1"])
    assert res.exit_code == 0 and "(annotation.csv and audio/ replaced)" in res.output


def test_strict_exit_1_on_validation_errors(tmp_path, annotation_bytes):
    src = make_zip(tmp_path / "a.zip", {"annotation.csv": annotation_bytes, **clips(NAMES[:1])})
    res = CliRunner().invoke(main, ["ingest", str(src), "--to", str(tmp_path / "r"), "--strict"])
    assert res.exit_code == 1
    assert "validate    FAILED: 2 errors" in res.output and "audio.missing 2" in res.output
    res = CliRunner().invoke(main, ["ingest", str(src), "--to", str(tmp_path / "s")])
    assert res.exit_code == 0  # without --strict the findings are printed, not fatal


def test_missing_source(tmp_path):
    res = CliRunner().invoke(
        main, ["ingest", str(tmp_path / "nope.zip"), "--to", str(tmp_path / "r")]
    )
    assert res.exit_code == 2
    assert res.stderr.startswith(f"dnia: error: {tmp_path / 'nope.zip'}: no such file or folder")


def test_help_says_what_it_reads_and_writes():
    res = CliRunner().invoke(main, ["ingest", "--help"])
    text = " ".join(res.output.split())
    for needle in (
        "writes ROOT/annotation.csv and ROOT/audio/<clip>",
        "ROOT/data_manifest.csv",
        "SOURCE is only read",
        "$DNIA_DATA_DIR",
        "--max-ratio",
    ):
        assert needle in text, needle
