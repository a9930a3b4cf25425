"""``dnia validate``: a generated bad-input corpus, the real releases, the JSON report.

Every corpus case builds a small root that is clean except for one defect and
checks that the defect is found with its specific check name and message, that
the exit code is right, and that no traceback is printed.
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from dnia import manifest
from dnia.cli import main
from dnia.root import open_root
from dnia.validate import validate_root
from tests.synth import (
    annotation_csv,
    choices_text,
    make_root,
    row,
    speech_like,
    write_audio,
)

SR = 48000


def clean_rows() -> list[dict[str, str]]:
    return [
        row("LU_001", annotation="B"),
        row("LU_002", annotation="C"),
        row("VU_001", transcription="Go straight and turn left at the library.", annotation="D"),
    ]


def clean_root(base: Path) -> Path:
    return make_root(base / "root", clean_rows())


def run_cli(*args: str) -> tuple[int, str]:
    result = CliRunner().invoke(main, list(args))
    assert result.exception is None or isinstance(result.exception, SystemExit), result.output
    assert "Traceback" not in result.output
    return result.exit_code, result.output


def test_clean_root_passes(tmp_path: Path) -> None:
    root = clean_root(tmp_path)
    code, out = run_cli("validate", str(root), "--jobs", "1")
    assert code == 0, out
    assert "OK: 0 errors, 0 warnings" in out


# --- the corpus: (defect, check, expected exit code, message fragment) -------------------


def _rewrite_audio(name: str, fn: Callable[[Path], None]) -> Callable[[Path], None]:
    def apply(root: Path) -> None:
        fn(root / "audio" / name)

    return apply


def _truncate(p: Path) -> None:
    data = p.read_bytes()
    p.write_bytes(data[: len(data) // 3])


def _zero_bytes(p: Path) -> None:
    p.write_bytes(b"")


def _corrupt_header(p: Path) -> None:
    data = bytearray(p.read_bytes())
    data[12:16] = b"junk"  # the fmt chunk id
    data[20:24] = b"\xff\xff\xff\xff"
    p.write_bytes(bytes(data))


def _stereo(p: Path) -> None:
    x = speech_like(12.0, SR, peak_dbfs=-2.0)
    write_audio(p, np.stack([x, x * 0.5], axis=1), SR)


def _rate_44100(p: Path) -> None:
    write_audio(p, speech_like(12.0, 44100, peak_dbfs=-2.0), 44100)


def _float_nan(p: Path) -> None:
    x = speech_like(12.0, SR, peak_dbfs=-2.0).astype(np.float32)
    x[5000:5003] = np.nan
    write_audio(p, x, SR, "FLOAT")


def _clipped(p: Path) -> None:
    x = np.clip(speech_like(12.0, SR, peak_dbfs=-2.0) * 4.0, -1.0, 1.0)
    write_audio(p, x, SR)


def _silent(p: Path) -> None:
    write_audio(p, np.zeros(12 * SR), SR)


def _quiet(p: Path) -> None:
    write_audio(p, speech_like(12.0, SR, peak_dbfs=-12.0), SR)


def _short(p: Path) -> None:
    write_audio(p, speech_like(4.0, SR, peak_dbfs=-2.0), SR)


def _missing(root: Path) -> None:
    (root / "audio" / "LU_002.wav").unlink()


def _extra(root: Path) -> None:
    write_audio(root / "audio" / "LU_099.wav", speech_like(12.0, SR, peak_dbfs=-2.0), SR)


def _annotation(rows_fn: Callable[[list[dict[str, str]]], list[dict[str, str]]]):
    def apply(root: Path) -> None:
        (root / "annotation.csv").write_bytes(annotation_csv(rows_fn(clean_rows())))

    return apply


def _dup(rows):
    rows.append(dict(rows[0], annotation="E"))
    return rows


def _label(rows):
    rows[1]["annotation"] = "F"
    return rows


def _four(rows):
    rows[1]["choices"] = "\n".join(choices_text().splitlines()[:4])
    return rows


def _no_fallback(rows):
    rows[1]["choices"] = choices_text(["Turn left", "Turn right", "Go back", "Stop here", "Go up"])
    return rows


def _prefix(rows):
    rows[1]["type"] = "VU"
    return rows


def _empty_text(rows):
    rows[1]["transcription"] = "   "
    return rows


def _bad_type(rows):
    rows[1]["type"] = "XU"
    return rows


def _non_utf8(root: Path) -> None:
    data = annotation_csv(clean_rows()).replace(b"library", b"libr\xe4ry", 1)
    (root / "annotation.csv").write_bytes(data)


def _wrong_columns(root: Path) -> None:
    data = annotation_csv(clean_rows())
    data = data.replace(b"audio_name,type", b"file,kind", 1)
    (root / "annotation.csv").write_bytes(data)


def _bad_field_count(root: Path) -> None:
    text = annotation_csv(clean_rows()).decode()
    (root / "annotation.csv").write_text(text + "VU_009.wav,VU\n", encoding="utf-8")


def _checksum(root: Path) -> None:
    r = open_root(root)
    manifest.write(r.manifest_path, manifest.build(r, r.records()))
    # The file changes after the manifest was written (same level, other samples).
    write_audio(root / "audio" / "VU_001.wav", speech_like(12.0, SR, peak_dbfs=-2.0, seed=9), SR)


def _manifest_lists_more(root: Path) -> None:
    r = open_root(root)
    rows = manifest.build(r, r.records())
    extra = manifest.ManifestRow(clip_id="VU_050", audio_name="VU_050.wav", uncertainty="VU")
    manifest.write(r.manifest_path, [*rows, extra])


CORPUS = [
    ("truncated WAV", _rewrite_audio("LU_002.wav", _truncate), "audio.truncated", 1, "truncated"),
    (
        "zero-byte file",
        _rewrite_audio("LU_002.wav", _zero_bytes),
        "audio.unreadable",
        1,
        "zero-byte",
    ),
    (
        "corrupt header",
        _rewrite_audio("LU_002.wav", _corrupt_header),
        "audio.unreadable",
        1,
        "cannot decode",
    ),
    (
        "stereo",
        _rewrite_audio("LU_002.wav", _stereo),
        "audio.channels",
        1,
        "2 channels; expected mono",
    ),
    (
        "wrong sample rate",
        _rewrite_audio("LU_002.wav", _rate_44100),
        "audio.sample_rate",
        1,
        "44100 Hz; expected 48000 Hz",
    ),
    (
        "float WAV with NaN",
        _rewrite_audio("LU_002.wav", _float_nan),
        "audio.nonfinite",
        1,
        "3 NaN or Inf samples",
    ),
    ("clipped", _rewrite_audio("LU_002.wav", _clipped), "audio.clipping", 1, "clipped samples"),
    ("all-silent", _rewrite_audio("LU_002.wav", _silent), "audio.silent", 1, "all-silent"),
    (
        "off-target peak",
        _rewrite_audio("LU_002.wav", _quiet),
        "audio.headroom",
        1,
        "sample peak -12.00 dBFS",
    ),
    ("too short", _rewrite_audio("LU_002.wav", _short), "audio.duration", 0, "4.00 s"),
    ("missing file", _missing, "audio.missing", 1, "audio/LU_002.wav: missing"),
    ("extra file", _extra, "audio.extra", 0, "audio/LU_099.wav: no annotation row"),
    ("duplicate id", _annotation(_dup), "annotation.duplicate_id", 1, "already used in row 2"),
    (
        "label outside A-E",
        _annotation(_label),
        "annotation.label",
        1,
        "'F'; expected one letter A-E",
    ),
    ("four options", _annotation(_four), "annotation.options", 1, "found 4 (A, B, C, D)"),
    (
        "option E not the fallback",
        _annotation(_no_fallback),
        "annotation.fallback",
        1,
        "option E is 'Go up'",
    ),
    ("LU/VU versus prefix", _annotation(_prefix), "annotation.type_prefix", 1, "type VU disagrees"),
    (
        "empty transcription",
        _annotation(_empty_text),
        "annotation.transcription",
        1,
        "'transcription': empty",
    ),
    ("type not LU/VU", _annotation(_bad_type), "annotation.type", 1, "'XU'; expected LU or VU"),
    ("non-UTF-8 bytes", _non_utf8, "annotation.encoding", 1, "not UTF-8"),
    (
        "wrong column names",
        _wrong_columns,
        "annotation.columns",
        1,
        "missing column(s) audio_name, type",
    ),
    ("wrong field count", _bad_field_count, "annotation.row", 1, "expected 5 fields"),
    ("checksum mismatch", _checksum, "manifest.checksum", 1, "differs from data_manifest.csv"),
    (
        "manifest lists a clip the copy lacks",
        _manifest_lists_more,
        "manifest.missing",
        1,
        "VU_050 is listed",
    ),
]


@pytest.mark.parametrize(
    ("defect", "check", "code", "fragment"),
    [(c[0], c[2], c[3], c[4]) for c in CORPUS],
    ids=[c[0] for c in CORPUS],
)
def test_corpus_case_is_found(
    tmp_path: Path, defect: str, check: str, code: int, fragment: str
) -> None:
    apply = next(c[1] for c in CORPUS if c[0] == defect)
    root = clean_root(tmp_path)
    apply(root)
    report_path = tmp_path / "r.json"
    exit_code, out = run_cli("validate", str(root), "--jobs", "1", "--json", str(report_path))
    report = json.loads(report_path.read_text())
    checks = [f["check"] for f in report["findings"]]
    assert check in checks, (defect, report["findings"])
    # The defect is the only kind of finding: nothing else in the root is wrong
    # (a clipped clip also peaks at 0 dBFS, off the -2 dBFS target).
    also = {"audio.clipping": {"audio.headroom"}}.get(check, set())
    assert set(checks) - also == {check}, report["findings"]
    finding = next(f for f in report["findings"] if f["check"] == check)
    assert fragment in finding["message"], finding
    assert "\n" not in finding["message"]
    assert exit_code == code, out
    assert report["ok"] is (code == 0)


def test_warnings_fail_under_strict(tmp_path: Path) -> None:
    root = clean_root(tmp_path)
    _extra(root)
    assert run_cli("validate", str(root), "--jobs", "1")[0] == 0
    assert run_cli("validate", str(root), "--jobs", "1", "--strict")[0] == 1


def test_crlf_and_bom_annotation_passes(tmp_path: Path) -> None:
    root = clean_root(tmp_path)
    (root / "annotation.csv").write_bytes(annotation_csv(clean_rows(), crlf=True, bom=True))
    code, out = run_cli("validate", str(root), "--jobs", "1")
    assert code == 0, out


def test_every_problem_is_collected_in_one_pass(tmp_path: Path) -> None:
    root = clean_root(tmp_path)
    _missing(root)
    _rewrite_audio("VU_001.wav", _stereo)(root)
    _extra(root)
    rows = _label(clean_rows())
    (root / "annotation.csv").write_bytes(annotation_csv(rows))
    report = validate_root(root, jobs=1)
    assert {f.check for f in report.findings} == {
        "annotation.label",
        "audio.channels",
        "audio.extra",
    }
    # LU_002's row is malformed, so its missing audio is not checked; the label problem is.
    assert report.exit_code == 1


def test_validate_changes_nothing(tmp_path: Path) -> None:
    root = clean_root(tmp_path)
    _quiet(root / "audio" / "LU_001.wav")
    before = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}
    run_cli("validate", str(root), "--jobs", "2")
    after = {p: (p.read_bytes(), p.stat().st_mtime_ns) for p in root.rglob("*") if p.is_file()}
    assert before == after


@pytest.mark.parametrize("kind", ["missing", "file", "no annotation"])
def test_unreadable_root_exits_2_with_one_line(tmp_path: Path, kind: str) -> None:
    target = tmp_path / "nope"
    if kind == "file":
        target.write_text("x")
    elif kind == "no annotation":
        target.mkdir()
    code, out = run_cli("validate", str(target))
    assert code == 2
    lines = [ln for ln in out.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("dnia: error: ") and str(target) in lines[0]


def test_real_exit_codes_through_the_console_script(tmp_path: Path) -> None:
    """The installed entry point, not only click's test runner, exits 0/1/2."""
    root = clean_root(tmp_path)
    exe = [sys.executable, "-m", "dnia.cli", "validate"]
    ok = subprocess.run([*exe, str(root), "--jobs", "1"], capture_output=True, text=True)
    assert ok.returncode == 0, ok.stdout + ok.stderr
    _missing(root)
    bad = subprocess.run([*exe, str(root), "--jobs", "1"], capture_output=True, text=True)
    assert bad.returncode == 1
    usage = subprocess.run([*exe, str(tmp_path / "absent")], capture_output=True, text=True)
    assert usage.returncode == 2 and "Traceback" not in usage.stderr


# --- the real releases ----------------------------------------------------------------------


def test_early_release_reports_missing_clips_and_off_target_peaks(
    early_release: Path, tmp_path: Path
) -> None:
    report_path = tmp_path / "r.json"
    code, _ = run_cli("validate", str(early_release), "--json", str(report_path))
    assert code == 1
    report = json.loads(report_path.read_text())
    assert report["ok"] is False
    missing = sorted(f["clip_id"] for f in report["findings"] if f["check"] == "audio.missing")
    assert missing == ["LU_002", "VU_001", "VU_002"]
    headroom = {
        f["clip_id"]: f["message"] for f in report["findings"] if f["check"] == "audio.headroom"
    }
    assert sorted(headroom) == ["LU_001", "LU_003", "VU_003"]
    # Measured peaks of the three real clips (../shared/dnia/README.md): -0.3, -0.8, -0.1 dBFS.
    for cid, expected in {"LU_001": -0.34, "LU_003": -0.75, "VU_003": -0.13}.items():
        assert f"sample peak {expected:.2f} dBFS" in headroom[cid]
    assert report["summary"]["sample_rate"] == 48000
    assert report["summary"]["audio_present"] == 3


def test_early_release_against_the_release_manifest(early_release: Path) -> None:
    """File names do not identify recordings across releases; checksums do."""
    report = validate_root(early_release, manifest=manifest.release_manifest_path(), jobs=1)
    changed = {f.clip_id for f in report.findings if f.check == "manifest.annotation"}
    # Every early row differs from the full release's row of the same name.
    assert changed == {"LU_001", "LU_002", "LU_003", "VU_001", "VU_002", "VU_003"}
    assert sum(f.check == "manifest.missing" for f in report.findings) == 494


def test_full_annotation_matches_the_release_manifest(shared_dnia: Path, tmp_path: Path) -> None:
    root = tmp_path / "full"
    root.mkdir()
    shutil.copy(shared_dnia / "annotation.csv", root / "annotation.csv")
    report = validate_root(root, manifest=manifest.release_manifest_path(), jobs=1)
    assert {f.check for f in report.findings} == {"audio.missing"}
    assert report.summary["uncertainty"] == {"LU": 285, "VU": 215}
    assert report.summary["labels"] == {"A": 66, "B": 154, "C": 95, "D": 96, "E": 89}


def test_full_release_counts_are_checked(shared_dnia: Path, tmp_path: Path) -> None:
    root = tmp_path / "full"
    root.mkdir()
    lines = (shared_dnia / "annotation.csv").read_bytes()
    # Flip the label of the last row (its annotation is the last field before the final newline).
    body = lines.rstrip(b"\r\n")
    last = body[-1:]
    flipped = b"A" if last != b"A" else b"B"
    (root / "annotation.csv").write_bytes(body[:-1] + flipped + b"\n")
    report = validate_root(root, jobs=1)
    counts = [f.message for f in report.findings if f.check == "release.counts"]
    assert len(counts) == 2 and all("the full release" in m for m in counts)


def test_repository_manifest_is_generated_from_the_release(
    shared_dnia: Path, tmp_path: Path
) -> None:
    """The committed data_manifest.csv is exactly what the committed script makes."""
    out = tmp_path / "m.csv"
    script = Path(__file__).resolve().parents[2] / "scripts" / "make_release_manifest.py"
    subprocess.run(
        [sys.executable, str(script), str(shared_dnia / "annotation.csv"), "--out", str(out)],
        check=True,
        capture_output=True,
    )
    assert out.read_bytes() == manifest.release_manifest_path().read_bytes()
    text = out.read_text()
    assert "transcription" not in text and "Ask another" not in text
    assert len(text.splitlines()) == 501
