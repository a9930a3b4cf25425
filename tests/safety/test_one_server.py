"""One ``dnia annotate serve`` per root and per SQLite vote database, with two real servers.

Issue 26, item 9: a second server on a root made a new admin token, so the
first server's admin link silently stopped working.  Now the second is
refused, exit 2, one line naming the first one's pid and port; the first
goes on, its admin link working; a lock left by a killed server blocks nothing.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import httpx
import pytest

from dnia.annotate.serve_lock import ROOT_LOCK
from tests.annotate.study_roots import Server, free_port, sample_root
from tests.safety.conftest import one_line_error
from tests.synth import REPO


def second_serve(root: Path, *args: str) -> subprocess.CompletedProcess[str]:
    """``dnia annotate serve ROOT ARGS`` on a free port; it must end by itself."""
    cmd = [sys.executable, "-m", "dnia.cli", "annotate", "serve", str(root)]
    return subprocess.run(
        [*cmd, "--port", str(free_port()), *args],
        capture_output=True,
        text=True,
        cwd=REPO,
        timeout=60,
    )


def admin_works(server: Server) -> bool:
    return httpx.get(server.admin, timeout=10).status_code == 200


def test_a_second_server_on_a_root_is_refused_naming_the_first(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    with Server(root) as first:
        assert first.proc is not None
        for args in [(), ("--db", f"sqlite:///{tmp_path / 'other.sqlite'}")]:
            res = second_serve(root, *args)
            one_line_error(res, f"pid {first.proc.pid}", f"port {first.port}", str(root))
            assert "admin page" not in res.stdout
        assert admin_works(first)
    with Server(root) as after:  # once the first has stopped, a server starts again
        assert admin_works(after)


def test_two_roots_on_one_sqlite_database_are_refused(tmp_path: Path) -> None:
    one, two = sample_root(tmp_path / "one"), sample_root(tmp_path / "two")
    db = f"sqlite:///{tmp_path / 'shared' / 'votes.sqlite'}"
    (tmp_path / "shared").mkdir()
    with Server(one, "--db", db) as first:
        assert first.proc is not None
        res = second_serve(two, "--db", db)
        one_line_error(res, f"pid {first.proc.pid}", f"port {first.port}", "vote database")
        assert admin_works(first)
        # Another database for the second root is another study: it runs beside the first.
        with Server(two) as other:
            assert admin_works(other) and admin_works(first)


def test_a_killed_servers_lock_blocks_nothing(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    db = f"sqlite:///{tmp_path / 'elsewhere.sqlite'}"
    killed = Server(root, "--db", db).start()
    killed.kill()
    assert (root / ROOT_LOCK).is_file()  # left behind, still naming the dead server
    assert (tmp_path / ".elsewhere.sqlite.serve.lock").is_file()
    with Server(root, "--db", db) as again:
        assert admin_works(again)


@pytest.mark.parametrize("kind", ["symlink", "folder", "fifo"])
def test_a_lock_path_that_is_not_a_regular_file_is_refused(tmp_path: Path, kind: str) -> None:
    root = sample_root(tmp_path / "root")
    lock = root / ROOT_LOCK
    lock.parent.mkdir()
    target = tmp_path / "target.txt"
    target.write_text("untouched\n")
    if kind == "symlink":
        lock.symlink_to(target)
    elif kind == "folder":
        lock.mkdir()
    else:
        os.mkfifo(lock)
    res = second_serve(root)
    one_line_error(res, str(lock), "regular file")
    assert target.read_text() == "untouched\n"
