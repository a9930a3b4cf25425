"""Annotations and clips that must not pass quietly, through the real CLI.

Each case is a writable copy of the embedded sample root (``dnia/sample``:
ten synthetic clips) with one defect:

* a clip id used by two rows: ``dnia validate`` reports it (exit 1); every
  other command reading the annotation refuses it with exit 2, naming the id
  and both rows, and writes nothing;
* a header and no rows: ``validate`` exit 1, the others exit 2 ("no clips");
* ``validate --manifest`` naming no file: exit 2 before any work;
* an MP3 named ``.wav``: ``validate`` says the container does not match;
* a field over 128 KiB: reported for its row, and every later row is still
  checked.

The clip-reading defects of ``precompute-cues`` (empty, truncated, silent
clips) are in ``tests/cues/test_hostile_clips.py``.
"""

from __future__ import annotations

import csv
import io
import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import soundfile as sf
from click.testing import CliRunner

from dnia.cli import main
from tests.synth import REPO

SAMPLE = REPO / "dnia" / "sample"


@pytest.fixture
def sample_copy(tmp_path: Path) -> Path:
    """A writable copy of the embedded sample root."""
    if not (SAMPLE / "annotation.csv").is_file():
        pytest.skip(f"the embedded sample is not at {SAMPLE}")
    dst = tmp_path / "root"
    shutil.copytree(SAMPLE, dst)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst


def _rows(root: Path) -> list[list[str]]:
    with (root / "annotation.csv").open(newline="", encoding="utf-8") as fh:
        return list(csv.reader(fh))


def _write_rows(root: Path, rows: list[list[str]]) -> None:
    buf = io.StringIO()
    csv.writer(buf, lineterminator="\n").writerows(rows)
    (root / "annotation.csv").write_text(buf.getvalue(), encoding="utf-8")


def _invoke(*args: str | Path) -> tuple[int, str]:
    result = CliRunner().invoke(main, [str(a) for a in args])
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output
    return result.exit_code, result.output


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


# --------------------------------------------------------------------- duplicate ids


@pytest.fixture
def duplicated(sample_copy: Path) -> Path:
    """The sample with row 2's clip (LU_001) repeated as the last row (row 12)."""
    rows = _rows(sample_copy)
    assert rows[1][0] == "LU_001.wav" and len(rows) == 11
    _write_rows(sample_copy, [*rows, list(rows[1])])
    return sample_copy


def _assert_refused(code: int, out: str) -> None:
    assert code == 2, out
    line = next(ln for ln in out.splitlines() if ln.startswith("dnia: error:"))
    assert "LU_001" in line and "row 12" in line and "row 2" in line, line


def test_validate_reports_duplicate_ids(duplicated: Path) -> None:
    code, out = _invoke("validate", duplicated, "--jobs", "1")
    assert code == 1, out
    assert "annotation.duplicate_id" in out and "already used in row 2" in out


@pytest.mark.parametrize(
    "command",
    [
        pytest.param(["manifest", "{root}", "-j", "1"], id="manifest"),
        pytest.param(["manifest", "{root}", "--out", "{tmp}/m.csv", "-j", "1"], id="manifest-out"),
        pytest.param(
            ["export", "{root}", "--format", "jsonl", "--out", "{tmp}/out", "-j", "1"], id="jsonl"
        ),
        pytest.param(
            ["export", "{root}", "--format", "csv", "--out", "{tmp}/out", "-j", "1"], id="csv"
        ),
        pytest.param(
            ["eval", "{root}", "--model", "baseline:always-A", "--out", "{tmp}/out"], id="eval"
        ),
        pytest.param(["normalise", "{root}", "--out", "{tmp}/out", "-j", "1"], id="normalise"),
        pytest.param(
            ["precompute-cues", "{root}", "--aligner", "faster-whisper", "-j", "1"], id="cues"
        ),
        pytest.param(["plot", "{root}", "VU_001", "-o", "{tmp}/p.png"], id="plot"),
        pytest.param(["split", "{root}"], id="split"),
    ],
)
def test_every_other_command_refuses_duplicate_ids(
    duplicated: Path, tmp_path: Path, command: list[str]
) -> None:
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    before = _snapshot(duplicated)
    args = [a.format(root=duplicated, tmp=scratch) for a in command]
    code, out = _invoke(*args)
    _assert_refused(code, out)
    assert _snapshot(duplicated) == before, "the root changed"
    assert list(scratch.iterdir()) == [], "something was written"


def test_loader_refuses_duplicate_ids(duplicated: Path) -> None:
    from dnia import load_dataset
    from dnia.errors import DniaError

    with pytest.raises(DniaError, match=r"LU_001 already used in row 2") as info:
        load_dataset(str(duplicated), "clips")
    assert "row 12" in str(info.value)


# --------------------------------------------------------------------- no clips


@pytest.fixture
def header_only(sample_copy: Path) -> Path:
    _write_rows(sample_copy, _rows(sample_copy)[:1])
    return sample_copy


def test_validate_fails_a_header_only_annotation(header_only: Path) -> None:
    code, out = _invoke("validate", header_only, "--jobs", "1", "--json", header_only / "r.json")
    assert code == 1, out
    assert "FAILED: 1 errors" in out
    report = json.loads((header_only / "r.json").read_text(encoding="utf-8"))
    checks = [(f["severity"], f["check"]) for f in report["findings"]]
    assert ("error", "annotation.empty") in checks, checks
    assert "no clips" in next(f["message"] for f in report["findings"])


@pytest.mark.parametrize(
    "command",
    [
        ["manifest", "{root}"],
        ["split", "{root}"],
        ["eval", "{root}", "--model", "baseline:always-A", "--out", "{tmp}/out"],
        ["export", "{root}", "--format", "jsonl", "--out", "{tmp}/out"],
    ],
    ids=["manifest", "split", "eval", "jsonl"],
)
def test_other_commands_refuse_a_header_only_annotation(
    header_only: Path, tmp_path: Path, command: list[str]
) -> None:
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    code, out = _invoke(*[a.format(root=header_only, tmp=scratch) for a in command])
    assert code == 2, out
    assert "no clips" in out and "annotation.csv" in out, out
    assert list(scratch.iterdir()) == []
    assert not (header_only / "data_manifest.csv").exists()


# --------------------------------------------------------------------- --manifest


def test_validate_missing_manifest_is_a_usage_error(sample_copy: Path, tmp_path: Path) -> None:
    missing = tmp_path / "nonexistent.csv"
    code, out = _invoke("validate", sample_copy, "--manifest", missing, "--jobs", "1")
    assert code == 2, out
    assert out.strip().splitlines() == [
        f"dnia: error: --manifest {missing}: no such file; expected a data_manifest.csv"
    ]


def test_validate_unreadable_manifest_is_a_usage_error(sample_copy: Path, tmp_path: Path) -> None:
    folder = tmp_path / "a_folder.csv"
    folder.mkdir()
    code, out = _invoke("validate", sample_copy, "--manifest", folder, "--jobs", "1")
    assert code == 2, out
    assert len(out.strip().splitlines()) == 1 and str(folder) in out, out


def test_validate_manifest_without_read_permission_is_a_usage_error(
    sample_copy: Path, tmp_path: Path
) -> None:
    """A real process without the permission to read the file (as root: setpriv)."""
    locked = tmp_path / "locked.csv"
    locked.write_text("clip_id,audio_name\n", encoding="utf-8")
    locked.chmod(0)
    cmd = [
        sys.executable,
        "-m",
        "dnia.cli",
        "validate",
        str(sample_copy),
        "--manifest",
        str(locked),
    ]
    if os.geteuid() == 0:
        if shutil.which("setpriv") is None:
            pytest.skip("running as root and setpriv is not installed to drop DAC override")
        cmd = ["setpriv", "--bounding-set=-dac_override,-dac_read_search", "--", *cmd]
    res = subprocess.run([*cmd, "-j", "1"], capture_output=True, text=True, timeout=120)
    if res.returncode != 2 and "Operation not permitted" in res.stderr:
        pytest.skip(f"setpriv cannot drop capabilities here: {res.stderr.strip()}")
    assert res.returncode == 2, res.stdout + res.stderr
    assert res.stdout == ""
    assert res.stderr.splitlines() == [
        f"dnia: error: --manifest {locked}: cannot read (Permission denied)"
    ], res.stderr


# --------------------------------------------------------------------- MP3 named .wav


def test_validate_flags_an_mp3_named_wav(sample_copy: Path) -> None:
    if "MP3" not in sf.available_formats():
        pytest.skip(f"libsndfile {sf.__libsndfile_version__} cannot write MP3 (needs >= 1.1)")
    target = sample_copy / "audio" / "LU_003.wav"
    x, sr = sf.read(target, dtype="float32")
    buf = io.BytesIO()
    sf.write(buf, x, sr, format="MP3")
    data = buf.getvalue()
    assert data[:4] != b"RIFF"
    target.write_bytes(data)
    code, out = _invoke("validate", sample_copy, "--jobs", "1", "--json", sample_copy / "r.json")
    assert code == 1, out
    findings = json.loads((sample_copy / "r.json").read_text(encoding="utf-8"))["findings"]
    hits = [f for f in findings if f["check"] == "audio.container"]
    assert [(f["clip_id"], f["file"]) for f in hits] == [("LU_003", "audio/LU_003.wav")], findings
    assert "MP3" in hits[0]["message"] and ".wav" in hits[0]["message"]


def test_validate_flags_undecodable_mpeg_bytes_named_wav(sample_copy: Path) -> None:
    """An MPEG frame header libsndfile cannot decode is still named for what it is."""
    # MPEG-1 Layer III, 128 kbit/s, 44.1 kHz, mono: one frame header and no audio.
    (sample_copy / "audio" / "LU_003.wav").write_bytes(b"\xff\xfb\x90\xc0" + bytes(20))
    code, out = _invoke("validate", sample_copy, "--jobs", "1", "--json", sample_copy / "r.json")
    assert code == 1, out
    findings = json.loads((sample_copy / "r.json").read_text(encoding="utf-8"))["findings"]
    checks = {f["check"] for f in findings if f["clip_id"] == "LU_003"}
    assert "audio.container" in checks, findings


# --------------------------------------------------------------------- long fields


def test_a_200_kib_field_does_not_stop_the_parsing(sample_copy: Path) -> None:
    rows = _rows(sample_copy)
    header = [h.strip().lower() for h in rows[0]]
    rows[1][header.index("transcription")] = "walk " * (200 * 1024 // 5)
    rows[4][header.index("annotation")] = "Z"  # row 5
    _write_rows(sample_copy, rows)
    code, out = _invoke("validate", sample_copy, "--jobs", "1", "--json", sample_copy / "r.json")
    assert code == 1, out
    findings = json.loads((sample_copy / "r.json").read_text(encoding="utf-8"))["findings"]
    got = {(f["check"], f["row"]) for f in findings if f["file"] == "annotation.csv"}
    assert ("annotation.field_size", 2) in got, findings
    assert ("annotation.label", 5) in got, findings
    assert not any(f["check"] == "annotation.row" for f in findings), findings
    # Row 2 is the only clip the annotation's problems leave out besides row 5.
    assert json.loads((sample_copy / "r.json").read_text())["summary"]["clips"] == 8
    code, out = _invoke("split", sample_copy)
    assert code == 2 and "row 2" in out and "transcription" in out, out


def test_field_limit_is_restored() -> None:
    from dnia.sources import parse_annotation_text

    before = csv.field_size_limit()
    parse_annotation_text("audio_name,type,transcription,choices,annotation\n" + "x" * 300000)
    assert csv.field_size_limit() == before


# --------------------------------------------------------------------- decoding a clip


def test_decoding_an_empty_or_foreign_clip_names_the_file(tmp_path: Path) -> None:
    from dnia.audio.decode import decode_audio_value
    from dnia.errors import AudioError

    empty = tmp_path / "LU_001.wav"
    empty.write_bytes(b"")
    with pytest.raises(AudioError) as info:
        decode_audio_value({"bytes": None, "path": str(empty)})
    assert str(info.value) == f"{empty}: the audio file is empty (0 bytes)"
    junk = tmp_path / "LU_002.wav"
    junk.write_bytes(b"not audio at all, just text")
    with pytest.raises(AudioError, match=r"LU_002\.wav: cannot decode audio") as info:
        decode_audio_value({"bytes": None, "path": str(junk)})
    assert "BytesIO" not in str(info.value) and "object at 0x" not in str(info.value)
