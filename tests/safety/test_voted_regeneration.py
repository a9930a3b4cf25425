"""A run that would re-write voted clips' texts stops before any model loads (issue 26 item 3).

``dnia options --force`` generates every clip's options again and
``dnia transcribe --fill`` (with ``--force``, or a new model) transcribes
again: the new texts are not known until a model ran.  Where listeners voted
on a clip whose choices (or shown transcription) the run would re-write, it
is refused up front, naming the clips: exit 2, one line, every file of the
root unchanged (``derived/`` included), no model loaded (a generator that
cannot load gives the same refusal).  ``--discard-votes`` lets it run and sets
the votes aside.  Votes in ``ROOT/votes/votes.csv`` count as those in the
database; ``options`` and ``transcribe`` take no ``--db`` (said in
:mod:`dnia.voted_clips`).
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

pytest.importorskip("sqlalchemy", reason="the annotate extra is not installed")

from click.testing import CliRunner, Result

from dnia.annotate.store import VoteStore
from dnia.annotate.vote_rows import Meaning
from dnia.annotate.votes_csv import votes_csv_text
from dnia.cli import main
from dnia.ingest.recordings import fill_annotation
from dnia.labels import choices_sha256, text_sha256
from dnia.root import open_root
from tests.eval.conftest import tiny_lm, tiny_lm_folder  # noqa: F401 (fixtures)
from tests.ingest.test_recordings import recordings_root

#: The random tiny model's sets pass with the fallback pinned; short fields keep it quick.
PINNED = ["--pin-fallback", "--retries", "4", "--reasoning-max-chars", "60"]
PINNED += ["--option-max-chars", "30", "--shape", "no-cue", "--no-progress"]
TEXTS = {
    "hallway_01": "go to the second door on the left",
    "hallway_02": "the lift is behind the stairs",
    "stairs": "take the stairs up one floor",
}


def _cli(*args: str | Path) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def _hashes(root: Path) -> dict[str, str]:
    """sha256 of every file under ``root`` (hidden ones and ``derived/`` included)."""
    return {
        str(p.relative_to(root)): hashlib.sha256(p.read_bytes()).hexdigest()
        for p in sorted(root.rglob("*"))
        if p.is_file()
    }


def _vote(root: Path, clip: str, *, transcript: bool, names: tuple[str, ...] = ("ann", "bo")):
    """Votes of ``names`` on ``clip`` as the server stores them, cast on its current texts."""
    rec = {r.clip_id: r for r in open_root(root).records()}[clip]
    meaning = Meaning(
        choices_sha256=choices_sha256(rec.choices) if rec.choices else None,
        transcript_sha256=text_sha256(rec.transcription) if transcript else None,
        heard=True,
    )
    store = VoteStore.for_root(root)
    try:
        for name in names:
            person = store.annotator(store.invite(name))
            assert person is not None
            store.cast(
                person.id, clip, "B", shown_order="ABCDE", listened_s=9.0,
                seconds_to_vote=10.0, settings={}, meaning=meaning,
            )  # fmt: skip
    finally:
        store.close()


def _refused(res: Result, *words: str) -> None:
    assert res.exit_code == 2, res.output
    lines = res.output.strip().splitlines()
    assert len(lines) == 1, res.output
    assert "Traceback" not in res.output
    for w in words:
        assert w in lines[0], lines[0]


@pytest.fixture
def generated(tmp_path: Path, tiny_lm_folder: Path, private_cache: Path) -> tuple[Path, str]:  # noqa: F811
    """A recordings root with transcriptions and the tiny model's choices filled in."""
    root = recordings_root(tmp_path)
    fill_annotation(root, {c: {"transcription": t} for c, t in TEXTS.items()})
    spec = f"hf:{tiny_lm_folder}"
    res = _cli("options", root, "--generator", spec, *PINNED)
    assert res.exit_code == 0, res.output
    assert all(len(r.choices) == 5 for r in open_root(root).records())
    return root, spec


def test_options_force_on_voted_clips_is_refused_before_any_model_loads(
    generated: tuple[Path, str], tmp_path: Path
) -> None:
    root, spec = generated
    _vote(root, "hallway_02", transcript=False)
    before = _hashes(root)
    assert "derived/options.parquet" in before
    res = _cli("options", root, "--generator", spec, "--force", *PINNED)
    _refused(res, "new choices into 1 clips", "(hallway_02)", "--discard-votes")
    assert _hashes(root) == before
    # The refusal comes before the generator loads: one that cannot load is refused the same.
    res = _cli("options", root, "--generator", f"hf:{tmp_path / 'no-model'}", "--force", *PINNED)
    _refused(res, "(hallway_02)")
    assert _hashes(root) == before
    # Without --force the cached answers are the same texts: nothing changes, exit 0.
    res = _cli("options", root, "--generator", spec, *PINNED)
    assert res.exit_code == 0, res.output
    assert _hashes(root)["annotation.csv"] == before["annotation.csv"]


def test_votes_in_the_roots_votes_csv_are_seen_and_discard_votes_lets_it_run(
    generated: tuple[Path, str],
) -> None:
    root, spec = generated
    _vote(root, "stairs", transcript=False, names=("cy",))
    store = VoteStore.for_root(root, read_only=True)
    csv_text = votes_csv_text(list(store.rows()))
    store.close()
    for p in (root / "votes").glob("votes.sqlite*"):
        p.unlink()
    (root / "votes" / "votes.csv").write_text(csv_text, encoding="utf-8")
    before = _hashes(root)
    res = _cli("options", root, "--generator", spec, "--force", *PINNED)
    _refused(res, "new choices into 1 clips", "(stairs)")
    assert _hashes(root) == before
    # A votes CSV cannot be changed: with --discard-votes the run goes on and its votes on
    # the old texts no longer match (the loader leaves them out).
    res = _cli("options", root, "--generator", spec, "--force", "--discard-votes", *PINNED)
    assert res.exit_code in (0, 1), res.output
    assert (root / "votes" / "votes.csv").read_text(encoding="utf-8") == csv_text


def test_discard_votes_sets_the_database_votes_aside(generated: tuple[Path, str]) -> None:
    root, spec = generated
    _vote(root, "hallway_01", transcript=False)
    res = _cli("options", root, "--generator", spec, "--force", "--discard-votes", *PINNED)
    assert res.exit_code in (0, 1), res.output
    store = VoteStore.for_root(root, read_only=True)
    try:
        records = store.records()
    finally:
        store.close()
    new = {r.clip_id: r for r in open_root(root).records()}["hallway_01"]
    changed = choices_sha256(new.choices) != records[0].choices_sha256
    # Set aside where the texts changed (a forced greedy rerun may write the same ones).
    assert [r.discarded for r in records] == [changed, changed]


def test_transcribe_fill_force_on_clips_voted_with_the_text_shown_is_refused(
    tmp_path: Path,
) -> None:
    root = recordings_root(tmp_path)
    res = _cli("transcribe", root, "--fill", "-j", "1")
    assert res.exit_code == 0, res.output
    _vote(root, "stairs", transcript=True)
    _vote(root, "hallway_01", transcript=False, names=("di",))  # not shown: may change
    before = _hashes(root)
    res = _cli("transcribe", root, "--fill", "--force", "-j", "1")
    _refused(res, "new transcriptions into 1 clips", "(stairs)", "--discard-votes")
    assert _hashes(root) == before
    # Any other refusal leaves the root as it was too.
    res = _cli("transcribe", root, "--fill", "--force", "--model", "small.en.missing", "-j", "1")
    assert res.exit_code == 2 and "Traceback" not in res.output, res.output
    assert _hashes(root) == before
