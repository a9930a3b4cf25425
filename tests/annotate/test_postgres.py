"""The vote store and the served study on a real PostgreSQL server (psycopg 3).

A throwaway cluster is made with Debian's ``initdb`` (as the ``postgres``
user when the tests run as root: initdb refuses root), started on a free
port of 127.0.0.1 with ``pg_ctl`` and stopped at the end of the module.  The
tests are skipped, saying why, where PostgreSQL's binaries or psycopg are
missing.
"""

from __future__ import annotations

import csv
import glob
import itertools
import json
import os
import pwd
import re
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest

from dnia.annotate.store import StoreError, VoteStore, database_url
from tests.annotate.study_roots import Server, dnia, free_port, invite, sample_root

CLIP_DATA = re.compile(r'<script type="application/json" id="clip-data">(.*?)</script>', re.S)
SETTINGS = {"votes_per_clip": None, "time_limit_s": None}
_numbers = itertools.count()


def _pg_bin() -> Path:
    found = sorted(glob.glob("/usr/lib/postgresql/*/bin/initdb"))
    if not found or not Path(found[-1]).with_name("pg_ctl").is_file():
        pytest.skip("PostgreSQL's initdb/pg_ctl are not installed (/usr/lib/postgresql/*/bin)")
    return Path(found[-1]).parent


def _as_owner() -> tuple[list[str], tuple[int, int] | None]:
    """The command prefix that runs as the cluster's owner, and that owner's uid/gid to chown to."""
    if os.geteuid() != 0:
        return [], None
    try:
        owner = pwd.getpwnam("postgres")
    except KeyError:
        pytest.skip("running as root and there is no 'postgres' user for initdb")
    if shutil.which("runuser") is None:
        pytest.skip("running as root and runuser is not installed")
    return ["runuser", "-u", "postgres", "--"], (owner.pw_uid, owner.pw_gid)


def _run(cmd: list[str]) -> None:
    """Run ``cmd``; on failure raise with its output (initdb and pg_ctl say why on stderr)."""
    done = subprocess.run(cmd, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)}: rc {done.returncode}: {done.stderr.strip()[-500:]}")


@pytest.fixture(scope="module")
def cluster() -> Iterator[str]:
    """``postgresql://postgres@127.0.0.1:PORT``: a fresh cluster, stopped after the module."""
    psycopg = pytest.importorskip("psycopg", reason="psycopg 3 is not installed")
    bin_dir = _pg_bin()
    prefix, owner = _as_owner()
    # /tmp rather than pytest's tmp_path: the postgres user must be able to reach the folder.
    data = Path(tempfile.mkdtemp(prefix="dnia-pg-"))
    if owner:
        os.chown(data, *owner)
    port = free_port()
    pg_ctl = str(bin_dir / "pg_ctl")
    started = False
    try:
        cmd = [str(bin_dir / "initdb"), "-D", str(data), "-A", "trust", "-U", "postgres"]
        _run([*prefix, *cmd])
        opts = f"-k {data} -p {port} -c listen_addresses=127.0.0.1"
        log = str(data / "server.log")
        started = True  # stop it in the end even where "start" fails half-way
        _run([*prefix, pg_ctl, "-D", str(data), "-o", opts, "-l", log, "-w", "start"])
        url = f"postgresql://postgres@127.0.0.1:{port}"
        with psycopg.connect(f"{url}/postgres", connect_timeout=10) as con:
            con.execute("SELECT 1")
        yield url
    finally:
        if started:
            stop = [pg_ctl, "-D", str(data), "-m", "fast", "-w", "stop"]
            subprocess.run([*prefix, *stop], capture_output=True, check=False)
        shutil.rmtree(data, ignore_errors=True)


@pytest.fixture
def pg_url(cluster: str) -> str:
    """A new, empty database of the cluster (one per test)."""
    import psycopg  # deferred: the module fixture skipped already where it is missing

    name = f"dnia_{next(_numbers)}"
    with psycopg.connect(f"{cluster}/postgres", autocommit=True) as con:
        con.execute(f"CREATE DATABASE {name}")
    return f"{cluster}/{name}"


@pytest.fixture
def store(tmp_path: Path, pg_url: str) -> Iterator[VoteStore]:
    s = VoteStore(database_url(tmp_path / "root", pg_url))
    try:
        yield s
    finally:
        s.close()


def test_the_url_uses_psycopg_3(store: VoteStore) -> None:
    assert store.engine.dialect.name == "postgresql"
    assert store.engine.dialect.driver == "psycopg"


def test_invite_look_up_and_revoke(store: VoteStore) -> None:
    token = store.invite("alice")
    bob = store.invite("bob")
    person = store.annotator(token)
    assert person is not None
    assert (person.name, person.revoked, person.current_clip) == ("alice", False, None)
    assert store.annotator(bob).name == "bob"  # type: ignore[union-attr]
    assert store.annotator(token[::-1]) is None
    assert store.annotator("not a token") is None
    with pytest.raises(StoreError, match="'alice' is already invited"):
        store.invite("alice")

    store.set_current(person.id, "LU_001")
    assert store.annotator(token).current_clip == "LU_001"  # type: ignore[union-attr]

    store.revoke("alice")
    assert store.annotator(token).revoked is True  # type: ignore[union-attr]
    assert store.annotator(bob).revoked is False  # type: ignore[union-attr]
    with pytest.raises(StoreError, match="'alice' is already revoked"):
        store.revoke("alice")
    with pytest.raises(StoreError, match="'carol' is not invited"):
        store.revoke("carol")
    assert [p["name"] for p in store.annotators()] == ["alice", "bob"]


def _cast(store: VoteStore, who: int, clip: str, choice: str) -> None:
    store.cast(
        who,
        clip,
        choice,
        shown_order="ABCDE",
        listened_s=2.5,
        seconds_to_vote=3.0,
        settings=SETTINGS,
    )


def test_a_vote_cast_twice_is_one_row_with_the_second_letter(store: VoteStore) -> None:
    alice = store.annotator(store.invite("alice"))
    assert alice is not None
    _cast(store, alice.id, "LU_001", "A")
    first = store.judged(alice.id)[0].first_voted_at
    _cast(store, alice.id, "LU_001", "C")
    rows = list(store.rows())
    assert [(r["clip_id"], r["annotator"], r["choice"]) for r in rows] == [("LU_001", "alice", "C")]
    assert rows[0]["voted_at"] >= first
    assert json.loads(rows[0]["settings"]) == SETTINGS
    judged = store.judged(alice.id)
    assert [(j.clip_id, j.choice) for j in judged] == [("LU_001", "C")]
    assert judged[0].first_voted_at == first
    with pytest.raises(StoreError, match="clip LU_001: choice 'F'"):
        _cast(store, alice.id, "LU_001", "F")


def test_a_timeout_never_replaces_a_vote(store: VoteStore) -> None:
    alice = store.annotator(store.invite("alice"))
    assert alice is not None
    _cast(store, alice.id, "LU_001", "B")
    store.time_out(alice.id, "LU_001", shown_order="ABCDE", listened_s=60.0, settings=SETTINGS)
    store.time_out(alice.id, "VU_001", shown_order="ABCDE", listened_s=60.0, settings=SETTINGS)
    assert store.votes() == [("LU_001", "alice", "B")]
    assert store.timeouts() == {"VU_001": 1}
    assert store.counts() == {"LU_001": 1}
    assert [(j.clip_id, j.choice) for j in store.judged(alice.id)] == [
        ("LU_001", "B"),
        ("VU_001", None),
    ]
    # A vote after the timeout replaces the timeout.
    _cast(store, alice.id, "VU_001", "E")
    assert store.timeouts() == {}
    assert store.counts() == {"LU_001": 1, "VU_001": 1}


def test_counts_judged_and_rows_of_two_listeners(store: VoteStore) -> None:
    a = store.annotator(store.invite("alice"))
    b = store.annotator(store.invite("bob"))
    assert a is not None and b is not None
    _cast(store, a.id, "VU_002", "D")
    _cast(store, a.id, "LU_001", "A")
    _cast(store, b.id, "LU_001", "B")
    assert store.counts() == {"LU_001": 2, "VU_002": 1}
    assert [j.clip_id for j in store.judged(a.id)] == ["VU_002", "LU_001"]
    assert [j.clip_id for j in store.judged(b.id)] == ["LU_001"]
    assert store.votes() == [
        ("LU_001", "alice", "A"),
        ("LU_001", "bob", "B"),
        ("VU_002", "alice", "D"),
    ]
    progress = {p["name"]: p["votes"] for p in store.annotators()}
    assert progress == {"alice": 2, "bob": 1}


def test_admin_token_rotates_and_the_secret_stays(store: VoteStore) -> None:
    first = store.rotate_admin_token()
    assert store.is_admin(first)
    second = store.rotate_admin_token()
    assert second != first
    assert store.is_admin(second)
    assert not store.is_admin(first)
    assert not store.is_admin("")
    secret = store.secret()
    assert secret and store.secret() == secret
    store.put("note", "x")
    assert store.get("note") == "x"
    assert store.get("missing") is None


def test_a_study_served_from_postgres_is_exported_and_counted(tmp_path: Path, pg_url: str) -> None:
    root = sample_root(tmp_path / "root")
    token = invite(root, "alice", "--db", pg_url)
    server = Server(root, "--db", pg_url, "--time-limit-s", "0")
    with server, httpx.Client(base_url=server.base, timeout=10.0, follow_redirects=True) as client:
        page = client.get(f"/a/{token}/next")
        assert page.status_code == 200 and "/c/" in page.url.path
        found = CLIP_DATA.search(page.text)
        assert found, page.text[:300]
        data = json.loads(found.group(1))
        body = {"clip_id": data["clip_id"], "choice": "D", "listened_s": 4.0}
        headers = {"Content-Type": "application/json", "X-DNIA-Form": data["form_token"]}
        r = client.post(data["vote_url"], content=json.dumps(body), headers=headers)
        assert r.status_code == 200, r.text
        assert r.json() == {"ok": True, "next": f"/a/{token}/next"}
    # Nothing went to the default SQLite file: the votes are in PostgreSQL only.
    assert not (root / "votes" / "votes.sqlite").exists()

    out = tmp_path / "votes.csv"
    done = dnia("annotate", "export", str(root), "--out", str(out), "--db", pg_url)
    assert "1 votes on 1 clips by 1 listeners" in done.stdout
    with out.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert [(r["clip_id"], r["annotator"], r["choice"], r["listened_s"]) for r in rows] == [
        (data["clip_id"], "alice", "D", "4.000")
    ]

    assert [(r["heard"], r["heard_reason"][:40]) for r in rows] == [
        ("false", "no audio of this clip was sent to this l")
    ]
    # Voted without the audio: stats leaves the vote out, saying so in one line.
    figures = tmp_path / "stats.json"
    alone = dnia(
        "annotate", "stats", str(root), "--db", pg_url, "--json", str(figures), check=False
    )
    assert alone.returncode == 1, alone.stderr
    assert "no votes that count yet (1 of 1 votes left out: 1 " in alone.stderr
    assert "unheard" in alone.stderr and len(alone.stderr.strip().splitlines()) == 1
    assert not figures.exists()
    # A vote whose hearing was not checked (heard null) counts.
    store = VoteStore(database_url(root, pg_url))
    try:
        bob = store.annotator(store.invite("bob"))
        assert bob is not None
        _cast(store, bob.id, data["clip_id"], "D")
    finally:
        store.close()
    shown = dnia("annotate", "stats", str(root), "--db", pg_url, "--json", str(figures))
    assert shown.stdout.strip()
    stats = json.loads(figures.read_text(encoding="utf-8"))
    assert (stats["n_votes"], stats["n_clips"], stats["n_annotators"]) == (1, 1, 1)
    assert "1 of 2 votes left out" in shown.stdout + shown.stderr
    assert stats["votes_per_clip"] == {data["clip_id"]: 1}


#: The tables as dnia wrote them on PostgreSQL before the store had a schema version (v1).
V1_SCHEMA = """
CREATE TABLE annotators (
    id SERIAL NOT NULL PRIMARY KEY, name VARCHAR(200) NOT NULL UNIQUE,
    token_hash VARCHAR(64) NOT NULL UNIQUE, seed VARCHAR(64) NOT NULL,
    created_at FLOAT NOT NULL, revoked_at FLOAT, current_clip VARCHAR(200));
CREATE TABLE votes (
    id SERIAL NOT NULL PRIMARY KEY, annotator_id INTEGER NOT NULL REFERENCES annotators (id),
    clip_id VARCHAR(200) NOT NULL, choice VARCHAR(1), timed_out BOOLEAN NOT NULL,
    shown_order VARCHAR(5) NOT NULL, listened_s FLOAT, seconds_to_vote FLOAT,
    first_voted_at FLOAT NOT NULL, voted_at FLOAT NOT NULL, settings TEXT NOT NULL,
    CONSTRAINT one_vote_per_annotator_and_clip UNIQUE (annotator_id, clip_id));
CREATE TABLE study (key VARCHAR(100) NOT NULL PRIMARY KEY, value TEXT NOT NULL);
"""


V1_VOTE_COLUMNS = (
    "id, annotator_id, clip_id, choice, timed_out, shown_order, listened_s, seconds_to_vote, "
    "first_voted_at, voted_at, settings"
)


def _v1_postgres(url: str, people: int, clips: tuple[str, ...]) -> None:
    """A v1 vote store in the empty database ``url``: ``people`` listeners, a vote (one of
    them a timeout) of each on each of ``clips``."""
    import psycopg

    with psycopg.connect(url) as con:
        con.execute(V1_SCHEMA)
        for i in range(people):
            con.execute(
                "INSERT INTO annotators (name, token_hash, seed, created_at, revoked_at, "
                "current_clip) VALUES (%s, %s, %s, %s, %s, %s)",
                (f"p{i}", f"{i:064d}", "s" * 64, 1.0 + i, 5.0 if i == 0 else None, clips[i % 2]),
            )
            for j, clip in enumerate(clips):
                letter = None if (i, j) == (1, 0) else "ABCDE"[(i + j) % 5]
                con.execute(
                    "INSERT INTO votes (annotator_id, clip_id, choice, timed_out, shown_order, "
                    "listened_s, seconds_to_vote, first_voted_at, voted_at, settings) "
                    "VALUES (%s, %s, %s, %s, 'CADBE', %s, 4.25, %s, 20.0, %s)",
                    (i + 1, clip, letter, letter is None, 3.5 + j, 10.0 + j, '{"cap": 3}'),
                )
        con.execute("INSERT INTO study VALUES ('form_secret', 'kept')")


def _table(url: str, query: str) -> list[tuple[Any, ...]]:
    import psycopg

    with psycopg.connect(url) as con:
        return con.execute(query).fetchall()


def test_a_v1_postgres_database_is_upgraded_in_place_keeping_every_row(
    tmp_path: Path, pg_url: str
) -> None:
    from dnia.annotate.tables import SCHEMA_VERSION

    _v1_postgres(pg_url, 4, ("LU_001", "LU_002", "VU_001"))
    votes_v1 = _table(pg_url, f"SELECT {V1_VOTE_COLUMNS} FROM votes ORDER BY id")
    people_v1 = _table(pg_url, "SELECT * FROM annotators ORDER BY id")
    assert len(votes_v1) == 12 and len(people_v1) == 4
    # A read-only reader (stats, export, the loader) reads v1 as it is and upgrades nothing.
    reader = VoteStore(database_url(tmp_path / "root", pg_url), read_only=True)
    try:
        assert reader.version == 1
        assert len(list(reader.rows())) == 11  # the timeout is not a vote
    finally:
        reader.close()
    assert _table(pg_url, "SELECT count(*) FROM study WHERE key = 'schema_version'") == [(0,)]

    store = VoteStore(database_url(tmp_path / "root", pg_url))
    try:
        assert (store.upgraded_from, store.version) == (1, SCHEMA_VERSION)
        assert store.get("form_secret") == "kept"
        assert [a["name"] for a in store.annotators()] == ["p0", "p1", "p2", "p3"]
        # The upgraded store takes new votes beside the old ones, with what they were cast on.
        alice = store.annotator(store.invite("alice"))
        assert alice is not None
        _cast(store, alice.id, "LU_001", "E")
    finally:
        store.close()
    after = _table(pg_url, f"SELECT {V1_VOTE_COLUMNS} FROM votes ORDER BY id")
    assert after[:-1] == votes_v1 and after[-1][2:4] == ("LU_001", "E")
    assert [row[:7] for row in _table(pg_url, "SELECT * FROM annotators ORDER BY id")][:4] == [
        row[:7] for row in people_v1
    ]
    version = _table(pg_url, "SELECT value FROM study WHERE key = 'schema_version'")
    assert version == [(str(SCHEMA_VERSION),)]
    # The v1 votes were cast before their options were hashed: null, read "cannot be checked".
    unhashed = _table(
        pg_url, "SELECT count(*) FROM votes WHERE choices_sha256 IS NULL AND id <= 12"
    )
    assert unhashed == [(len(votes_v1),)]
    # Their open assignments count against the cap from the upgrade on.
    served = "SELECT count(*) FROM annotators WHERE current_served_at IS NOT NULL"
    assert _table(pg_url, served) == [(4,)]
    again = VoteStore(database_url(tmp_path / "root", pg_url))
    assert (again.upgraded_from, again.version) == (SCHEMA_VERSION, SCHEMA_VERSION)
    again.close()


def test_two_servers_on_one_postgres_database_each_keep_a_working_admin_link(
    tmp_path: Path, pg_url: str
) -> None:
    """Issue 26 item 9: a second server no longer silently kills the first one's admin link."""
    roots = [sample_root(tmp_path / f"machine-{i}") for i in range(2)]  # a copy per machine
    first, second = (Server(r, "--db", pg_url, "--time-limit-s", "0") for r in roots)
    with first, second, httpx.Client(timeout=10.0) as client:
        for server in (first, second):
            assert server.admin.startswith(server.base + "/admin/")
        assert first.admin.rsplit("/", 1)[1] != second.admin.rsplit("/", 1)[1]
        tokens = [s.admin.rsplit("/admin/", 1)[1] for s in (first, second)]
        for server in (first, second):
            for token in tokens:  # either server's link works on either server
                page = client.get(f"{server.base}/admin/{token}")
                assert page.status_code == 200, (server.base, token, page.text[:200])
        assert client.get(f"{first.base}/admin/{tokens[0][:-4]}abcd").status_code in (403, 404)
        # A restart of the first server replaces its own link only.
        old = first.admin
        first.stop()
        first.start()
        assert first.admin != old
        assert client.get(first.admin).status_code == 200
        assert client.get(second.admin).status_code == 200
        assert client.get(old).status_code in (403, 404)
