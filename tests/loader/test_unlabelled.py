"""``load_dataset`` on a root of new recordings (issue 15): clips not labelled yet load with
null type, label, answer and rho*, and no choices; listeners' votes give the label by
majority (a tie gives none); the prompts config leaves out clips not ready for a prompt."""

from __future__ import annotations

import warnings
from pathlib import Path

import pytest

from dnia import load_dataset
from dnia.ingest.recordings import fill_annotation, ingest_recordings
from dnia.labels import EPS
from dnia.loader import DniaWarning
from dnia.paths import sample_root
from dnia.sources import read_annotation
from tests.ingest.test_recordings import CLIPS, SOURCES, make_recordings, votes_csv

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.MissingDerivedWarning")


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """A root of three new recordings, nothing filled in."""
    out = tmp_path / "root"
    ingest_recordings(make_recordings(tmp_path / "recordings"), out)
    return out


def rows(ds) -> dict[str, dict]:
    (split,) = ds.values()  # no splits yet: one 'train'
    return {r["clip_id"]: r for r in split}


def test_unlabelled_clips_load_with_null_labels_and_no_choices(root: Path) -> None:
    ds = load_dataset("dnia", data_dir=str(root))
    got = rows(ds)
    assert sorted(got) == CLIPS
    for r in got.values():
        assert r["uncertainty"] is None and r["transcription"] == "" and r["choices"] == []
        assert r["answer"] is None and r["label"] is None
        assert r["label_distribution"] is None and r["label_source"] is None
        assert r["votes"] is None
        assert r["duration_s"] > 10 and r["sample_rate"] == 16000  # the audio is there
    (split,) = ds.values()
    assert split.features["label"].names == ["A", "B", "C", "D", "E"]


def test_votes_give_the_majority_label_and_a_tie_none(root: Path, tmp_path: Path) -> None:
    votes = votes_csv(tmp_path / "votes.csv", {"hallway_01": "BBD", "hallway_02": "ACE"})
    got = rows(load_dataset("dnia", data_dir=str(root), votes_path=str(votes)))
    one, tie, none = got["hallway_01"], got["hallway_02"], got["stairs"]
    assert (one["answer"], one["label"], one["votes"]) == ("B", 1, [0, 2, 0, 1, 0])
    assert one["label_source"] == f"votes, smoothed eps={EPS:g}"
    assert one["label_distribution"] == pytest.approx(
        [EPS / 3, 0.95 * 2 / 3, EPS / 3, 0.95 / 3, EPS / 3]
    )
    # A tie between the most-voted options: no label, but rho* from the votes all the same.
    assert (tie["answer"], tie["label"], tie["votes"]) == (None, None, [1, 0, 1, 0, 1])
    assert tie["label_source"] == f"votes, smoothed eps={EPS:g}"
    assert tie["label_distribution"] == pytest.approx(
        [0.95 / 3, EPS / 2, 0.95 / 3, EPS / 2, 0.95 / 3]
    )
    # No votes at all: nothing.
    assert none["label"] is None and none["label_distribution"] is None and none["votes"] is None


def test_prompts_config_leaves_out_the_clips_not_ready_with_a_warning(
    root: Path, tmp_path: Path
) -> None:
    with pytest.warns(DniaWarning, match="hallway_01, hallway_02, stairs have no transcription"):
        empty = load_dataset("dnia", "prompts", data_dir=str(root))
    assert sum(part.num_rows for part in empty.values()) == 0

    sample = {r.clip_id: r for r in read_annotation(sample_root() / "annotation.csv")}
    src = sample[SOURCES["stairs"]]
    fill_annotation(root, {"stairs": {"transcription": src.transcription, "choices": src.choices}})
    fill_annotation(root, {"hallway_01": {"transcription": "Walk out of the elevator."}})
    votes = votes_csv(tmp_path / "votes.csv", {"stairs": "CCA"})
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        prompts = load_dataset("dnia", "prompts", data_dir=str(root), votes_path=str(votes))
    left_out = [str(w.message) for w in caught if issubclass(w.category, DniaWarning)]
    assert any(
        "hallway_01, hallway_02 have no transcription or no choices yet" in m
        and "left out of the prompts config" in m
        for m in left_out
    ), left_out
    (split,) = prompts.values()
    assert set(split["clip_id"]) == {"stairs"}
    row = split[0]
    assert row["choices"] == list(src.choices)
    assert (row["answer"], row["label"], row["uncertainty"]) == ("C", 2, None)
    assert src.transcription in row["prompt"] and "A: " + src.choices[0] in row["prompt"]

    # The loader saw the filled annotation, not a cached table of the empty one.
    clips = rows(load_dataset("dnia", data_dir=str(root)))
    assert clips["stairs"]["transcription"] == src.transcription
    assert clips["hallway_01"]["transcription"] == "Walk out of the elevator."
    assert clips["hallway_01"]["choices"] == []
