"""The root lock is a regular file or nothing, and a new root is locked beside it (issue 26, item 4).

``ROOT/.dnia.lock`` planted as a symbolic link (to a file outside the root,
dangling, to a folder), a folder, a FIFO or a second name of another file is
refused with exit 2 and one line naming it, and nothing is written through
it.  ``dnia ingest SOURCE --to NEW`` holds ``<parent>/.NEW.dnia.lock`` while
it lays out a root that does not exist yet: two at once leave one root and
one exit 2 naming the holder, and start-up cleanup removes only staging
folders no live run holds.
"""

from __future__ import annotations

import hashlib
import os
import signal
import stat
import subprocess
import sys
import textwrap
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest

from dnia.lock import LOCK_NAME, new_root_lock_path
from tests.safety.conftest import copy_sample, dnia, one_line_error


def state(folder: Path) -> dict[str, str]:
    """Every entry under ``folder`` by kind and content, read without opening FIFOs."""
    out = {}
    for p in sorted(folder.rglob("*")):
        st = os.lstat(p)
        if stat.S_ISLNK(st.st_mode):
            out[str(p)] = "-> " + os.readlink(p)
        elif stat.S_ISREG(st.st_mode):
            out[str(p)] = hashlib.sha256(p.read_bytes()).hexdigest()
        else:
            out[str(p)] = stat.filemode(st.st_mode)[0]
    return out


def _link_to_file(lock: Path, outside: Path) -> Path:
    target = outside / "precious.txt"
    target.write_text("not dnia's\n", encoding="utf-8")
    lock.symlink_to(target)
    return target


def _dangling(lock: Path, outside: Path) -> Path:
    lock.symlink_to(outside / "created-through-the-link")
    return outside / "created-through-the-link"


def _link_to_folder(lock: Path, outside: Path) -> Path:
    (outside / "folder").mkdir()
    lock.symlink_to(outside / "folder")
    return outside / "folder"


def _folder(lock: Path, outside: Path) -> Path:
    lock.mkdir()
    (lock / "inside").write_text("x", encoding="utf-8")
    return lock / "inside"


def _fifo(lock: Path, outside: Path) -> Path:
    os.mkfifo(lock)
    return lock


def _hard_link(lock: Path, outside: Path) -> Path:
    target = outside / "precious.txt"
    target.write_text("not dnia's\n", encoding="utf-8")
    os.link(target, lock)
    return target


PLANTS: dict[str, tuple[Callable[[Path, Path], Path], str]] = {
    "symlink-to-file": (_link_to_file, "symbolic link"),
    "dangling-symlink": (_dangling, "(broken)"),
    "symlink-to-folder": (_link_to_folder, "symbolic link"),
    "folder": (_folder, "a folder"),
    "fifo": (_fifo, "FIFO"),
    "hard-link": (_hard_link, "2 names"),
}

WRITERS = {
    "manifest": ["manifest", "ROOT", "-j", "1"],
    "split": ["split", "ROOT", "--seed", "3"],
    "ingest --force": ["ingest", "SRC", "--to", "ROOT", "--force", "-j", "1"],
}


@pytest.mark.parametrize("plant", PLANTS, ids=str)
@pytest.mark.parametrize("writer", WRITERS, ids=str)
def test_a_lock_path_that_is_not_a_regular_file_is_refused_and_never_written_through(
    root: Path, tmp_path: Path, plant: str, writer: str
) -> None:
    outside = tmp_path / "outside"
    outside.mkdir()
    src = copy_sample(tmp_path / "SRC")
    make, what = PLANTS[plant]
    lock = root / LOCK_NAME
    target = make(lock, outside)
    before = state(root), state(outside)
    argv = [a.replace("ROOT", str(root)).replace("SRC", str(src)) for a in WRITERS[writer]]
    proc = dnia(*argv, timeout=120)
    one_line_error(proc, str(lock), what, "not a lock file")
    assert (state(root), state(outside)) == before  # the target untouched, nothing created
    if plant == "dangling-symlink":
        assert not os.path.lexists(target)


@pytest.mark.parametrize("plant", PLANTS, ids=str)
def test_the_lock_beside_a_new_root_is_refused_the_same(tmp_path: Path, plant: str) -> None:
    parent, outside = tmp_path / "data", tmp_path / "outside"
    parent.mkdir()
    outside.mkdir()
    new = parent / "NEW"
    lock = new_root_lock_path(new)
    assert lock == parent / ".NEW.dnia.lock"
    make, what = PLANTS[plant]
    make(lock, outside)
    before = state(parent), state(outside)
    proc = dnia("ingest", str(copy_sample(tmp_path / "SRC")), "--to", str(new), timeout=120)
    one_line_error(proc, str(lock), what)
    assert (state(parent), state(outside)) == before  # no root, no staging folder


HOLD_NEW = textwrap.dedent(
    """
    import sys, time
    from pathlib import Path
    from dnia.ingest.entry import TMP_PREFIX
    from dnia.ingest.stage import make_stage
    from dnia.lock import writing_root
    root = Path(sys.argv[1])
    with writing_root(root, "test-holder"):
        stage = make_stage(root.parent, f"{TMP_PREFIX}{root.name}-")
        print(stage, flush=True)
        time.sleep(120)
    """
)


def _hold_new(root: Path) -> tuple[subprocess.Popen, Path]:
    """A process laying out ``root`` (holding its new-root lock and a live staging folder)."""
    proc = subprocess.Popen(
        [sys.executable, "-c", HOLD_NEW, str(root)], stdout=subprocess.PIPE, text=True
    )
    assert proc.stdout is not None
    return proc, Path(proc.stdout.readline().strip())


def test_a_live_stage_is_never_cleaned_and_a_dead_one_is(tmp_path: Path) -> None:
    src = copy_sample(tmp_path / "SRC")
    new = tmp_path / "data" / "NEW"
    holder, live = _hold_new(new)
    try:
        assert live.is_dir() and live.parent == new.parent
        proc = dnia("ingest", str(src), "--to", str(new), timeout=120)
        one_line_error(proc, "another command is writing", f"pid {holder.pid}", "test-holder")
        assert live.is_dir() and not new.exists()  # the live run's folder is untouched
        # Another root's stage whose name starts like this one's is never cleaned either.
        other, other_stage = _hold_new(new.parent / "NEW-b")
        try:
            holder.send_signal(signal.SIGKILL)  # the first holder dies: its stage is a leftover
            holder.wait()
            proc = dnia("ingest", str(src), "--to", str(new), "-j", "1", timeout=120)
            assert proc.returncode == 0, proc.stderr
            assert not live.exists() and other_stage.is_dir()
        finally:
            other.kill()
            other.wait()
    finally:
        holder.kill()
        holder.wait()
    left = sorted(p.name for p in new.parent.iterdir())
    # No lock file of NEW beside it; the killed NEW-b run's lock and stage wait for its next run.
    assert left == sorted(["NEW", ".NEW-b.dnia.lock", other_stage.name])
    assert not (new / LOCK_NAME).exists()


@pytest.mark.slow
def test_two_ingests_into_one_new_root_at_once(tmp_path: Path) -> None:
    archive = tmp_path / "A.zip"
    sample = copy_sample(tmp_path / "SRC")
    with zipfile.ZipFile(archive, "w") as z:
        for p in sorted(sample.rglob("*")):
            if p.is_file() and p.parts[-2] in ("audio", "SRC") and p.name != ".dnia-output.json":
                z.write(p, f"DNIA/{p.relative_to(sample)}")
    for trial in range(6):
        parent = tmp_path / f"trial{trial}"
        new = parent / "NEW"
        cmd = [sys.executable, "-m", "dnia.cli", "ingest", str(archive), "--to", str(new)]
        procs = [
            subprocess.Popen(
                [*cmd, "-j", "1"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
            )
            for _ in range(2)
        ]
        results = [(p.wait(timeout=300), *p.communicate(), p.pid) for p in procs]
        codes = sorted(code for code, *_ in results)
        assert codes == [0, 2], results
        winner = next(pid for code, _, _, pid in results if code == 0)
        for code, _, err, _ in results:
            assert "Traceback" not in err, err
            if code == 2:
                lines = err.strip().splitlines()
                assert len(lines) == 1, err
                # Refused while the winner lays it out (naming it), or after (the root exists).
                assert f"pid {winner}" in lines[0] or "already holds" in lines[0], lines[0]
        assert sorted(p.name for p in parent.iterdir()) == ["NEW"]
        assert (new / "annotation.csv").read_bytes() == (sample / "annotation.csv").read_bytes()
        for p in (sample / "audio").iterdir():  # the whole root, from one run
            assert (new / "audio" / p.name).read_bytes() == p.read_bytes()
        assert (new / "data_manifest.csv").is_file()
        assert not (new / LOCK_NAME).exists()
