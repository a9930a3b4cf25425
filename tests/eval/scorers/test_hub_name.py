"""A mistyped ``hf:`` name asks the Hub once, with a short timeout, then fails naming the
folder looked for and the Hub id.

The Hub is a real HTTP server on 127.0.0.1 (``HF_ENDPOINT``) that counts the
requests and answers 404 ``RepoNotFound``, at once or after a delay longer
than :data:`dnia.eval.scorers.hf.models.HUB_TIMEOUT_S` and shorter than huggingface_hub's
own 10 s timeouts (so only the short timeout gives up before the answer).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import pytest

from dnia.eval.scorers.hf.models import HUB_TIMEOUT_S
from dnia.paths import sample_root
from tests.synth import REPO

NAME = "nobody/no-such-model"

pytestmark = pytest.mark.slow  # each test starts dnia eval (torch, transformers) in a subprocess


class FakeHub:
    """A Hub that has no models: every GET or HEAD is a 404 ``RepoNotFound``."""

    def __init__(self, delay_s: float = 0.0) -> None:
        self.delay_s = delay_s
        self.paths: list[str] = []
        hub = self

        class Handler(BaseHTTPRequestHandler):
            def _answer(self) -> None:
                hub.paths.append(self.path)
                time.sleep(hub.delay_s)
                body = json.dumps({"error": "Repository Not Found"}).encode()
                try:
                    self.send_response(404)
                    self.send_header("X-Error-Code", "RepoNotFound")
                    self.send_header("X-Error-Message", "Repository Not Found")
                    self.send_header("Content-Type", "application/json")
                    self.send_header("Content-Length", str(len(body)))
                    self.end_headers()
                    if self.command != "HEAD":
                        self.wfile.write(body)
                except OSError:
                    pass  # the client gave up first

            do_GET = do_HEAD = _answer

            def log_message(self, *args) -> None:
                pass

        self.server = ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.server.daemon_threads = True
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}"

    def __enter__(self) -> FakeHub:
        threading.Thread(target=self.server.serve_forever, daemon=True).start()
        return self

    def __exit__(self, *exc) -> None:
        self.server.shutdown()
        self.server.server_close()


def dnia_eval(tmp_path: Path, hub: FakeHub, *, offline: bool = False):
    env = {
        k: v for k, v in os.environ.items() if k not in ("HF_HUB_OFFLINE", "TRANSFORMERS_OFFLINE")
    }
    env.update(HF_ENDPOINT=hub.url, HF_HOME=str(tmp_path / "hf-home"), OMP_NUM_THREADS="1")
    env.pop("HF_TOKEN", None)
    if offline:
        env["HF_HUB_OFFLINE"] = "1"
    cmd = [
        sys.executable, "-m", "dnia.cli", "eval", str(sample_root()), "--model", f"hf:{NAME}",
        "--out", str(tmp_path / "out"), "--no-report", "--no-progress",
    ]  # fmt: skip
    (tmp_path / "work").mkdir(exist_ok=True)
    env["PYTHONPATH"] = str(REPO)
    return subprocess.run(
        cmd, cwd=tmp_path / "work", env=env, capture_output=True, text=True, timeout=300
    )


@pytest.fixture(autouse=True)
def _needs_transformers():
    pytest.importorskip("transformers", reason="the hf: backend needs transformers")


def test_a_name_the_hub_lacks_is_one_request_and_one_line(tmp_path):
    with FakeHub() as hub:
        proc = dnia_eval(tmp_path, hub)
    assert proc.returncode == 2, proc.stderr
    assert hub.paths == [f"/api/models/{NAME}"]
    assert proc.stderr.strip().splitlines() == [
        f"dnia: error: hf:{NAME}: no model folder {tmp_path / 'work' / NAME}, and the Hugging "
        f"Face Hub ({hub.url}) has no model {NAME}"
    ]
    assert not (tmp_path / "out" / "results").exists()


def test_a_hub_that_does_not_answer_is_given_the_short_timeout_once(tmp_path):
    # The Hub answers only after HUB_TIMEOUT_S + 3 s (still within huggingface_hub's
    # default 10 s): a request with the short timeout gives up first, and is not retried.
    assert HUB_TIMEOUT_S + 3 < 10
    with FakeHub(delay_s=HUB_TIMEOUT_S + 3) as hub:
        proc = dnia_eval(tmp_path, hub)
    assert proc.returncode == 2, proc.stderr
    assert hub.paths == [f"/api/models/{NAME}"]
    (line,) = proc.stderr.strip().splitlines()
    assert line.startswith(f"dnia: error: hf:{NAME}: no model folder {tmp_path / 'work' / NAME}")
    assert f"({hub.url}) did not answer for the model {NAME} within {HUB_TIMEOUT_S:g} s" in line


def test_offline_the_hub_is_not_asked(tmp_path):
    with FakeHub() as hub:
        proc = dnia_eval(tmp_path, hub, offline=True)
    assert proc.returncode == 2, proc.stderr
    assert hub.paths == []
    assert proc.stderr.strip().splitlines() == [
        f"dnia: error: hf:{NAME}: no model folder {tmp_path / 'work' / NAME}, and the Hugging "
        f"Face Hub model {NAME} is not in the local cache (HF_HUB_OFFLINE=1: the Hub is not "
        "asked)"
    ]


@pytest.mark.parametrize("backend", ["hf", "hf-audio"])
def test_a_mistyped_name_fails_before_torch_and_transformers_load(backend):
    """The name is resolved first: its refusal comes without importing torch (about 20 s of
    a mistyped name's cost before)."""
    code = (
        "import sys\n"
        "from dnia.errors import DniaError\n"
        "from dnia.eval.scorers import load_scorer\n"
        "try:\n"
        f"    load_scorer('{backend}:{NAME}')\n"
        "except DniaError as exc:\n"
        "    print(exc)\n"
        "print('torch' in sys.modules, 'transformers' in sys.modules)\n"
    )
    env = {**os.environ, "HF_HUB_OFFLINE": "1"}
    out = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=REPO, check=True
    ).stdout.splitlines()
    assert NAME in out[0] and "not in the local cache" in out[0]
    assert out[-1] == "False False"
