"""Roots and a real server for the listening-study tests.

* :func:`sample_root`: a copy of the embedded sample (10 clips with audio, no
  derived tables);
* :func:`big_root`: the sample's clips copied under new ids (``LU_101`` ..),
  as many as asked, each row its source row with the new id;
* :class:`Server`: ``python -m dnia.cli annotate serve ROOT`` in a
  subprocess on a free port of 127.0.0.1, with its admin link read from
  its output; :meth:`Server.kill` sends SIGKILL;
* :func:`cast_votes`: votes put straight into a root's store;
* :func:`listen_to_end` and :data:`CHROMIUM_ARGS`: what the browser test and
  ``scripts/screenshot_annotate.py`` share (a Playwright page is passed in;
  nothing here imports Playwright).
"""

from __future__ import annotations

import csv
import io
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.request
from pathlib import Path
from typing import Any

from dnia.annotate.store import VoteStore
from tests.synth import REPO

SAMPLE = REPO / "dnia" / "sample"


def sample_root(base: Path) -> Path:
    """A copy of the embedded sample at ``base`` (annotation and audio only)."""
    base.mkdir(parents=True, exist_ok=True)
    shutil.copy2(SAMPLE / "annotation.csv", base / "annotation.csv")
    shutil.copytree(SAMPLE / "audio", base / "audio")
    return base


def big_root(base: Path, n_clips: int = 100) -> Path:
    """A root of ``n_clips`` clips: the sample's rows and audio repeated under new ids."""
    text = (SAMPLE / "annotation.csv").read_text(encoding="utf-8")
    reader = csv.DictReader(io.StringIO(text))
    rows = list(reader)
    out = io.StringIO()
    writer = csv.DictWriter(out, fieldnames=reader.fieldnames or [], lineterminator="\n")
    writer.writeheader()
    (base / "audio").mkdir(parents=True, exist_ok=True)
    for i in range(n_clips):
        src = rows[i % len(rows)]
        kind = src["type"]
        name = f"{kind}_{101 + i:03d}.wav"
        writer.writerow({**src, "audio_name": name})
        _link_or_copy(SAMPLE / "audio" / src["audio_name"], base / "audio" / name)
    (base / "annotation.csv").write_text(out.getvalue(), encoding="utf-8")
    return base


def _link_or_copy(src: Path, dst: Path) -> None:
    try:
        os.link(src, dst)
    except OSError:
        shutil.copy2(src, dst)


def free_port() -> int:
    """A TCP port of 127.0.0.1 nobody listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def dnia(*args: str, check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run ``python -m dnia.cli ARGS`` and return the finished process."""
    return subprocess.run(
        [sys.executable, "-m", "dnia.cli", *args],
        capture_output=True,
        text=True,
        check=check,
        cwd=REPO,
    )


class Server:
    """``dnia annotate serve`` in a subprocess (see the module docstring)."""

    def __init__(self, root: Path, *args: str, port: int | None = None) -> None:
        self.root = root
        self.args = args
        self.port = port or free_port()
        self.base = f"http://127.0.0.1:{self.port}"
        self.admin = ""
        self.proc: subprocess.Popen[str] | None = None

    def start(self, timeout: float = 60.0) -> Server:
        cmd = [sys.executable, "-m", "dnia.cli", "annotate", "serve", str(self.root)]
        cmd += ["--port", str(self.port), *self.args]
        self.proc = subprocess.Popen(
            cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=REPO
        )
        deadline = time.monotonic() + timeout
        assert self.proc.stdout is not None
        while time.monotonic() < deadline:
            line = self.proc.stdout.readline()
            if not line:
                raise RuntimeError(f"the server exited: rc {self.proc.wait()}")
            m = re.search(r"admin page: (\S+)", line)
            if m:
                self.admin = m.group(1)
                break
        self._wait_listening(deadline)
        return self

    def _wait_listening(self, deadline: float) -> None:
        while time.monotonic() < deadline:
            try:
                with urllib.request.urlopen(self.base + "/", timeout=2) as r:
                    if r.status == 200:
                        return
            except OSError:
                time.sleep(0.05)
        raise RuntimeError(f"the server did not answer on {self.base}")

    def kill(self) -> None:
        """SIGKILL, as a crash would."""
        if self.proc and self.proc.poll() is None:
            self.proc.send_signal(signal.SIGKILL)
            self.proc.wait(10)

    def stop(self) -> None:
        if self.proc and self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.kill()

    def __enter__(self) -> Server:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def invite(root: Path, name: str, *extra: str) -> str:
    """Invite ``name`` through the CLI; return the link's token."""
    out = dnia("annotate", "invite", str(root), name, *extra).stdout.strip()
    return out.rsplit("/a/", 1)[1]


def cast_votes(root: Path, plan: dict[str, dict[str, str]], order: str = "ABCDE") -> None:
    """Invite each listener of ``plan`` and cast ``plan[listener][clip] = letter`` in ``root``."""
    store = VoteStore.for_root(root)
    try:
        for name, votes in plan.items():
            person = store.annotator(store.invite(name))
            assert person is not None
            for clip, letter in votes.items():
                store.cast(
                    person.id,
                    clip,
                    letter,
                    shown_order=order,
                    listened_s=3.25,
                    seconds_to_vote=4.5,
                    settings={"votes_per_clip": 20},
                )
    finally:
        store.close()


#: Chromium's flags: no sandbox (containers), no GPU, nothing fetched, audio may start unprompted.
CHROMIUM_ARGS = [
    "--no-sandbox",
    "--disable-gpu",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--autoplay-policy=no-user-gesture-required",
]

#: JavaScript: whether every option button of a clip page is enabled.
ALL_ENABLED = "() => [...document.querySelectorAll('button.option')].every(b => !b.disabled)"


def listen_to_end(page: Any, timeout_ms: float = 20_000) -> None:
    """Play the clip muted, seek near its end while it plays, wait for the options to unlock.

    (A seek while paused fires no ``ended``, so the seek comes after ``play()``.)
    """
    page.wait_for_function(
        "() => { const p = document.getElementById('player');"
        " return p.readyState >= 1 && isFinite(p.duration); }",
        timeout=timeout_ms,
    )
    page.evaluate(
        "async () => { const p = document.getElementById('player'); p.muted = true;"
        " await p.play(); p.currentTime = p.duration - 0.3; }"
    )
    page.wait_for_function(ALL_ENABLED, timeout=timeout_ms)
