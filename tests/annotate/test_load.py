"""20 listeners voting at once through a real server that is killed (SIGKILL) and restarted.

Every vote the server acknowledged (HTTP 200) must be in ``dnia annotate
export`` afterwards with its letter, the last acknowledged one where a
listener changed their answer; votes sent twice (a retry) stay one row; the
CSV holds exactly the acknowledged (clip, listener) pairs.
"""

from __future__ import annotations

import csv
import json
import random
import re
import threading
import time
from collections import Counter
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import pytest

from dnia.annotate.store import VoteStore
from tests.annotate.study_roots import Server, big_root, dnia

N_CLIPS = 100
N_LISTENERS = 20
#: Acknowledged vote POSTs (all listeners together) after which the server is killed.
KILL_AFTER = 600
#: Seconds a request is retried (connection refused, reset, 503) before the test fails.
GIVE_UP_S = 30.0
LETTERS = "ABCDE"
CLIP_DATA = re.compile(r'<script type="application/json" id="clip-data">(.*?)</script>', re.S)


@dataclass
class Shared:
    """What the listener threads and the main thread share."""

    acked: int = 0
    retries: int = 0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def add(self, acked: int = 0, retries: int = 0) -> None:
        with self.lock:
            self.acked += acked
            self.retries += retries


def request(
    client: httpx.Client, shared: Shared, method: str, url: str, **kw: object
) -> httpx.Response:
    """``method url``, retried while the server is down or answers 503 (at most :data:`GIVE_UP_S`)."""
    deadline = time.monotonic() + GIVE_UP_S
    while True:
        try:
            response = client.request(method, url, **kw)  # type: ignore[arg-type]
            if response.status_code != 503:
                return response
            why = f"503 {response.text[:200]}"
        except httpx.TransportError as exc:
            why = f"{type(exc).__name__}: {exc}"
        shared.add(retries=1)
        if time.monotonic() > deadline:
            raise AssertionError(f"{method} {url}: no answer for {GIVE_UP_S:.0f} s ({why})")
        time.sleep(0.1)


def post_vote(
    client: httpx.Client, shared: Shared, token: str, data: dict, letter: str
) -> httpx.Response:
    body = {"clip_id": data["clip_id"], "choice": letter, "listened_s": 3.0, "seconds_to_vote": 4.0}
    headers = {"Content-Type": "application/json", "X-DNIA-Form": data["form_token"]}
    return request(
        client, shared, "POST", f"/a/{token}/vote", content=json.dumps(body), headers=headers
    )


def listener(base: str, name: str, token: str, seed: int, shared: Shared) -> dict[str, str]:
    """Vote on every clip (bounded loop); return clip -> the last acknowledged letter."""
    rng = random.Random(seed)
    acked: dict[str, str] = {}
    with httpx.Client(base_url=base, timeout=10.0, follow_redirects=True) as client:
        for _ in range(3 * N_CLIPS):
            page = request(client, shared, "GET", f"/a/{token}/next")
            assert page.status_code == 200, f"{name}: next -> {page.status_code} {page.text[:200]}"
            if page.url.path.endswith("/done"):
                break
            found = CLIP_DATA.search(page.text)
            assert found, f"{name}: no clip-data block on {page.url}"
            data = json.loads(found.group(1))
            letters = [rng.choice(LETTERS)]
            draw = rng.random()
            if draw < 0.15:  # a retry: the same clip, the same letter
                letters.append(letters[0])
            elif draw < 0.25:  # a changed answer: the same clip, another letter
                letters.append(rng.choice([x for x in LETTERS if x != letters[0]]))
            for letter in letters:
                r = post_vote(client, shared, token, data, letter)
                assert r.status_code == 200, (
                    f"{name}: vote {data['clip_id']} -> {r.status_code} {r.text[:200]}"
                )
                assert r.json()["ok"] is True
                acked[data["clip_id"]] = letter
                shared.add(acked=1)
    return acked


@pytest.mark.slow
def test_every_acknowledged_vote_survives_sigkill(tmp_path: Path) -> None:
    root = big_root(tmp_path / "root", N_CLIPS)
    store = VoteStore.for_root(root)
    try:
        tokens = {f"listener{i:02d}": store.invite(f"listener{i:02d}") for i in range(N_LISTENERS)}
    finally:
        store.close()
    shared = Shared()
    server = Server(root, "--time-limit-s", "0", "--votes-per-clip", "0")
    with server, ThreadPoolExecutor(N_LISTENERS) as pool:
        futures = {
            name: pool.submit(listener, server.base, name, token, seed, shared)
            for seed, (name, token) in enumerate(tokens.items())
        }
        deadline = time.monotonic() + 240
        while shared.acked < KILL_AFTER and not any(f.done() for f in futures.values()):
            assert time.monotonic() < deadline, f"only {shared.acked} votes in 240 s"
            time.sleep(0.02)
        killed_at = shared.acked
        running = sum(not f.done() for f in futures.values())
        old = server.proc
        server.kill()
        if old is not None and old.stdout is not None:
            old.stdout.close()
        server.start()
        acked = {name: f.result() for name, f in futures.items()}
    assert killed_at >= KILL_AFTER
    assert running == N_LISTENERS, "a listener had finished before the kill"
    assert shared.retries > 0, "no request failed: the kill did not interrupt any listener"

    out = tmp_path / "votes.csv"
    dnia("annotate", "export", str(root), "--out", str(out))
    with out.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    pairs = Counter((r["clip_id"], r["annotator"]) for r in rows)
    assert [p for p, n in pairs.items() if n > 1] == []
    expected = {(clip, name): letter for name, got in acked.items() for clip, letter in got.items()}
    assert len(expected) == N_CLIPS * N_LISTENERS
    exported = {(r["clip_id"], r["annotator"]): r["choice"] for r in rows}
    assert set(exported) == set(expected)
    wrong = {p: (exported[p], want) for p, want in expected.items() if exported[p] != want}
    assert wrong == {}
