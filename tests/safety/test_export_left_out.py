"""Exports say how many votes they leave out, and ``--keep-unheard`` counts the unheard.

``dnia export`` (every format: it builds the loader's tables) leaves out
votes cast before the clip could have been heard, cast on other option
texts than the clip's current ones, or set aside, with one note saying how
many and why; ``--keep-unheard`` counts the unheard ones.  ``dnia annotate
export`` writes every vote and says in one line how many the readers leave
out (issue 26 items 3 and 13).
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import pytest

pytest.importorskip("sqlalchemy", reason="the annotate extra is not installed")

from click.testing import CliRunner, Result

from dnia.annotate.store import VoteStore
from dnia.annotate.vote_rows import Meaning
from dnia.cli import main
from dnia.labels import choices_sha256
from dnia.root import open_root
from tests.annotate.study_roots import sample_root

OTHER = choices_sha256(["a", "b", "c", "d", "Ask another person near you for direction"])


def _cli(*args: str | Path) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture
def voted(tmp_path: Path, private_cache: Path) -> Path:
    """A root with, on LU_001: 2 heard votes for B, 1 unheard for C, 1 cast on other options;
    on VU_001: one vote for A whose hearing was not checked (stored before dnia checked)."""
    root = sample_root(tmp_path / "root")
    records = {r.clip_id: r for r in open_root(root).records()}
    current = choices_sha256(records["LU_001"].choices)
    unheard = Meaning(choices_sha256=current, heard=False, heard_reason="voted 0.10 s after")
    plan = [
        ("ann", "LU_001", "B", Meaning(choices_sha256=current, heard=True)),
        ("bo", "LU_001", "B", Meaning(choices_sha256=current, heard=True)),
        ("cy", "LU_001", "C", unheard),
        ("di", "LU_001", "D", Meaning(choices_sha256=OTHER, heard=True)),
        ("ann", "VU_001", "A", None),
    ]
    store = VoteStore.for_root(root)
    try:
        ids: dict[str, int] = {}
        for name, clip, letter, meaning in plan:
            if name not in ids:
                person = store.annotator(store.invite(name))
                assert person is not None
                ids[name] = person.id
            store.cast(
                ids[name], clip, letter, shown_order="ABCDE", listened_s=12.0,
                seconds_to_vote=13.0, settings={}, meaning=meaning,
            )  # fmt: skip
    finally:
        store.close()
    return root


def _votes_of(out: Path, clip: str) -> list[int]:
    for line in (out / "clips.jsonl").read_text(encoding="utf-8").splitlines():
        row = json.loads(line)
        if row["clip_id"] == clip:
            return [row[f"votes_{x}"] for x in "ABCDE"]
    raise AssertionError(f"no {clip} in {out}")


@pytest.mark.parametrize("fmt", ["jsonl", "csv"])
def test_dnia_export_says_what_it_left_out_and_keep_unheard_counts_them(
    voted: Path, tmp_path: Path, fmt: str
) -> None:
    out = tmp_path / f"out-{fmt}"
    res = _cli("export", voted, "--format", fmt, "--out", out, "--audio", "none", "-j", "1")
    assert res.exit_code == 0, res.output
    notes = [line for line in res.output.splitlines() if "votes left out" in line]
    assert len(notes) == 1, res.output
    assert "2 of 5 votes left out" in notes[0]
    assert "1 cast on other option texts" in notes[0] and "1 cast before the clip" in notes[0]
    if fmt == "jsonl":
        assert _votes_of(out, "LU_001") == [0, 2, 0, 0, 0]
    kept = tmp_path / f"kept-{fmt}"
    res = _cli(
        "export", voted, "--format", fmt, "--out", kept, "--audio", "none", "-j", "1",
        "--keep-unheard",
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert "1 of 5 votes left out: 1 cast on other option texts" in res.output
    if fmt == "jsonl":
        assert _votes_of(kept, "LU_001") == [0, 2, 1, 0, 0]


def test_annotate_export_writes_every_vote_and_says_how_many_the_readers_leave_out(
    voted: Path, tmp_path: Path
) -> None:
    out = tmp_path / "votes.csv"
    res = _cli("annotate", "export", voted, "--out", out)
    assert res.exit_code == 0, res.output
    lines = res.output.strip().splitlines()
    assert lines[0].startswith(f"wrote {out}: 5 votes on 2 clips by 4 listeners"), lines
    assert len(lines) == 2, lines
    assert "leave 2 of these 5 votes out" in lines[1]
    assert "1 cast before the clip could have been heard" in lines[1]
    assert "1 cast on other option texts" in lines[1]
    with out.open(newline="", encoding="utf-8") as f:
        rows = list(csv.DictReader(f))
    assert sorted(r["heard"] for r in rows) == ["", "false", "true", "true", "true"]
    # Nothing left out: no note.
    clean = sample_root(tmp_path / "clean")
    store = VoteStore.for_root(clean)
    person = store.annotator(store.invite("eve"))
    assert person is not None
    store.cast(person.id, "LU_002", "A", shown_order="ABCDE", listened_s=1.0,
               seconds_to_vote=2.0, settings={})  # fmt: skip
    store.close()
    res = _cli("annotate", "export", clean, "--out", tmp_path / "clean.csv")
    assert res.exit_code == 0 and len(res.output.strip().splitlines()) == 1, res.output
