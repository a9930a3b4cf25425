"""Faults a user meets: unwritable or full output, a worker killed by the OOM killer, a FIFO clip.

Each is one line naming the path or clip, a non-zero exit code, no traceback,
nothing half-written, and a re-run finishes the job.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from tests.safety.conftest import dnia, one_line_error, tree
from tests.synth import annotation_csv, row, speech_like, write_audio

SETPRIV = shutil.which("setpriv")
#: As root the kernel ignores file modes; dropping these capabilities makes them count.
NO_OVERRIDE = [SETPRIV or "setpriv", "--bounding-set=-dac_override,-dac_read_search", "--"]


def _as_user(args: list[str]) -> list[str]:
    """``args`` run so that file modes apply (root drops its override with setpriv)."""
    cli = [sys.executable, "-m", "dnia.cli", *args]
    if os.geteuid() == 0:
        if SETPRIV is None:
            pytest.skip("running as root and setpriv (util-linux) is absent: modes do not apply")
        return [*NO_OVERRIDE, *cli]
    return cli


def _run(argv: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=300, **kw)


UNWRITABLE = [
    (["validate", "ROOT", "-j", "1", "--json", "RO/report.json"], "RO/report.json"),
    (["manifest", "ROOT", "-j", "1", "--out", "RO/manifest.csv"], "RO/manifest.csv"),
    (["split", "ROROOT"], "ROROOT"),
    (["manifest", "ROROOT", "-j", "1"], "ROROOT"),
    (["precompute-cues", "ROROOT", "-j", "1"], "ROROOT"),
    (["export", "ROOT", "--format", "hf", "--out", "RO/hf"], "RO/hf"),
    (["export", "ROOT", "--format", "csv", "--out", "RO/csv"], "RO/csv"),
    (["eval", "ROOT", "--model", "baseline:always-A", "--out", "RO/eval"], "RO/eval"),
    (["normalise", "ROOT", "-j", "1", "--out", "RO/norm"], "RO/norm"),
    (["plot", "ROOT", "LU_001", "-o", "RO/plot.png"], "RO/plot.png"),
]


@pytest.mark.parametrize(
    "args,named", UNWRITABLE, ids=lambda a: " ".join(a) if isinstance(a, list) else ""
)
def test_unwritable_output_is_one_line_exit_2(root: Path, tmp_path: Path, args, named) -> None:
    ro = tmp_path / "RO"
    ro.mkdir()
    ro_root = tmp_path / "ROROOT"
    shutil.copytree(root, ro_root)
    for folder in (ro, ro_root):
        folder.chmod(0o555)
    try:
        before = tree(ro_root)
        subst = {"ROROOT": str(ro_root), "ROOT": str(root), "RO": str(ro)}
        argv = []
        for a in args:
            for k, v in subst.items():
                if a == k or a.startswith(k + "/"):
                    a = v + a[len(k) :]
                    break
            argv.append(a)
        proc = _run(_as_user(argv))
        where = named
        for k, v in subst.items():
            if where == k or where.startswith(k + "/"):
                where = v + where[len(k) :]
                break
        line = one_line_error(proc)
        assert where in line and ("permission denied" in line.lower() or "read-only" in line), line
        assert list(ro.iterdir()) == []
        assert tree(ro_root) == before
    finally:
        for folder in (ro, ro_root):
            folder.chmod(0o755)


@pytest.fixture
def tiny_disk(tmp_path: Path):
    """A 32 KiB tmpfs (needs root and mount permission; skips otherwise)."""
    mnt = tmp_path / "disk"
    mnt.mkdir()
    proc = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=32k", "tmpfs", str(mnt)],
        capture_output=True,
        text=True,
    )
    if proc.returncode != 0:
        pytest.skip(f"cannot mount a small tmpfs to fill ({proc.stderr.strip() or 'not root'})")
    try:
        yield mnt
    finally:
        subprocess.run(["umount", "-l", str(mnt)], capture_output=True)


@pytest.mark.parametrize(
    "args",
    [
        ["export", "ROOT", "--format", "hf", "--out", "DISK/hf"],
        ["export", "ROOT", "--format", "csv", "--out", "DISK/csv"],
        ["normalise", "ROOT", "-j", "1", "--out", "DISK/norm"],
        ["eval", "ROOT", "--model", "baseline:always-A", "--out", "DISK/eval"],
    ],
    ids=lambda a: " ".join(a[:4]),
)
def test_a_full_disk_is_one_line_naming_the_file(root: Path, tiny_disk: Path, args) -> None:
    argv = [a.replace("ROOT", str(root)).replace("DISK", str(tiny_disk)) for a in args]
    proc = dnia(*argv)
    line = one_line_error(proc, "no space left on the device writing", str(tiny_disk))
    assert "the output" not in line


# --- a worker killed under -j 2 ---------------------------------------------------------------


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            with contextlib.suppress(OSError, IndexError, ValueError):
                stat = (d / "stat").read_text()
                if int(stat.rsplit(")", 1)[1].split()[1]) == pid:
                    out.append(int(d.name))
    return out


def _cpu_s(pid: int) -> float:
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _long_clip_root(base: Path, long_format: str) -> Path:
    """LU_001 takes a worker about a second (a 4-minute clip), LU_002..LU_004 milliseconds.

    ``long_format`` is ``"wav"`` (slow under ``normalise --true-peak``) or
    ``"ogg"`` (Vorbis: slow to decode, for the commands that only measure).
    """
    names = ["LU_001", "LU_002", "LU_003", "LU_004"]
    audio = [f"LU_001.{long_format}"] + [f"{n}.wav" for n in names[1:]]
    rows = [row(n, audio_name=a, type_="LU") for n, a in zip(names, audio)]
    base.mkdir(parents=True)
    (base / "annotation.csv").write_bytes(annotation_csv(rows))
    for i, a in enumerate(audio):
        x = np.asarray(speech_like(240.0 if i == 0 else 2.0, 16000, peak_dbfs=-9.0, seed=i))
        path = base / "audio" / a
        path.parent.mkdir(exist_ok=True)
        if a.endswith(".ogg"):
            # Written in blocks: libsndfile's Vorbis encoder crashes on one long write.
            with sf.SoundFile(str(path), "w", 16000, 1, format="OGG", subtype="VORBIS") as fh:
                for k in range(0, len(x), 16000):
                    fh.write(x[k : k + 16000])
        else:
            write_audio(path, x, 16000, "PCM_16")
    return base


@pytest.fixture(scope="module")
def long_clip_roots(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    base = tmp_path_factory.mktemp("kill")
    return {fmt: _long_clip_root(base / fmt, fmt) for fmt in ("wav", "ogg")}


def _kill_busy_worker(proc: subprocess.Popen, min_cpu_s: float) -> bool:
    """SIGKILL the busiest worker of ``proc`` once one has used ``min_cpu_s`` of CPU."""
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        use = {child: _cpu_s(child) for child in _children(proc.pid)}
        if use and max(use.values()) >= min_cpu_s:
            os.kill(max(use, key=use.get), signal.SIGKILL)
            return True
        time.sleep(0.002)
    return False


def _kill_the_only_busy_worker(proc: subprocess.Popen, window_s: float = 0.4) -> bool:
    """SIGKILL a worker of ``proc`` at a moment when it alone is working.

    Every worker is busy at first (imports, the short clips); once the
    others have run out of work and sit idle for ``window_s``, the one still
    burning CPU holds the long clip.
    """
    deadline = time.monotonic() + 120
    while time.monotonic() < deadline and proc.poll() is None:
        before = {child: _cpu_s(child) for child in _children(proc.pid)}
        time.sleep(window_s)
        grew = {c: _cpu_s(c) - t for c, t in before.items() if c in _children(proc.pid)}
        busy = [c for c, d in grew.items() if d >= window_s / 2]
        idle = [c for c, d in grew.items() if d <= 0.02]
        if len(grew) >= 2 and len(busy) == 1 and len(idle) == len(grew) - 1:
            os.kill(busy[0], signal.SIGKILL)
            return True
    return False


#: (command, the long clip's format, CPU seconds before the kill, whether LU_001 must be named).
#: Under ``normalise --true-peak`` LU_001 keeps its worker busy for seconds after the other
#: worker has finished the short clips, so the worker killed while it alone works is
#: LU_001's and the message must name it.  The other
#: commands only measure (a fraction of a second per clip): there the worker is killed at
#: once and the message must name one of the clips it held.
KILLED = [
    (["normalise", "ROOT", "--out", "OUT", "--true-peak", "-j", "2"], "wav", 1.0, True),
    (["validate", "ROOT", "-j", "2"], "ogg", 0.02, False),
    (["manifest", "ROOT", "-j", "2", "--out", "OUT.csv"], "ogg", 0.02, False),
    (["export", "ROOT", "--format", "jsonl", "--out", "OUT", "-j", "2"], "ogg", 0.02, False),
]


@pytest.mark.slow
@pytest.mark.parametrize(
    "args,long_format,min_cpu_s,exact", KILLED, ids=lambda a: a[0] if isinstance(a, list) else ""
)
def test_a_killed_worker_names_its_clip_and_a_rerun_finishes(
    long_clip_roots: dict[str, Path],
    tmp_path: Path,
    monkeypatch: pytest.MonkeyPatch,
    args,
    long_format: str,
    min_cpu_s: float,
    exact: bool,
) -> None:
    root = tmp_path / "ROOT"
    shutil.copytree(long_clip_roots[long_format], root)
    out = tmp_path / "out"
    argv = [a.replace("ROOT", str(root)).replace("OUT", str(out)) for a in args]
    cmd = [sys.executable, "-m", "dnia.cli", *argv]
    for attempt in range(5):
        # The loader remembers measured facts: each attempt starts with an empty cache.
        monkeypatch.setenv("DNIA_CACHE_DIR", str(tmp_path / f"cache{attempt}"))
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        killed = _kill_the_only_busy_worker(proc) if exact else _kill_busy_worker(proc, min_cpu_s)
        stdout, stderr = proc.communicate(timeout=300)
        if killed and proc.returncode != 0:
            break
        shutil.rmtree(out, ignore_errors=True)
    else:
        pytest.fail(f"no worker was killed mid-run in 5 attempts: {stdout} {stderr}")
    assert "Traceback" not in stderr, stderr
    lines = stderr.strip().splitlines()
    assert len(lines) == 1 and "died (signal SIGKILL" in lines[0], stderr
    assert "running the same command again finishes the rest" in lines[0]
    named = set(re.findall(r"LU_00\d", lines[0].split("died")[0]))
    clips = {"LU_001", "LU_002", "LU_003", "LU_004"}
    assert named == {"LU_001"} if exact else named and named <= clips, lines[0]
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=300)
    assert again.returncode in (0, 1) and "Traceback" not in again.stderr, again.stderr


# --- a FIFO named like a clip ------------------------------------------------------------------


@pytest.mark.parametrize(
    "mode", [["--out", "OUT"], ["--in-place"], ["--dry-run"]], ids=lambda m: m[0]
)
def test_a_fifo_named_like_a_clip_is_reported_not_opened(root: Path, tmp_path: Path, mode) -> None:
    fifo = root / "audio" / "LU_002.wav"
    fifo.unlink()
    os.mkfifo(fifo)
    argv = [a.replace("OUT", str(tmp_path / "out")) for a in mode]
    proc = dnia("normalise", str(root), *argv, "-j", "1", timeout=60)
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    assert "LU_002" in proc.stdout and "FIFO" in proc.stdout, proc.stdout
    assert "Traceback" not in proc.stderr
    assert fifo.is_fifo()
