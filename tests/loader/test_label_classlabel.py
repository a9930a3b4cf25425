"""``label`` is a ``ClassLabel(names=["A".."E"])`` wherever the clips table goes (issue 12,
item 1): stratified splits work on the loaded sample and on an hf export read by ``datasets``
alone, the letters stay in ``answer``, and a clip without a label yet has null ones."""

from __future__ import annotations

import warnings
from collections import Counter
from pathlib import Path

import datasets
import pytest

from dnia import load_dataset
from dnia.clips_table import clips_table
from dnia.export import export
from dnia.paths import sample_root
from dnia.sources import ClipRecord, read_annotation
from dnia.tables import hf_features
from dnia.vocabulary import LETTERS

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")


def _check_stratified(ds: datasets.Dataset) -> None:
    assert ds.features["label"] == datasets.ClassLabel(names=list(LETTERS))
    assert ds.features["label"].names == ["A", "B", "C", "D", "E"]
    assert [ds.features["label"].int2str(v) for v in ds["label"]] == ds["answer"]
    parts = ds.train_test_split(test_size=0.5, stratify_by_column="label", seed=0)
    whole = Counter(ds["label"])
    for part in parts.values():
        # Every label with two or more clips is in both halves, in proportion.
        got = Counter(part["label"])
        for label, n in whole.items():
            assert abs(got[label] - n / 2) <= 0.5, (label, got, whole)
    # The call as a user writes it, with the default test size.
    assert sum(p.num_rows for p in ds.train_test_split(stratify_by_column="label").values()) == (
        ds.num_rows
    )


def test_the_loaded_sample_stratifies_on_its_label() -> None:
    ds = load_dataset("dnia-sample", split="train")
    assert ds.num_rows == 10
    _check_stratified(ds)
    prompts = load_dataset("dnia-sample", "prompts", split="train")
    assert prompts.features["label"] == datasets.ClassLabel(names=list(LETTERS))
    by_clip = dict(zip(ds["clip_id"], ds["label"]))
    assert all(by_clip[c] == v for c, v in zip(prompts["clip_id"], prompts["label"]))


def test_an_hf_export_loaded_by_datasets_stratifies_on_its_label(tmp_path: Path) -> None:
    out = tmp_path / "hf"
    export(sample_root(), "hf", out)
    ds = datasets.load_dataset(str(out), split="train")
    _check_stratified(ds)
    prompts = datasets.load_dataset(str(out), "prompts", split="train")
    assert prompts.features["label"].names == list(LETTERS)


def test_pandas_keeps_the_letters_in_answer() -> None:
    df = load_dataset("dnia-sample", split="train").to_pandas()
    assert [LETTERS[v] for v in df["label"]] == list(df["answer"])


def test_a_clip_without_a_label_yet_has_null_label_answer_and_distribution() -> None:
    labelled, *_ = read_annotation(sample_root() / "annotation.csv")
    fresh = ClipRecord(
        clip_id="LU_900",
        audio_name="LU_900.wav",
        uncertainty="LU",
        transcription="Go straight and then, um, left.",
        choices=labelled.choices,
        answer="",
        row=12,
    )
    table = clips_table([labelled, fresh], votes={"LU_900": [0, 3, 1, 0, 0]})
    a, b = table.to_pylist()
    assert a["answer"] == labelled.answer and a["label"] == LETTERS.index(labelled.answer)
    # Without a label of its own, the clip takes the majority of its votes ...
    assert b["answer"] == "B" and b["label"] == 1
    assert b["label_source"] == "votes, smoothed eps=0.05" and b["votes"] == [0, 3, 1, 0, 0]
    # ... and none when the most-voted options tie.
    tied = clips_table([fresh], votes={"LU_900": [0, 2, 2, 0, 0]}).to_pylist()[0]
    assert tied["answer"] is None and tied["label"] is None and tied["votes"] == [0, 2, 2, 0, 0]
    bare = clips_table([fresh]).to_pylist()[0]
    assert bare["label"] is None and bare["label_distribution"] is None
    assert bare["label_source"] is None
    # datasets takes the null label as a ClassLabel value.
    features = hf_features("clips")
    rows = clips_table([labelled, fresh]).to_pydict()
    rows["uncertainty"] = [0, 0]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        ds = datasets.Dataset.from_dict(rows, features=features)
    assert ds.features["label"].names == list(LETTERS)
    assert ds["label"] == [LETTERS.index(labelled.answer), None]
