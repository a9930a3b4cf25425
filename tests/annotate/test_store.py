"""The SQLite vote store: one row per listener and clip, hashed tokens, WAL, nothing lost on reopen."""

from __future__ import annotations

import sqlite3
from pathlib import Path

import pytest

from dnia.annotate.store import StoreError, VoteStore
from dnia.annotate.tokens import hash_token
from dnia.vote_files import default_db_path, read_db_votes

SETTINGS = {"votes_per_clip": 20, "time_limit_s": 60.0, "transcript": False}


def _cast(store: VoteStore, who: int, clip: str, choice: str, order: str = "CADBE") -> None:
    store.cast(
        who,
        clip,
        choice,
        shown_order=order,
        listened_s=4.5,
        seconds_to_vote=6.0,
        settings=SETTINGS,
    )


def test_a_vote_sent_twice_is_one_row_with_the_last_choice(tmp_path: Path) -> None:
    store = VoteStore.for_root(tmp_path)
    alice = store.annotator(store.invite("alice"))
    assert alice is not None
    _cast(store, alice.id, "LU_001", "B")
    _cast(store, alice.id, "LU_001", "B")
    _cast(store, alice.id, "LU_001", "D")
    rows = list(store.rows())
    assert [(r["clip_id"], r["annotator"], r["choice"]) for r in rows] == [("LU_001", "alice", "D")]
    assert store.counts() == {"LU_001": 1}


def test_a_timeout_never_replaces_a_vote_and_a_vote_replaces_a_timeout(tmp_path: Path) -> None:
    store = VoteStore.for_root(tmp_path)
    a = store.annotator(store.invite("a"))
    assert a is not None
    _cast(store, a.id, "LU_001", "C")
    store.time_out(a.id, "LU_001", shown_order="ABCDE", listened_s=1.0, settings=SETTINGS)
    store.time_out(a.id, "LU_002", shown_order="ABCDE", listened_s=1.0, settings=SETTINGS)
    assert store.votes() == [("LU_001", "a", "C")]
    assert store.timeouts() == {"LU_002": 1}
    _cast(store, a.id, "LU_002", "A")
    assert store.votes() == [("LU_001", "a", "C"), ("LU_002", "a", "A")]
    assert store.timeouts() == {}
    assert [j.clip_id for j in store.judged(a.id)] == ["LU_001", "LU_002"]


def test_tokens_are_stored_hashed_and_revoked_links_are_marked(tmp_path: Path) -> None:
    store = VoteStore.for_root(tmp_path)
    token = store.invite("bob")
    raw = default_db_path(tmp_path).read_bytes()
    assert token.encode() not in raw
    con = sqlite3.connect(default_db_path(tmp_path))
    assert con.execute("SELECT token_hash FROM annotators").fetchall() == [(hash_token(token),)]
    con.close()
    assert store.annotator("x" * 32) is None
    assert store.annotator("../../etc/passwd") is None
    store.revoke("bob")
    bob = store.annotator(token)
    assert bob is not None and bob.revoked
    with pytest.raises(StoreError, match="already revoked"):
        store.revoke("bob")
    with pytest.raises(StoreError, match="not invited"):
        store.revoke("carol")


def test_names_are_unique_and_checked(tmp_path: Path) -> None:
    store = VoteStore.for_root(tmp_path)
    store.invite("alice")
    with pytest.raises(StoreError, match="already invited"):
        store.invite("alice")
    for bad in ("", "   ", "a\nb", "x" * 201):
        with pytest.raises(StoreError):
            store.invite(bad)


def test_the_admin_token_rotates(tmp_path: Path) -> None:
    store = VoteStore.for_root(tmp_path)
    first = store.rotate_admin_token()
    assert store.is_admin(first)
    second = store.rotate_admin_token()
    assert store.is_admin(second) and not store.is_admin(first)
    assert not store.is_admin("")
    assert store.secret() == store.secret()


def test_the_database_is_in_wal_mode_and_survives_reopening(tmp_path: Path) -> None:
    store = VoteStore.for_root(tmp_path)
    a = store.annotator(store.invite("a"))
    assert a is not None
    _cast(store, a.id, "VU_001", "E")
    # A second connection (another process would see the same) reads the committed vote
    # before the store is closed, and the loader's read-only reader too.
    assert read_db_votes(default_db_path(tmp_path)) == [("VU_001", "a", "E")]
    con = sqlite3.connect(default_db_path(tmp_path))
    assert con.execute("PRAGMA journal_mode").fetchone() == ("wal",)
    con.close()
    store.close()
    again = VoteStore.for_root(tmp_path, create=False)
    assert again.votes() == [("VU_001", "a", "E")]
    row = next(again.rows())
    assert row["shown_order"] == "CADBE" and row["listened_s"] == 4.5


def test_opening_a_store_that_does_not_exist_is_a_clear_error(tmp_path: Path) -> None:
    with pytest.raises(StoreError, match="no votes database"):
        VoteStore.for_root(tmp_path, create=False)
    assert not (tmp_path / "votes").exists()
    with pytest.raises(StoreError, match="cannot open"):
        VoteStore("postgresql+psycopg://nobody@127.0.0.1:1/none")


def test_a_changed_vote_keeps_the_most_listened_visit(tmp_path: Path) -> None:
    store = VoteStore.for_root(tmp_path)
    a = store.annotator(store.invite("a"))
    assert a is not None
    for listened in (8.0, 0.0, 8.0, 3.0):  # heard once, then changed, retried, changed again
        store.cast(
            a.id,
            "LU_001",
            "B",
            shown_order="ABCDE",
            listened_s=listened,
            seconds_to_vote=1.0,
            settings={},
        )
    assert next(store.rows())["listened_s"] == 8.0
