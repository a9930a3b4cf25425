"""``dnia annotate invite | annotators | export | stats`` through the command line."""

from __future__ import annotations

import csv
import io
import json
import socket
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.annotate.serve import is_loopback
from dnia.cli import main
from tests.annotate.study_roots import cast_votes, free_port, sample_root

SETTINGS = {"votes_per_clip": 20}


def run(*args: object) -> object:
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture
def root(tmp_path: Path) -> Path:
    return sample_root(tmp_path / "root")


def test_invite_prints_a_link_and_annotators_lists_and_revokes(root: Path) -> None:
    res = run("annotate", "invite", root, "alice", "--base-url", "http://lab.example:9000/")
    assert res.exit_code == 0, res.output
    link = res.output.strip()
    assert link.startswith("http://lab.example:9000/a/") and len(link.rsplit("/", 1)[1]) >= 32
    assert run("annotate", "invite", root, "alice").exit_code == 2  # already invited
    listing = run("annotate", "annotators", root)
    assert listing.exit_code == 0 and "alice" in listing.output and "active" in listing.output
    assert run("annotate", "annotators", root, "--revoke", "alice").exit_code == 0
    assert "revoked" in run("annotate", "annotators", root).output
    bad = run("annotate", "annotators", root, "--revoke", "nobody")
    assert bad.exit_code == 2 and "not invited" in bad.output


def test_commands_on_a_root_without_votes_say_so(root: Path, tmp_path: Path) -> None:
    for args in (
        ("annotators", root),
        ("stats", root),
        ("export", root, "--out", tmp_path / "v.csv"),
    ):
        res = run("annotate", *args)
        assert res.exit_code == 2 and "no votes database" in res.output, res.output
    assert not (root / "votes").exists()
    missing = run("annotate", "invite", tmp_path / "nowhere", "x")
    assert missing.exit_code == 2 and "Traceback" not in missing.output


def test_export_writes_the_votes_csv_the_loader_reads(root: Path, tmp_path: Path) -> None:
    cast_votes(
        root, {"alice": {"LU_001": "B", "VU_001": "E"}, "bob, jr.": {"LU_001": "C"}}, "BADCE"
    )
    out = tmp_path / "votes.csv"
    res = run("annotate", "export", root, "--out", out)
    assert res.exit_code == 0, res.output
    assert "3 votes on 2 clips by 2 listeners" in res.output
    rows = list(csv.DictReader(io.StringIO(out.read_text(encoding="utf-8"))))
    assert list(rows[0]) == [
        "clip_id",
        "annotator",
        "choice",
        "shown_order",
        "listened_s",
        "seconds_to_vote",
        "voted_at",
        "settings",
        "choices_sha256",
        "transcript_sha256",
        "instructions_sha256",
        "heard",
        "heard_reason",
        "discarded_at",
        "discarded_reason",
    ]
    assert [(r["clip_id"], r["annotator"], r["choice"]) for r in rows] == [
        ("LU_001", "alice", "B"),
        ("LU_001", "bob, jr.", "C"),
        ("VU_001", "alice", "E"),
    ]
    assert rows[0]["shown_order"] == "BADCE" and rows[0]["listened_s"] == "3.250"
    assert rows[0]["voted_at"].endswith("Z") and json.loads(rows[0]["settings"]) == SETTINGS
    # Not over an existing file without --force, never into the root's votes database.
    assert run("annotate", "export", root, "--out", out).exit_code == 2
    assert run("annotate", "export", root, "--out", out, "--force").exit_code == 0
    db = root / "votes" / "votes.sqlite"
    before = db.read_bytes()
    refused = run("annotate", "export", root, "--out", db, "--force")
    assert refused.exit_code == 2 and db.read_bytes() == before
    assert (
        run("annotate", "export", root, "--out", root / "annotation.csv", "--force").exit_code == 2
    )
    # ROOT/votes/votes.csv is a documented destination.
    assert run("annotate", "export", root, "--out", root / "votes" / "votes.csv").exit_code == 0


def test_stats_reports_agreement_and_writes_json(root: Path, tmp_path: Path) -> None:
    plan = {
        "a": {"LU_001": "A", "LU_002": "B", "VU_001": "C", "VU_002": "E"},
        "b": {"LU_001": "A", "LU_002": "B", "VU_001": "C", "VU_002": "E"},
        "c": {"LU_001": "A", "LU_002": "B", "VU_001": "D", "VU_002": "A"},
    }
    cast_votes(root, plan)
    out = tmp_path / "stats.json"
    res = run("annotate", "stats", root, "--json", out)
    assert res.exit_code == 0, res.output
    assert "Krippendorff's alpha" in res.output and "Fleiss" in res.output
    figures = json.loads(out.read_text())
    assert figures["n_votes"] == 12 and figures["n_clips"] == 4 and figures["n_annotators"] == 3
    assert figures["alpha"]["LU"] == 1.0  # the LU clips are unanimous
    assert figures["alpha"]["VU"] is not None and figures["alpha"]["VU"] < figures["alpha"]["all"]
    assert figures["fleiss"]["clips"] == 4 and figures["fleiss"]["votes_per_clip"] == 3
    assert set(figures["annotators"]) == {"a", "b", "c"}
    rel = {k: v["reliability"] for k, v in figures["annotators"].items()}
    assert rel["c"] < rel["a"]  # the one who disagrees with the others
    quick = run("annotate", "stats", root, "--no-reliability")
    assert quick.exit_code == 0 and "reliability (Dawid-Skene): n/a" in quick.output


def test_annotate_help_loads_none_of_the_extra() -> None:
    res = run("annotate", "--help")
    assert res.exit_code == 0 and "invite" in res.output and "stats" in res.output
    serve = run("annotate", "serve", "--help")
    assert "--votes-per-clip" in serve.output and "[default: 20;" in serve.output
    code = (
        "import sys; from dnia.cli import main\n"
        "try:\n    main(['annotate', 'serve', '--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = {'sqlalchemy', 'starlette', 'uvicorn', 'jinja2', 'crowdkit', 'numpy', 'pyarrow'}\n"
        "print(sorted(m for m in sys.modules if m.split('.')[0] in heavy))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-1] == "[]"


def test_serve_refuses_a_busy_port_in_one_line(root: Path) -> None:
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        res = run("annotate", "serve", root, "--port", port)
    assert res.exit_code == 2 and f"cannot listen on 127.0.0.1:{port}" in res.output
    assert "Traceback" not in res.output


def test_serving_beyond_this_machine_warns(root: Path) -> None:
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("192.168.1.20")
    port = free_port()
    cmd = [sys.executable, "-m", "dnia.cli", "annotate", "serve", str(root), "--host", "0.0.0.0"]
    proc = subprocess.Popen(
        [*cmd, "--port", str(port)], stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    try:
        assert proc.stdout is not None
        lines = [proc.stdout.readline() for _ in range(3)]
    finally:
        proc.kill()
        proc.wait(10)
    assert lines[0].startswith("serving 10 clips of") and "admin page: http://0.0.0.0:" in lines[1]
    assert lines[2].startswith("warning: --host 0.0.0.0 serves the study to every machine")


@pytest.mark.parametrize("sig", ["SIGINT", "SIGTERM"])
def test_a_stopped_server_is_quiet_and_leaves_no_process(root: Path, tmp_path: Path, sig: str):
    """Stopping ``annotate serve`` (Ctrl-C or a service manager's SIGTERM) after the admin page
    started its figures worker prints no "leaked semaphore objects" warning, exits 0 and leaves
    no worker behind; on a fresh ``DNIA_CACHE_DIR``, where a new user first meets it."""
    import os
    import re
    import signal
    import time
    import urllib.request

    port = free_port()
    env = {**os.environ, "DNIA_CACHE_DIR": str(tmp_path / "cache"), "PYTHONWARNINGS": "always"}
    cmd = [sys.executable, "-m", "dnia.cli", "annotate", "serve", str(root), "--port", str(port)]
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env=env,
        start_new_session=True,
    )
    try:
        assert proc.stdout is not None
        admin = ""
        while not admin:
            line = proc.stdout.readline()
            assert line, "the server exited before printing its admin page"
            m = re.search(r"admin page: (\S+)", line)
            admin = m.group(1) if m else ""
        deadline = time.monotonic() + 60
        while True:
            try:
                with urllib.request.urlopen(admin, timeout=30) as r:
                    assert r.status == 200 and b"agreement" in r.read().lower()
                break
            except OSError:
                assert time.monotonic() < deadline, "the admin page did not answer"
                time.sleep(0.1)
        proc.send_signal(getattr(signal, sig))
        _, err = proc.communicate(timeout=30)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(10)
    assert proc.returncode == 0, err
    assert "leaked" not in err and "Traceback" not in err, err
    # Zombies (state Z) have exited already: only their reaping is left, to init.
    ps = ["ps", "-o", "stat=,pid=,args=", "-s", str(proc.pid)]
    left = subprocess.run(ps, capture_output=True, text=True).stdout.splitlines()
    assert [p for p in left if not p.startswith("Z")] == [], "a process of the server outlived it"
