"""The study server answers every request 4xx, never 500, against a real server on 127.0.0.1.

Issue 26, item 6: a POST body nested deeper than the JSON parser goes (under
the size cap) gave a ``RecursionError``; a clip deleted, or swapped for a
FIFO, while the server ran gave a 500 and a traceback, or hung the request.
Each refusal is also one log line on the server's stderr, and the server
goes on serving.
"""

from __future__ import annotations

import json
import os
import re
import shutil
from pathlib import Path

import httpx
import pytest

from dnia.annotate.web import MAX_BODY, MAX_DEPTH
from tests.annotate.study_roots import Server, invite, sample_root

CLIP_DATA = re.compile(r'<script type="application/json" id="clip-data">(.*?)</script>', re.S)


def served_clip(client: httpx.Client, base: str, token: str) -> dict[str, object]:
    """The clip-data of the clip the server serves ``token`` now."""
    r = client.get(f"{base}/a/{token}/next", follow_redirects=True)
    assert r.status_code == 200, r.text
    m = CLIP_DATA.search(r.text)
    assert m, r.text[:300]
    return json.loads(m.group(1))


def post(client: httpx.Client, base: str, data: dict[str, object], body: bytes) -> httpx.Response:
    return client.post(
        f"{base}{data['vote_url']}",
        content=body,
        headers={"Content-Type": "application/json", "X-DNIA-Form": str(data["form_token"])},
    )


def finished_output(server: Server) -> str:
    """Stop ``server`` and return everything it printed."""
    server.stop()
    assert server.proc is not None and server.proc.stdout is not None
    return server.proc.stdout.read()


@pytest.fixture
def study(tmp_path: Path) -> tuple[Path, str]:
    root = sample_root(tmp_path / "root")
    return root, invite(root, "alice")


@pytest.mark.parametrize(
    "body",
    [
        b"[" * (MAX_BODY - 10),  # unclosed: the parser recursed before it saw the end
        b"[" * 3000 + b"]" * 1000,
        b'{"clip_id": ' + b'{"a":' * 600 + b"1" + b"}" * 600 + b"}",
        b'{"choice": "A", "x": ' + b"[" * (MAX_DEPTH + 1) + b"]" * (MAX_DEPTH + 1) + b"}",
    ],
    ids=["open-arrays", "closed-arrays", "nested-objects", "just-too-deep"],
)
def test_a_deeply_nested_body_under_the_cap_is_400(study: tuple[Path, str], body: bytes) -> None:
    root, token = study
    assert len(body) <= MAX_BODY
    with Server(root, "--time-limit-s", "0") as server, httpx.Client(timeout=10) as client:
        data = served_clip(client, server.base, token)
        r = post(client, server.base, data, body)
        assert r.status_code == 400, r.text
        assert "deeper than" in r.json()["error"]
        # Brackets inside strings do not count; the server still takes a real vote.
        vote = {"clip_id": data["clip_id"], "choice": "B", "listened_s": 1.0, "note": "[[[[[[[[[[["}
        assert post(client, server.base, data, json.dumps(vote).encode()).status_code == 200
    out = finished_output(server)
    assert "Traceback" not in out and "RecursionError" not in out


def _swap(path: Path, kind: str, outside: Path) -> None:
    """Put ``kind`` where the clip file ``path`` was (it is removed first)."""
    path.unlink()
    if kind == "fifo":
        os.mkfifo(path)
    elif kind == "folder":
        path.mkdir()
    elif kind == "link":
        path.symlink_to(outside)
    elif kind == "dangling-link":
        path.symlink_to(outside.parent / "no-such-file.wav")


@pytest.mark.parametrize(
    ("kind", "status", "words"),
    [
        ("deleted", 404, "was deleted"),
        ("fifo", 409, "FIFO"),
        ("folder", 409, "a folder"),
        ("link", 409, "symbolic link"),
        ("dangling-link", 409, "symbolic link"),
    ],
)
def test_a_clip_deleted_or_swapped_while_serving_is_4xx_with_one_log_line(
    study: tuple[Path, str], tmp_path: Path, kind: str, status: int, words: str
) -> None:
    root, token = study
    secret = tmp_path / "secret.wav"
    secret.write_bytes(b"RIFF-not-for-listeners")
    with Server(root, "--time-limit-s", "0") as server, httpx.Client(timeout=10) as client:
        data = served_clip(client, server.base, token)
        clip = str(data["clip_id"])
        url = f"{server.base}/a/{token}/audio/{clip}"
        first = client.get(url)
        assert first.status_code == 200 and first.content[:4] == b"RIFF"
        path = next((root / "audio").glob(f"{clip}.*"))
        kept = tmp_path / "kept.wav"
        shutil.copy2(path, kept)
        _swap(path, kind, secret)
        for method in ("GET", "HEAD"):
            r = client.request(method, url, headers={"Range": "bytes=0-99"})
            assert r.status_code == status, (method, r.status_code, r.text[:200])
            assert b"not-for-listeners" not in r.content
        assert words in client.get(url).text
        # The rest of the study goes on; the clip is served again once its file is back.
        assert client.get(f"{server.base}/a/{token}/c/{clip}").status_code == 200
        if path.is_dir() and not path.is_symlink():
            path.rmdir()
        else:
            path.unlink(missing_ok=True)
        shutil.copy2(kept, path)
        again = client.get(url, headers={"Range": "bytes=0-3"})
        assert again.status_code == 206 and again.content == b"RIFF"
    out = finished_output(server)
    assert "Traceback" not in out
    logged = [line for line in out.splitlines() if clip in line and f"answered {status}" in line]
    assert len(logged) == 3, out  # one line per refused request (GET, HEAD, GET)
    assert token not in out  # the listener's secret link is not logged
