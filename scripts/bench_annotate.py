"""Benchmark ``dnia annotate serve``: votes per second and vote latency with 20 listeners.

Measures, in one run, on temporary roots of ``--clips`` clips (the embedded
sample's clips copied under new ids) with ``--listeners`` invited listeners
and ``--votes-per-clip 0 --time-limit-s 0``, each listener a client process
of its own (httpx) looping over ``GET /a/TOKEN/next`` (followed to the clip
page) then ``POST /a/TOKEN/vote`` for ``--seconds`` s:

1. the app as shipped (SQLite in WAL mode, ``synchronous=FULL``, one
   uvicorn process), **saturated**: no pause between votes, so every
   listener always has a request in flight; this gives the votes per second
   one server process sustains, and latencies that are mostly the queue of
   20 requests;
2. the obvious alternative under the same saturated load: the same app where
   each vote is a plain SQLite commit without WAL (``journal_mode=DELETE``,
   ``synchronous=FULL``; the server is started with a ``sitecustomize`` on
   ``PYTHONPATH`` that swaps the store's connection pragmas), and for scale a
   raw ``sqlite3`` INSERT + COMMIT loop of ``--listeners`` threads in WAL and
   in DELETE mode;
3. the app as shipped at **study pace**: each listener thinks a random
   0.5-1.5 x ``--pause-s`` s (default 2 s, ten times faster than people
   who hear a 20 s clip before they vote) between votes; the p99 latency of
   a vote here is the study's goal (under 50 ms: a study never waits on the
   server);
4. ``dnia.annotate.admin.study_stats`` (with the Dawid-Skene reliability) on
   ``--listeners`` x ``--clips`` votes put in a store with ``VoteStore.cast``.

Prints a table, the goal, and the ratio WAL / DELETE of the saturated votes
per second last.  Timings on a shared machine are noisy; the clients share
its cores with the server.

Usage::

    .venv/bin/python scripts/bench_annotate.py               # 500 clips, 20 listeners, 20 s per run
    .venv/bin/python scripts/bench_annotate.py --seconds 5   # a quick run
"""

from __future__ import annotations

import argparse
import json
import os
import random
import re
import sqlite3
import statistics
import sys
import tempfile
import threading
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import dnia.annotate.store as store_module  # noqa: E402
from dnia.annotate.admin import study_stats  # noqa: E402
from dnia.annotate.store import VoteStore  # noqa: E402
from dnia.root import open_root  # noqa: E402
from tests.annotate.study_roots import Server, big_root  # noqa: E402

CLIP_DATA = re.compile(r'<script type="application/json" id="clip-data">(.*?)</script>', re.S)
SERVE_ARGS = ("--votes-per-clip", "0", "--time-limit-s", "0")

#: Loaded by the alternative's server (``PYTHONPATH``): the store's connections without WAL.
SITECUSTOMIZE = '''\
"""bench_annotate.py: the vote store's SQLite connections in journal_mode=DELETE."""
import dnia.annotate.store as _store


def _delete_journal(dbapi_connection, _record):
    cur = dbapi_connection.cursor()
    cur.execute("PRAGMA journal_mode=DELETE")
    cur.execute("PRAGMA synchronous=FULL")
    cur.execute("PRAGMA foreign_keys=ON")
    cur.execute("PRAGMA busy_timeout=30000")
    cur.close()


_store._on_sqlite_connect = _delete_journal
'''


def delete_journal(dbapi_connection: Any, _record: Any) -> None:
    """The pragmas of :data:`SITECUSTOMIZE`, for this process's own store (the invites)."""
    cur = dbapi_connection.cursor()
    for pragma in ("journal_mode=DELETE", "synchronous=FULL", "foreign_keys=ON"):
        cur.execute(f"PRAGMA {pragma}")
    cur.execute("PRAGMA busy_timeout=30000")
    cur.close()


@dataclass
class Load:
    """What the client threads measured (latencies in seconds)."""

    votes: int = 0
    failed: int = 0
    vote_s: list[float] = field(default_factory=list)
    page_s: list[float] = field(default_factory=list)
    elapsed_s: float = 0.0
    lock: threading.Lock = field(default_factory=threading.Lock)

    def merge(self, votes: int, failed: int, vote_s: list[float], page_s: list[float]) -> None:
        with self.lock:
            self.votes += votes
            self.failed += failed
            self.vote_s += vote_s
            self.page_s += page_s


def pct(values: list[float], q: float) -> float:
    """The ``q``-th percentile of ``values`` in milliseconds (nan when empty)."""
    if len(values) < 2:
        return values[0] * 1e3 if values else float("nan")
    return statistics.quantiles(values, n=100, method="inclusive")[round(q) - 1] * 1e3


def invite_all(root: Path, n: int) -> list[str]:
    """Invite ``n`` listeners into ``root``'s store; their tokens."""
    store = VoteStore.for_root(root)
    try:
        return [store.invite(f"listener{i:02d}") for i in range(n)]
    finally:
        store.close()


def one_listener(
    base: str, token: str, seed: int, until: float, pause_s: float
) -> tuple[int, int, list[float], list[float]]:
    """Next page, vote, think, repeat until ``until`` (``time.time()`` s, shared by processes).

    The think time after each vote is uniform in ``[0.5, 1.5] * pause_s`` and
    the first request waits a random part of ``pause_s``, so listeners do not
    march in step.  Returns (votes, failed requests, vote latencies, page latencies).
    """
    rng = random.Random(seed)
    if pause_s:
        time.sleep(rng.uniform(0, pause_s))
    votes = failed = 0
    vote_s: list[float] = []
    page_s: list[float] = []
    with httpx.Client(base_url=base, timeout=30.0, follow_redirects=True) as client:
        while time.time() < until:
            t0 = time.perf_counter()
            page = client.get(f"/a/{token}/next")
            t1 = time.perf_counter()
            found = CLIP_DATA.search(page.text) if page.status_code == 200 else None
            if found is None:  # done, or refused
                failed += page.status_code != 200
                break
            page_s.append(t1 - t0)
            data = json.loads(found.group(1))
            body = {"clip_id": data["clip_id"], "choice": rng.choice("ABCDE"), "listened_s": 3.0}
            headers = {"Content-Type": "application/json", "X-DNIA-Form": data["form_token"]}
            t2 = time.perf_counter()
            r = client.post(data["vote_url"], content=json.dumps(body), headers=headers)
            vote_s.append(time.perf_counter() - t2)
            if r.status_code == 200:
                votes += 1
            else:
                failed += 1
            if pause_s:
                time.sleep(rng.uniform(0.5, 1.5) * pause_s)
    return votes, failed, vote_s, page_s


def _warm(_: int) -> None:
    """Start a client process before the clock runs."""


def drive(
    root: Path, tokens: list[str], seconds: float, pause_s: float, env: dict[str, str]
) -> Load:
    """Serve ``root`` (with ``env`` added to the server's environment) under the load."""
    saved = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        server = Server(root, *SERVE_ARGS).start()
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
    load = Load()
    try:
        # One client process per listener: threads of one process would queue on its GIL
        # and count that wait as the server's.
        with ProcessPoolExecutor(len(tokens)) as pool:
            list(pool.map(_warm, range(len(tokens))))
            start = time.time()
            until = start + seconds
            jobs = [
                pool.submit(one_listener, server.base, t, i, until, pause_s)
                for i, t in enumerate(tokens)
            ]
            for job in jobs:
                load.merge(*job.result())
        load.elapsed_s = time.time() - start
    finally:
        server.stop()
    return load


def journal_mode(db: Path) -> str:
    """The journal mode a database file is in now."""
    con = sqlite3.connect(db)
    try:
        return str(con.execute("PRAGMA journal_mode").fetchone()[0])
    finally:
        con.close()


def raw_inserts(folder: Path, mode: str, threads: int, per_thread: int) -> float:
    """Rows per second of ``threads`` threads each doing INSERT + COMMIT ``per_thread`` times."""
    db = folder / f"raw_{mode.lower()}.sqlite"
    con = sqlite3.connect(db)
    con.execute(f"PRAGMA journal_mode={mode}")
    con.execute("CREATE TABLE votes (who INTEGER, clip TEXT, choice TEXT, PRIMARY KEY (who, clip))")
    con.close()

    def work(who: int) -> None:
        c = sqlite3.connect(db, timeout=60, isolation_level=None)
        c.execute("PRAGMA synchronous=FULL")
        for i in range(per_thread):
            c.execute("BEGIN IMMEDIATE")
            c.execute(
                "INSERT INTO votes VALUES (?, ?, ?) ON CONFLICT DO UPDATE SET choice=excluded.choice",
                (who, f"LU_{i:04d}", "A"),
            )
            c.execute("COMMIT")
        c.close()

    start = time.perf_counter()
    with ThreadPoolExecutor(threads) as pool:
        list(pool.map(work, range(threads)))
    return threads * per_thread / (time.perf_counter() - start)


def timed(fn: Callable[[], Any]) -> tuple[float, Any]:
    start = time.perf_counter()
    out = fn()
    return time.perf_counter() - start, out


def stats_time(root: Path, folder: Path, listeners: int) -> tuple[float, float, int]:
    """(fill seconds, study_stats seconds, votes) for ``listeners`` x every clip of ``root``."""
    records = {r.clip_id: r for r in open_root(root).records()}
    store = VoteStore(f"sqlite:///{folder / 'stats.sqlite'}")
    try:
        ids = [store.annotator(store.invite(f"l{i:02d}")).id for i in range(listeners)]  # type: ignore[union-attr]
        rng = random.Random(0)

        def fill() -> None:
            for who in ids:
                for clip in records:
                    store.cast(
                        who,
                        clip,
                        rng.choice("ABCDE"),
                        shown_order="ABCDE",
                        listened_s=3.0,
                        seconds_to_vote=4.0,
                        settings={"votes_per_clip": None, "time_limit_s": None},
                    )

        fill_s, _ = timed(fill)
        stats_s, figures = timed(lambda: study_stats(records, store))
        return fill_s, stats_s, figures.n_votes
    finally:
        store.close()


def row(name: str, load: Load) -> str:
    rate = load.votes / load.elapsed_s if load.elapsed_s else float("nan")
    return (
        f"{name:<24} {load.votes:>7} {rate:>8.1f} {pct(load.vote_s, 50):>9.1f} "
        f"{pct(load.vote_s, 99):>9.1f} {pct(load.page_s, 50):>9.1f} {pct(load.page_s, 99):>9.1f} "
        f"{load.failed:>6}"
    )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=500, help="clips in the study (default 500)")
    ap.add_argument("--listeners", type=int, default=20, help="listeners/threads (default 20)")
    ap.add_argument("--seconds", type=float, default=20.0, help="seconds of load per run")
    ap.add_argument(
        "--pause-s",
        type=float,
        default=2.0,
        help="mean seconds a listener thinks between votes in the study-pace run (default 2: "
        "ten times faster than people hearing a 20 s clip)",
    )
    ap.add_argument("--raw-inserts", type=int, default=200, help="raw commits per thread")
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="dnia-bench-annotate-") as tmp:
        base = Path(tmp)
        wal_root = big_root(base / "wal", args.clips)
        wal_tokens = invite_all(wal_root, args.listeners)
        load_wal = drive(wal_root, wal_tokens, args.seconds, 0.0, {})
        load_pace = drive(wal_root, wal_tokens, args.seconds, args.pause_s, {})
        wal_mode = journal_mode(wal_root / "votes" / "votes.sqlite")

        custom = base / "sitecustomize"
        custom.mkdir()
        (custom / "sitecustomize.py").write_text(SITECUSTOMIZE, encoding="utf-8")
        del_root = big_root(base / "delete", args.clips)
        original = store_module._on_sqlite_connect
        store_module._on_sqlite_connect = delete_journal
        try:
            tokens = invite_all(del_root, args.listeners)
        finally:
            store_module._on_sqlite_connect = original
        path = os.pathsep.join([str(custom), *filter(None, [os.environ.get("PYTHONPATH")])])
        load_del = drive(del_root, tokens, args.seconds, 0.0, {"PYTHONPATH": path})
        del_mode = journal_mode(del_root / "votes" / "votes.sqlite")

        raw_wal = raw_inserts(base, "WAL", args.listeners, args.raw_inserts)
        raw_del = raw_inserts(base, "DELETE", args.listeners, args.raw_inserts)
        fill_s, stats_s, n_votes = stats_time(wal_root, base, args.listeners)

    print(
        f"{args.clips} clips, {args.listeners} listeners (one client process each), "
        f"{args.seconds:g} s of load per run; saturated: no pause between votes; study pace: "
        f"{args.pause_s:g} s mean think time"
    )
    print(
        f"{'':<24} {'votes':>7} {'votes/s':>8} {'vote p50':>9} {'vote p99':>9} "
        f"{'page p50':>9} {'page p99':>9} {'failed':>6}   (latencies in ms)"
    )
    print(row(f"app, {wal_mode}, saturated", load_wal))
    print(row(f"app, {del_mode}, saturated", load_del))
    print(row(f"app, {wal_mode}, study pace", load_pace))
    print(
        f"raw sqlite3 commits/s, {args.listeners} threads: WAL {raw_wal:.0f}, DELETE {raw_del:.0f}"
    )
    print(
        f"study_stats on {n_votes} votes: {stats_s:.2f} s "
        f"(filled with VoteStore.cast in {fill_s:.1f} s, {n_votes / fill_s:.0f} votes/s)"
    )
    p99 = pct(load_pace.vote_s, 99)
    print(
        f"goal p99 vote latency < 50 ms at study pace: {'met' if p99 < 50 else 'NOT met'} "
        f"({p99:.1f} ms)"
    )
    ratio = (load_wal.votes / load_wal.elapsed_s) / (load_del.votes / load_del.elapsed_s)
    print(f"ratio WAL / DELETE, saturated votes per second: {ratio:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
