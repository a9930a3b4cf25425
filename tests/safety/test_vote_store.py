"""What a vote means, and a store that keeps it (issue 26 items 3, 7, 8, 10, 13, 14).

* a ``votes.sqlite`` written by the schema before versions existed is
  upgraded in place, every row kept, to the current version;
* a read-only command never creates a database;
* the database and its ``-wal``/``-shm`` are private (0600);
* votes cast on other option texts than the current ones, or before the clip
  could have been heard, are left out, named; votes without a hash are
  counted with a note;
* a votes CSV with formula-like names reads back to the same listeners;
* the votes-per-clip cap counts open assignments.
"""

from __future__ import annotations

import csv
import io
import sqlite3
import stat
import time
from pathlib import Path

import pytest

pytest.importorskip("sqlalchemy", reason="the annotate extra is not installed")

from click.testing import CliRunner

from dnia.annotate.evidence import read_evidence
from dnia.annotate.set_aside import set_aside_votes
from dnia.annotate.slots import open_for_s
from dnia.annotate.store import VoteStore
from dnia.annotate.tables import SCHEMA_VERSION
from dnia.annotate.vote_rows import Meaning
from dnia.annotate.votes_csv import votes_csv_text
from dnia.cli import main
from dnia.labels import choices_sha256, read_vote_records
from dnia.root import open_root
from tests.annotate.study_roots import sample_root

#: The tables as dnia wrote them before the store had a schema version (version 1).
V1_SCHEMA = """
CREATE TABLE annotators (
    id INTEGER NOT NULL PRIMARY KEY AUTOINCREMENT, name VARCHAR(200) NOT NULL UNIQUE,
    token_hash VARCHAR(64) NOT NULL UNIQUE, seed VARCHAR(64) NOT NULL, created_at FLOAT NOT NULL,
    revoked_at FLOAT, current_clip VARCHAR(200));
CREATE TABLE votes (
    id INTEGER NOT NULL PRIMARY KEY AUTOINCREMENT, annotator_id INTEGER NOT NULL,
    clip_id VARCHAR(200) NOT NULL, choice VARCHAR(1), timed_out BOOLEAN NOT NULL,
    shown_order VARCHAR(5) NOT NULL, listened_s FLOAT, seconds_to_vote FLOAT,
    first_voted_at FLOAT NOT NULL, voted_at FLOAT NOT NULL, settings TEXT NOT NULL,
    CONSTRAINT one_vote_per_annotator_and_clip UNIQUE (annotator_id, clip_id),
    FOREIGN KEY(annotator_id) REFERENCES annotators (id));
CREATE TABLE study (key VARCHAR(100) NOT NULL PRIMARY KEY, value TEXT NOT NULL);
"""


def _v1_database(path: Path, n_people: int = 3, clips: tuple[str, ...] = ("LU_001", "VU_001")):
    path.parent.mkdir(parents=True, exist_ok=True)
    con = sqlite3.connect(path)
    con.executescript(V1_SCHEMA)
    rows = []
    for i in range(n_people):
        con.execute(
            "INSERT INTO annotators (name, token_hash, seed, created_at, current_clip) "
            "VALUES (?, ?, ?, ?, ?)",
            (f"p{i}", f"{i:064d}", "s" * 64, 1.0 + i, clips[0]),
        )
        for j, clip in enumerate(clips):
            letter = "ABCDE"[(i + j) % 5]
            con.execute(
                "INSERT INTO votes (annotator_id, clip_id, choice, timed_out, shown_order, "
                "listened_s, seconds_to_vote, first_voted_at, voted_at, settings) "
                "VALUES (?, ?, ?, 0, 'ABCDE', 3.5, 4.5, ?, ?, '{}')",
                (i + 1, clip, letter, 10.0 + j, 10.0 + j),
            )
            rows.append((clip, f"p{i}", letter))
    con.execute("INSERT INTO study VALUES ('form_secret', 'x')")
    con.commit()
    con.close()
    return sorted(rows)


def test_a_v1_database_is_upgraded_in_place_keeping_every_row(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    db = root / "votes" / "votes.sqlite"
    before = _v1_database(db, n_people=4, clips=("LU_001", "LU_002", "VU_001"))
    # A read-only reader (the loader) reads the v1 votes as they are, with one note.
    evidence = read_evidence(root)
    assert evidence is not None and sorted(evidence.votes) == before
    assert len(evidence.notes) == 1 and "cannot be checked" in evidence.notes[0]
    store = VoteStore.for_root(root)
    try:
        assert (store.upgraded_from, store.version) == (1, SCHEMA_VERSION)
        assert sorted(store.votes()) == before
        assert store.get("form_secret") == "x"
        assert [a["votes"] for a in store.annotators()] == [3, 3, 3, 3]
    finally:
        store.close()
    again = VoteStore.for_root(root)  # a second opening upgrades nothing
    assert (again.upgraded_from, again.version) == (SCHEMA_VERSION, SCHEMA_VERSION)
    again.close()


def test_read_only_commands_never_create_a_database(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    other = tmp_path / "elsewhere.sqlite"
    for args in (
        ["annotate", "annotators", str(root)],
        ["annotate", "stats", str(root), "--no-reliability"],
        ["annotate", "export", str(root), "--out", str(tmp_path / "v.csv")],
        ["annotate", "stats", str(root), "--db", f"sqlite:///{other}", "--no-reliability"],
    ):
        res = CliRunner().invoke(main, args)
        assert res.exit_code == 2, (args, res.output)
        assert len(res.output.strip().splitlines()) == 1, res.output
    assert not (root / "votes").exists() and not other.exists()
    assert not (tmp_path / "v.csv").exists()


def test_the_database_and_its_wal_are_private(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    store = VoteStore.for_root(root)
    try:
        store.invite("ann")
        files = [p for p in (root / "votes").iterdir() if p.name.startswith("votes.sqlite")]
        assert {p.name for p in files} >= {"votes.sqlite", "votes.sqlite-wal"}
        for p in files:
            assert stat.S_IMODE(p.stat().st_mode) == 0o600, p
        assert stat.S_IMODE((root / "votes").stat().st_mode) == 0o700
    finally:
        store.close()


def _store_with_votes(root: Path, names: list[str], meaning: Meaning | None = None) -> VoteStore:
    store = VoteStore.for_root(root)
    for name in names:
        person = store.annotator(store.invite(name))
        assert person is not None
        for clip in ("LU_001", "VU_001"):
            store.cast(
                person.id,
                clip,
                "B",
                shown_order="ABCDE",
                listened_s=1.0,
                seconds_to_vote=2.0,
                settings={},
                meaning=meaning,
            )
    return store


def test_votes_on_other_option_texts_and_unheard_votes_are_left_out(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    records = {r.clip_id: r for r in open_root(root).records()}
    old = Meaning(choices_sha256=choices_sha256(["a", "b", "c", "d", "e"]), heard=True)
    now = Meaning(choices_sha256=choices_sha256(records["LU_001"].choices), heard=True)
    unheard = Meaning(heard=False, heard_reason="voted 0.01 s after the audio was first sent")
    store = _store_with_votes(root, ["old1", "old2"], old)
    for name, meaning in (("cur", now), ("fast", unheard)):
        person = store.annotator(store.invite(name))
        assert person is not None
        store.cast(
            person.id, "LU_001", "C", shown_order="ABCDE", listened_s=0.0,
            seconds_to_vote=0.1, settings={}, meaning=meaning,
        )  # fmt: skip
    store.close()
    evidence = read_evidence(root)
    assert evidence is not None
    assert evidence.votes == (("LU_001", "cur", "C"),)
    [note] = evidence.notes
    assert "5 of 6 votes left out" in note and "LU_001" in note and "VU_001" in note
    assert "4 cast on other option texts" in note and "1 cast before the clip" in note
    kept = read_evidence(root, keep_unheard=True)
    assert kept is not None and ("LU_001", "fast", "C") in kept.votes


def test_formula_names_survive_the_csv_round_trip(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    names = [
        '=HYPERLINK("http://x","y")',
        "+1",
        "-ann",
        "@sum",
        "=1+2",
        "'=quoted",
        "'plain",
        "plain",
    ]
    store = _store_with_votes(root, names)
    rows = list(store.rows())
    db_votes = sorted(store.votes())
    store.close()
    text = votes_csv_text(rows)
    for row in csv.reader(io.StringIO(text)):
        assert not row[1].startswith(("=", "+", "-", "@", "\t", "\r")), row
    path = tmp_path / "votes.csv"
    path.write_text(text, encoding="utf-8")
    assert sorted(r.vote for r in read_vote_records(path)) == db_votes
    assert {r.annotator for r in read_vote_records(path)} == set(names)


def test_the_cap_counts_open_assignments(tmp_path: Path) -> None:
    root = sample_root(tmp_path / "root")
    store = VoteStore.for_root(root)
    people = [store.annotator(store.invite(f"p{i}")) for i in range(6)]
    served = []

    def first_with_room(cap: int):
        def choose(current, _at, judged, load):
            return next((c for c in ("LU_001", "LU_002") if load.get(c, 0) < cap), None)

        return choose

    for p in people:
        assert p is not None
        served.append(store.assign(p.id, first_with_room(2), open_s=open_for_s(60.0)))
    # Nobody voted yet: two listeners hold each clip, the rest get none.
    assert served == ["LU_001", "LU_001", "LU_002", "LU_002", None, None]
    # An assignment that timed out frees its place.
    with store.engine.begin() as con:
        con.exec_driver_sql(
            "UPDATE annotators SET current_served_at = ? WHERE name = 'p0'", (time.time() - 999,)
        )
    assert people[4] is not None
    assert store.assign(people[4].id, first_with_room(2), open_s=open_for_s(60.0)) == "LU_001"
    store.close()


def _site(tmp_path: Path, **settings: object):
    from dnia.annotate.study import StudySettings
    from tests.annotate.test_app import Site

    return Site(sample_root(tmp_path / "root"), StudySettings(**settings))  # type: ignore[arg-type]


def test_a_vote_sooner_than_the_clip_lasts_is_stored_unheard(tmp_path: Path) -> None:
    site = _site(tmp_path, votes_per_clip=None)
    try:
        quick, slow = site.invite("quick"), site.invite("slow")
        # No audio fetched at all, and audio fetched just now: both unheard, with why.
        assert site.vote(quick, "A", heard=False).status_code == 200
        clip, _, _ = site.current(quick)
        assert site.client.get(f"/a/{quick}/audio/{clip}").status_code == 200
        assert site.vote(quick, "B", heard=False).status_code == 200
        assert site.vote(slow, "C").status_code == 200  # heard: audio sent an hour ago
        rows = {(r["annotator"], r["clip_id"]): r for r in site.store.rows()}
        flags = sorted((k[0], r["heard"]) for k, r in rows.items())
        assert flags == [("quick", False), ("quick", False), ("slow", True)]
        reasons = sorted(r["heard_reason"] for r in rows.values() if not r["heard"])
        assert "no audio" in reasons[0] and "the clip lasts" in reasons[1]
        # A changed vote on a clip already heard stays heard.
        slow_clip = next(c for (who, c) in rows if who == "slow")
        data = {"clip_id": slow_clip, "choice": "D", "listened_s": 0.0, "seconds_to_vote": 0.1}
        page = site.client.get(f"/a/{slow}/c/{slow_clip}").text
        from tests.annotate.test_app import clip_data

        token = clip_data(page)["form_token"]
        r = site.client.post(f"/a/{slow}/vote", json=data, headers={"X-DNIA-Form": token})
        assert r.status_code == 200
        again = [r for r in site.store.rows() if r["annotator"] == "slow"]
        assert [(r["choice"], r["heard"]) for r in again] == [("D", True)]
        assert {a["name"]: a["unheard"] for a in site.store.annotators()} == {"quick": 2, "slow": 0}
        admin = site.client.get(f"/admin/{site.admin}").text
        assert "<th>unheard</th>" in admin and "left out" in admin
    finally:
        site.store.close()


def test_no_clip_is_served_to_more_listeners_than_the_cap(tmp_path: Path) -> None:
    site = _site(tmp_path, votes_per_clip=2, time_limit_s=60.0)
    try:
        tokens = [site.invite(f"p{i}") for i in range(20)]
        served = [site.current(t)[0] for t in tokens]  # everyone opens a clip before anyone votes
        for t in tokens:
            assert site.vote(t).status_code == 200
        per_clip = {c: served.count(c) for c in set(served)}
        assert max(per_clip.values()) <= 2, per_clip
        assert max(site.store.counts().values()) <= 2
    finally:
        site.store.close()


def test_a_fill_that_changes_voted_choices_is_refused_unless_discard_votes(
    tmp_path: Path,
) -> None:
    import hashlib

    from dnia.ingest.recordings import fill_annotation
    from dnia.voted_clips import VotesWouldChange
    from tests.ingest.test_recordings import CHOICES, recordings_root

    root = recordings_root(tmp_path)
    fill_annotation(root, {"hallway_01": {"choices": CHOICES}, "hallway_02": {"choices": CHOICES}})
    shown = Meaning(choices_sha256=choices_sha256(CHOICES), heard=True)
    store = VoteStore.for_root(root)
    for name in ("a", "b"):
        person = store.annotator(store.invite(name))
        assert person is not None
        store.cast(
            person.id, "hallway_01", "A", shown_order="ABCDE", listened_s=1.0,
            seconds_to_vote=2.0, settings={}, meaning=shown,
        )  # fmt: skip
    store.close()
    new = [f"other {c}" for c in CHOICES[:4]] + [CHOICES[4]]
    annotation = root / "annotation.csv"
    before = hashlib.sha256(annotation.read_bytes()).hexdigest()
    with pytest.raises(VotesWouldChange, match=r"1 clips .* new choices \(hallway_01\)"):
        fill_annotation(root, {"hallway_01": {"choices": new}, "hallway_02": {"choices": new}})
    assert hashlib.sha256(annotation.read_bytes()).hexdigest() == before
    # A clip nobody voted on may change; the voted one only with discard_votes.
    assert fill_annotation(root, {"hallway_02": {"choices": new}}) == 1
    assert (
        fill_annotation(root, {"hallway_01": {"choices": new}}, discard_votes=set_aside_votes) == 1
    )
    store = VoteStore.for_root(root, read_only=True)
    assert [r.discarded for r in store.records()] == [True, True]
    store.close()
    evidence = read_evidence(root)
    assert evidence is not None and evidence.votes == ()
    assert "2 set aside with --discard-votes (hallway_01)" in evidence.notes[0]
