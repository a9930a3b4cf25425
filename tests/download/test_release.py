"""`dnia download` end to end against a server on 127.0.0.1 laid out like the real hosts:
the real annotation (../shared/dnia/annotation.csv, served from where it lies, so the
pinned sha256 is checked for real) at raw.githubusercontent.com's path, and an audio
archive like the release's behind Google Drive's confirmation form."""

from __future__ import annotations

import hashlib
import json
import os
import warnings
from pathlib import Path

import pytest
from click.testing import CliRunner

import dnia
from dnia.cli import main
from dnia.download import ANNOTATION_SHA256, RECORD_NAME
from dnia.root import open_root
from dnia.sources import read_annotation
from dnia.validate import validate_root
from tests.download.server import ANNOTATION_ROUTE, Served, drive_form_flow, serve
from tests.ingest.archives import clips, make_zip
from tests.synth import annotation_csv, row

FILE_ID = "1s34hZIs_Pl6VYbfGHF0QAknF96dTO_zy"
DISPOSITION = "attachment; filename=\"DNIA_audio.zip\"; filename*=UTF-8''DNIA_audio.zip"


@pytest.fixture(scope="module")
def release_names(shared_dnia: Path) -> list[str]:
    return [r.audio_name for r in read_annotation(shared_dnia / "annotation.csv")]


@pytest.fixture(scope="module")
def release_zip(tmp_path_factory, release_names) -> Path:
    """An archive laid out as a Drive folder download might be: a top-level folder,
    the clips in a nested audio/ folder, macOS resource forks, a README."""
    files = clips(release_names, "DNIA_audio/audio/")  # 0.5 s, 16 kHz, peak -2 dBFS
    files["DNIA_audio/README.txt"] = b"DNIA audio, 500 clips\n"
    files["__MACOSX/DNIA_audio/audio/._LU_001.wav"] = b"\x00\x05\x16\x07"
    return make_zip(tmp_path_factory.mktemp("release") / "DNIA_audio.zip", files)


def _host(server, annotation: Path | bytes, archive: Path) -> Served:
    data = annotation.read_bytes() if isinstance(annotation, Path) else annotation
    serve(server, ANNOTATION_ROUTE, Served(data, content_type="text/plain; charset=utf-8"))
    served = Served(archive.read_bytes(), content_type="application/zip", disposition=DISPOSITION)
    drive_form_flow(server, FILE_ID, served)
    return served


def _run(server, *args: str):
    base = ["download", "--github-base", server.url(), "--drive-base", server.url(), "-j", "1"]
    return CliRunner().invoke(main, [*base, *args])


@pytest.mark.slow  # 500 clips measured three times (manifest, validate, loader): ~5-12 s
def test_download_end_to_end(server, tmp_path, shared_dnia, release_zip, release_names):
    _host(server, shared_dnia / "annotation.csv", release_zip)
    root = tmp_path / "DNIA"
    res = _run(server, "--to", str(root))
    assert res.exit_code == 0, res.output
    out = res.output
    assert "clips      500 (LU 285, VU 215); labels A 66, B 154, C 95, D 96, E 89" in out
    assert "audio      500 present, 0 missing, 16000 Hz" in out
    assert "validate    OK: 0 errors, 500 warnings (audio.duration 500)" in out
    assert "sha256 recorded in" in out
    assert f"DNIA_DATA_DIR={root}" in out

    # A DNIA root (with the marker of the ingest that laid it out), and nothing else left behind.
    assert sorted(p.name for p in root.iterdir()) == [
        ".dnia-output.json",
        "annotation.csv",
        "audio",
        "data_manifest.csv",
        RECORD_NAME,
    ]
    assert hashlib.sha256((root / "annotation.csv").read_bytes()).hexdigest() == ANNOTATION_SHA256
    assert sorted(p.name for p in (root / "audio").iterdir()) == sorted(release_names)
    members = dict(clips(release_names, "DNIA_audio/audio/"))
    assert (root / "audio" / "VU_007.wav").read_bytes() == members["DNIA_audio/audio/VU_007.wav"]
    record = json.loads((root / RECORD_NAME).read_text())
    archive_sha = hashlib.sha256(release_zip.read_bytes()).hexdigest()
    assert record["audio_archive"]["sha256"] == archive_sha
    assert record["audio_archive"]["filename"] == "DNIA_audio.zip"
    assert record["annotation"]["sha256"] == ANNOTATION_SHA256
    report = validate_root(root, jobs=1)
    assert report.ok and report.summary["audio_present"] == 500
    assert len(open_root(root).records()) == 500

    # ... and loaded.
    with pytest.warns(UserWarning, match=r"cues.parquet not found"):  # no cues computed yet
        ds = dnia.load_dataset("dnia", data_dir=root, split="train", cache_dir=tmp_path / "cache")
    assert ds.num_rows == 500
    assert sorted(ds["audio_name"]) == sorted(release_names)
    first = ds[0]
    assert Path(first["audio"]["path"]) == (root / "audio" / first["audio_name"]).resolve()


def test_rerun_force_and_a_changed_archive(server, tmp_path, shared_dnia, release_names):
    small = make_zip(tmp_path / "a.zip", clips(release_names[:3], "audio/"))
    served = _host(server, shared_dnia / "annotation.csv", small)
    root = tmp_path / "DNIA"
    assert _run(server, "--to", str(root)).exit_code == 0
    archive_sha = hashlib.sha256(small.read_bytes()).hexdigest()
    before = {p.name: p.read_bytes() for p in (root / "audio").iterdir()}
    assert len(before) == 3

    # A second run finds it in place and downloads nothing.
    seen = len(server.seen)
    res = _run(server, "--to", str(root))
    assert res.exit_code == 0 and "already downloaded" in res.output
    assert len(server.seen) == seen

    # --force downloads again and checks the archive against the recorded sha256 ...
    res = _run(server, "--to", str(root), "--force")
    assert res.exit_code == 0, res.output
    assert f"sha256 {archive_sha} (recorded)" in res.output

    # ... and a changed archive is refused, the root left as it was.
    served.data = served.data[:-1] + bytes([served.data[-1] ^ 1])
    res = _run(server, "--to", str(root), "--force")
    assert res.exit_code == 1
    err = res.stderr.strip()
    assert err.count("\n") == 0 and err.startswith("dnia: error: the audio archive from")
    assert f"{archive_sha} was recorded in {root / RECORD_NAME}" in err
    assert "bad file was removed" in err
    assert {p.name: p.read_bytes() for p in (root / "audio").iterdir()} == before
    assert not (root / ".partial").exists()


def test_strict_fails_on_validation_errors(server, tmp_path, shared_dnia, release_names):
    small = make_zip(tmp_path / "a.zip", clips(release_names[:3], "audio/"))
    _host(server, shared_dnia / "annotation.csv", small)
    res = _run(server, "--to", str(tmp_path / "r"), "--strict")
    assert res.exit_code == 1
    assert "validate    FAILED: 497 errors" in res.output and "audio.missing 497" in res.output


def test_annotation_only(server, tmp_path, shared_dnia, release_zip):
    _host(server, shared_dnia / "annotation.csv", release_zip)
    root = tmp_path / "r"
    res = _run(server, "--to", str(root), "--annotation-only")
    assert res.exit_code == 0, res.output
    assert sorted(p.name for p in root.iterdir()) == [
        "annotation.csv",
        "data_manifest.csv",
        RECORD_NAME,
    ]
    assert "audio not downloaded (--annotation-only)" in res.output
    assert "validate    OK: 0 errors" in res.output
    assert {s.path for s in server.seen} == {ANNOTATION_ROUTE}  # Drive never asked


def test_wrong_annotation_checksum(server, tmp_path, release_zip):
    _host(server, annotation_csv([row("LU_001")]), release_zip)
    root = tmp_path / "r"
    res = _run(server, "--to", str(root))
    assert res.exit_code == 1
    assert res.stderr.startswith("dnia: error: annotation.csv from http://127.0.0.1:")
    assert f"expected {ANNOTATION_SHA256}; the bad file was removed" in res.stderr
    assert res.stderr.count("\n") == 1 and "Traceback" not in res.output
    assert not root.exists()  # created by the run, removed when it failed empty


def test_annotation_404_and_no_network(server, tmp_path, closed_port):
    res = _run(server, "--to", str(tmp_path / "r"))
    assert res.exit_code == 2
    assert res.stderr == (
        f"dnia: error: HTTP 404 Not Found from {server.url(ANNOTATION_ROUTE)}; "
        "expected annotation.csv\n"
    )
    res = CliRunner().invoke(
        main,
        [
            "download",
            "--to",
            str(tmp_path / "r"),
            "--retries",
            "0",
            "--github-base",
            f"http://127.0.0.1:{closed_port}",
        ],
    )
    assert res.exit_code == 2
    assert f"cannot reach 127.0.0.1:{closed_port} (connection refused)" in res.stderr
    assert res.stderr.count("\n") == 1


def test_html_where_the_archive_was_expected(server, tmp_path, shared_dnia, release_zip):
    _host(server, shared_dnia / "annotation.csv", release_zip)
    serve(
        server,
        "/uc",
        Served(b"<!DOCTYPE html><html><title>Error 500</title></html>", content_type="text/html"),
    )
    del server.routes["/download"]
    root = tmp_path / "r"
    res = _run(server, "--to", str(root))
    assert res.exit_code == 2
    assert "HTML page ('Error 500')" in res.stderr and "nothing was saved" in res.stderr
    assert not (root / "audio").exists()
    # The verified annotation is in place; the next run fetches only the audio.
    assert hashlib.sha256((root / "annotation.csv").read_bytes()).hexdigest() == ANNOTATION_SHA256
    assert not (root / ".partial").exists()


def test_target_not_writable(server, tmp_path):
    (tmp_path / "f").write_text("")
    res = _run(server, "--to", str(tmp_path / "f" / "DNIA"))
    assert res.exit_code == 2
    assert res.stderr == (
        f"dnia: error: {tmp_path}/f/DNIA: cannot create the folder (Not a directory); "
        "choose another folder with --to or DNIA_DATA_DIR\n"
    )
    assert server.seen == []


def test_someone_elses_annotation_is_not_replaced(server, tmp_path, shared_dnia, release_zip):
    _host(server, shared_dnia / "annotation.csv", release_zip)
    root = tmp_path / "r"
    root.mkdir()
    (root / "annotation.csv").write_bytes(annotation_csv([row("LU_001")]))
    res = _run(server, "--to", str(root))
    assert res.exit_code == 2 and "not the release's annotation" in res.stderr
    assert "move it away" in res.stderr and server.seen == []
    # Not laid out by dnia: --force does not replace it either.
    res = _run(server, "--to", str(root), "--force")
    assert res.exit_code == 2 and "neither 'dnia download' nor 'dnia ingest'" in res.stderr
    assert server.seen == []
    assert (root / "annotation.csv").read_bytes() == annotation_csv([row("LU_001")])


def test_env_chooses_hosts_and_target(server, tmp_path, shared_dnia, release_zip, monkeypatch):
    _host(server, shared_dnia / "annotation.csv", release_zip)
    monkeypatch.setenv("DNIA_GITHUB_BASE", server.url())
    monkeypatch.setenv("DNIA_DRIVE_BASE", server.url())
    monkeypatch.setenv("DNIA_DATA_DIR", str(tmp_path / "env-root"))
    res = CliRunner().invoke(main, ["download", "--annotation-only"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "env-root" / "annotation.csv").is_file()
    assert "use it      dnia.load_dataset('dnia') and every command find it here" in res.output


def test_default_target_is_the_user_data_folder(server, tmp_path, shared_dnia, release_zip):
    _host(server, shared_dnia / "annotation.csv", release_zip)
    res = _run(server, "--annotation-only")
    assert res.exit_code == 0, res.output
    expected = Path(os.environ["XDG_DATA_HOME"]) / "dnia" / "DNIA"  # isolated by conftest
    assert (expected / "annotation.csv").is_file()
    assert f"root        {expected}" in res.output
    # load_dataset("dnia") with no data_dir and no DNIA_DATA_DIR finds it there.
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # no audio was downloaded: MissingAudioWarning
        ds = dnia.load_dataset("dnia", split="train", cache_dir=tmp_path / "cache")
    assert ds.num_rows == 500


def test_help_says_where_data_goes():
    res = CliRunner().invoke(main, ["download", "--help"])
    text = " ".join(res.output.split())
    assert res.exit_code == 0
    for needle in (
        "$DNIA_DATA_DIR",
        "~/.local/share/dnia/DNIA on Linux",
        "'dnia ingest SOURCE --to ROOT', then DNIA_DATA_DIR=ROOT or "
        "dnia.load_dataset('dnia', data_dir=ROOT)",
        f"Default root here and now: {Path(os.environ['XDG_DATA_HOME']) / 'dnia' / 'DNIA'}",
        "download.json",
        "[env var: DNIA_GITHUB_BASE; default: https://raw.githubusercontent.com]",
        "[env var: DNIA_DRIVE_BASE; default: https://drive.google.com]",
    ):
        assert needle in text, needle
