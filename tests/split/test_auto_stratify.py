"""The default stratification of ``dnia split`` is the finest the data allows:
LU/VU x label, else LU/VU, else none, and the command says which (issue 12, item 12)."""

from __future__ import annotations

import shutil
from collections import Counter
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.errors import DniaError
from dnia.paths import sample_root
from dnia.sources import read_annotation
from dnia.split import SplitSpec, assign_splits, resolve_spec, split_root
from dnia.store import read_table
from tests.synth import annotation_csv, row


def split_cli(*args: str | Path):
    return CliRunner().invoke(main, ["split", *map(str, args)])


def first_line(result) -> str:
    return result.output.splitlines()[0]


@pytest.fixture
def sample_copy(tmp_path: Path) -> Path:
    """A copy of the sample's annotation: 10 clips, 5 LU and 5 VU, six LU/VU x label strata."""
    root = tmp_path / "sample"
    root.mkdir()
    shutil.copy(sample_root() / "annotation.csv", root / "annotation.csv")
    return root


def test_default_split_of_the_sample_falls_back_to_no_stratification(sample_copy: Path) -> None:
    result = split_cli(sample_copy)
    assert result.exit_code == 0, result.output
    line = first_line(result)
    assert (
        "10 clips, seed 0, ratios=0.8,0.1,0.1, stratified by nothing, the finest the data " in line
    )
    # It says why the finer one was refused: the smallest LU/VU stratum is too small.
    assert (
        "(not by uncertainty: stratum uncertainty=LU has 5 clips; ratios 0.8,0.1,0.1 need at "
        in line
    )
    assert "least 10 per stratum so that every split gets one (and 1 more stratum))" in line
    table, prov = read_table(sample_copy / "derived" / "splits.parquet", "splits")
    assert Counter(table.column("split").to_pylist()) == {"train": 8, "validation": 1, "test": 1}
    assert prov["stratify"] == [] and prov["stratify_chosen"] == "auto"
    assert prov["strategy"] == "ratios=0.8,0.1,0.1;stratify=none"
    assert prov["stratify_note"] == line.split("0.8,0.1,0.1, ", 1)[1]
    assert set(table.column("strategy").to_pylist()) == {prov["strategy"]}


def test_default_falls_back_to_lu_vu_when_labels_are_too_rare(sample_copy: Path) -> None:
    result = split_cli(sample_copy, "--ratios", "0.6,0.4")
    assert result.exit_code == 0, result.output
    line = first_line(result)
    assert (
        "stratified by uncertainty, the finest the data allows (not by uncertainty, label: " in line
    )
    assert "stratum uncertainty=LU, label=D has 1 clip; ratios 0.6,0.4 need at least 3 per " in line
    table, prov = read_table(sample_copy / "derived" / "splits.parquet", "splits")
    assert prov["stratify"] == ["uncertainty"]
    records = read_annotation(sample_copy / "annotation.csv")
    per = Counter(zip((r.uncertainty for r in records), table.column("split").to_pylist()))
    assert per == {("LU", "train"): 3, ("LU", "test"): 2, ("VU", "train"): 3, ("VU", "test"): 2}


def test_explicit_stratify_the_sample_cannot_satisfy_stays_an_error(sample_copy: Path) -> None:
    for cols, stratum in (
        ("uncertainty,label", "uncertainty=LU, label=D has 1 clip"),
        ("uncertainty", "uncertainty=LU has 5 clips"),
    ):
        result = split_cli(sample_copy, "--stratify", cols)
        assert result.exit_code == 2, result.output
        assert len(result.output.strip().splitlines()) == 1
        assert f"annotation.csv: stratum {stratum}; ratios 0.8,0.1,0.1 need at least 10" in (
            result.output
        )
        assert not (sample_copy / "derived").exists()
    # Explicitly none is what it says.
    result = split_cli(sample_copy, "--stratify", "none")
    assert result.exit_code == 0, result.output
    assert first_line(result).endswith("stratified by nothing (--stratify)")
    _, prov = read_table(sample_copy / "derived" / "splits.parquet", "splits")
    assert prov["stratify_chosen"] == "explicit" and prov["stratify"] == []


def test_too_few_clips_even_unstratified_is_an_error(tmp_path: Path) -> None:
    root = tmp_path / "nine"
    root.mkdir()
    (root / "annotation.csv").write_bytes(
        annotation_csv([row(f"LU_{i:03d}", annotation="B") for i in range(9)])
    )
    result = split_cli(root)
    assert result.exit_code == 2
    assert "annotation.csv: 9 clips; ratios 0.8,0.1,0.1 need at least 10 clips so that every " in (
        result.output
    )
    assert not (root / "derived").exists()
    assert split_cli(root, "--folds", "3").exit_code == 0


def test_the_real_annotation_keeps_the_full_stratification(shared_dnia: Path, tmp_path: Path):
    root = tmp_path / "full"
    root.mkdir()
    shutil.copy(shared_dnia / "annotation.csv", root / "annotation.csv")
    result = split_cli(root)
    assert result.exit_code == 0, result.output
    assert first_line(result).endswith("ratios=0.8,0.1,0.1, stratified by uncertainty, label")
    _, prov = read_table(root / "derived" / "splits.parquet", "splits")
    assert prov["stratify"] == ["uncertainty", "label"] and prov["stratify_chosen"] == "auto"
    # Ten folds need ten clips per stratum: the finest the 500 clips allow then is coarser,
    # and an explicit request for the full one names the stratum that is too small.
    records = read_annotation(root / "annotation.csv")
    smallest = min(Counter((r.uncertainty, r.answer) for r in records).values())
    spec, note = resolve_spec(records, SplitSpec(folds=smallest + 1))
    assert spec.stratify == ("uncertainty",)
    assert note.startswith("stratified by uncertainty, the finest the data allows (not by ")
    with pytest.raises(DniaError, match=f"has {smallest} clips; {smallest + 1} folds need"):
        assign_splits(records, SplitSpec(folds=smallest + 1, stratify=("uncertainty", "label")))


def test_the_library_resolves_the_default_the_same_way(sample_copy: Path) -> None:
    result = split_root(sample_copy)
    assert result.spec.stratify == ()
    assert result.stratify_note.startswith("stratified by nothing, the finest the data allows")
    records = read_annotation(sample_copy / "annotation.csv")
    assert assign_splits(records, SplitSpec()) == result.splits
    assert assign_splits(records, SplitSpec(stratify=())) == result.splits
