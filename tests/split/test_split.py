"""``dnia split``: deterministic, stratified, grouped splits with provenance."""

from __future__ import annotations

import csv
import io
import shutil
import subprocess
import sys
from collections import Counter, defaultdict
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner
from hypothesis import given, settings
from hypothesis import strategies as st

from dnia.cli import main
from dnia.clips_table import read_splits
from dnia.errors import DniaError
from dnia.sources import ClipRecord, read_annotation
from dnia.split import SplitSpec, assign_splits, split_root
from dnia.store import read_table
from tests.synth import annotation_csv, row


@pytest.fixture
def full_root(shared_dnia: Path, tmp_path: Path) -> Path:
    """A root holding a copy of the real 500-row annotation (no audio needed)."""
    root = tmp_path / "full"
    root.mkdir()
    shutil.copy(shared_dnia / "annotation.csv", root / "annotation.csv")
    return root


def split_cli(*args: str):
    return CliRunner().invoke(main, ["split", *args])


def strata(records, columns=("uncertainty", "answer")):
    return [tuple(getattr(r, c) for c in columns) for r in records]


def assert_within_one_clip(records, splits, names, fractions):
    """Every split's count per LU/VU x label stratum is within one clip of the ideal."""
    per = defaultdict(Counter)
    for key, s in zip(strata(records), splits):
        per[key][s] += 1
    for key, counts in per.items():
        n = sum(counts.values())
        for name, f in zip(names, fractions):
            assert abs(counts[name] - n * f) < 1, (key, name, counts[name], n * f)
    totals = Counter(splits)
    for name, f in zip(names, fractions):
        assert abs(totals[name] - len(records) * f) < 1, (name, totals[name])


def test_default_split_of_the_release_is_stratified_and_written(full_root):
    result = split_cli(str(full_root))
    assert result.exit_code == 0, result.output
    table, prov = read_table(full_root / "derived" / "splits.parquet", "splits")
    records = read_annotation(full_root / "annotation.csv")
    assert table.column("clip_id").to_pylist() == [r.clip_id for r in records]
    splits = table.column("split").to_pylist()
    assert_within_one_clip(records, splits, ("train", "validation", "test"), (0.8, 0.1, 0.1))
    assert Counter(splits) == {"train": 400, "validation": 50, "test": 50}
    assert set(table.column("seed").to_pylist()) == {0}
    assert prov["seed"] == 0 and prov["ratios"] == [0.8, 0.1, 0.1]
    assert prov["stratify"] == ["uncertainty", "label"]
    assert prov["strategy"] == "ratios=0.8,0.1,0.1;stratify=uncertainty,label"
    assert prov["stratify_chosen"] == "auto"
    assert prov["stratify_note"] == "stratified by uncertainty, label"
    assert "seed 0, ratios=0.8,0.1,0.1, stratified by uncertainty, label\n" in result.output
    assert set(table.column("strategy").to_pylist()) == {prov["strategy"]}
    # The printed table: one row per LU/VU x label with the counts per split, and totals.
    lines = result.output.splitlines()
    assert lines[1].split() == ["type", "label", "train", "validation", "test", "total"]
    assert lines[-1].split() == ["all", "400", "50", "50", "500"]
    vu_b = next(line.split() for line in lines if line.split()[:2] == ["VU", "B"])
    assert int(vu_b[-1]) == 64 and sum(map(int, vu_b[2:5])) == 64
    # The CSV twin holds the same rows; the clips table reads the split back.
    rows = list(csv.DictReader(io.StringIO((full_root / "derived" / "splits.csv").read_text())))
    assert [(r["clip_id"], r["split"]) for r in rows] == list(
        zip(table.column("clip_id").to_pylist(), splits)
    )
    assert read_splits(full_root / "derived" / "splits.parquet")[records[0].clip_id] == splits[0]


@pytest.mark.parametrize("seed", [0, 1, 7, 12345])
def test_every_seed_keeps_each_stratum_within_one_clip(shared_dnia, seed):
    records = read_annotation(shared_dnia / "annotation.csv")
    for spec in (SplitSpec(seed=seed), SplitSpec(seed=seed, ratios=(0.7, 0.3))):
        splits = assign_splits(records, spec)
        assert_within_one_clip(records, splits, spec.names, spec.fractions)
    spec = SplitSpec(seed=seed, folds=5)
    splits = assign_splits(records, spec)
    assert_within_one_clip(records, splits, spec.names, spec.fractions)


def test_same_inputs_give_the_same_bytes_and_seeds_differ(full_root, tmp_path):
    assert split_cli(str(full_root), "--seed", "3").exit_code == 0
    first = {p.name: p.read_bytes() for p in (full_root / "derived").iterdir()}
    assert sorted(first) == ["splits.csv", "splits.parquet"]
    assert split_cli(str(full_root), "--seed", "3").exit_code == 0
    assert {p.name: p.read_bytes() for p in (full_root / "derived").iterdir()} == first
    # Another copy elsewhere, same bytes.
    other = tmp_path / "elsewhere"
    other.mkdir()
    shutil.copy(full_root / "annotation.csv", other / "annotation.csv")
    assert split_cli(str(other), "--seed", "3").exit_code == 0
    assert (other / "derived" / "splits.parquet").read_bytes() == first["splits.parquet"]
    assert split_cli(str(other), "--seed", "4").exit_code == 0
    a = read_splits(full_root / "derived" / "splits.parquet")
    b = read_splits(other / "derived" / "splits.parquet")
    assert sum(a[k] != b[k] for k in a) > 50


def test_assignment_does_not_depend_on_row_order(shared_dnia):
    records = read_annotation(shared_dnia / "annotation.csv")
    spec = SplitSpec(seed=11)
    forward = dict(zip((r.clip_id for r in records), assign_splits(records, spec)))
    backward = dict(zip((r.clip_id for r in reversed(records)), assign_splits(records[::-1], spec)))
    assert forward == backward


def test_folds(full_root):
    result = split_cli(str(full_root), "--folds", "5", "--seed", "2")
    assert result.exit_code == 0, result.output
    table, prov = read_table(full_root / "derived" / "splits.parquet", "splits")
    assert Counter(table.column("split").to_pylist()) == {f"fold_{i}": 100 for i in range(5)}
    assert prov["folds"] == 5 and prov["ratios"] is None
    assert prov["strategy"] == "folds=5;stratify=uncertainty,label"


def test_too_small_stratum_is_a_clear_error(tmp_path):
    root = tmp_path / "small"
    root.mkdir()
    rows = [row(f"LU_{i:03d}", annotation="B") for i in range(30)]
    rows += [row(f"VU_{i:03d}", annotation="E") for i in range(4)]
    (root / "annotation.csv").write_bytes(annotation_csv(rows))
    result = split_cli(str(root), "--stratify", "uncertainty,label")
    assert result.exit_code == 2
    assert "stratum uncertainty=VU, label=E has 4 clips" in result.output
    assert "at least 10" in result.output
    assert len(result.output.strip().splitlines()) == 1
    assert not (root / "derived").exists()
    # Without the label in the strata, or with two splits of a half each, it is fine.
    assert split_cli(str(root), "--stratify", "uncertainty", "--ratios", "0.5,0.5").exit_code == 0


def test_early_release_is_too_small_for_the_default(early_release, tmp_path):
    root = tmp_path / "early"
    root.mkdir()
    shutil.copy(early_release / "annotation.csv", root / "annotation.csv")
    result = split_cli(str(root))
    assert result.exit_code == 2
    assert "annotation.csv: 6 clips; ratios 0.8,0.1,0.1 need at least 10 clips" in result.output
    assert "even unstratified" in result.output
    assert not (root / "derived").exists()
    explicit = split_cli(str(root), "--stratify", "uncertainty,label")
    assert explicit.exit_code == 2
    assert "stratum" in explicit.output and "has 1 clip;" in explicit.output


def write_with_speakers(shared_dnia: Path, root: Path, speakers: int = 20) -> dict[str, str]:
    """A copy of the release annotation with a made-up speaker column (clip index mod N)."""
    root.mkdir()
    text = (shared_dnia / "annotation.csv").read_text(encoding="utf-8-sig")
    reader = csv.DictReader(io.StringIO(text))
    rows = list(reader)
    buf = io.StringIO()
    w = csv.DictWriter(buf, [*reader.fieldnames, "Speaker"], lineterminator="\n")
    w.writeheader()
    who = {}
    for i, r in enumerate(rows):
        r["Speaker"] = f"spk{(i * 7) % speakers:02d}"
        who[Path(r["audio_name"]).stem] = r["Speaker"]
        w.writerow(r)
    (root / "annotation.csv").write_text(buf.getvalue(), encoding="utf-8")
    return who


def test_group_by_keeps_each_speaker_in_one_split(shared_dnia, tmp_path):
    root = tmp_path / "spk"
    who = write_with_speakers(shared_dnia, root)
    result = split_cli(str(root), "--group-by", "Speaker")
    assert result.exit_code == 0, result.output
    table, prov = read_table(root / "derived" / "splits.parquet", "splits")
    assert prov["group_by"] == "speaker"
    assert prov["strategy"].endswith(";group_by=speaker")
    placed = defaultdict(set)
    for cid, s in zip(table.column("clip_id").to_pylist(), table.column("split").to_pylist()):
        placed[who[cid]].add(s)
    assert all(len(v) == 1 for v in placed.values())
    sizes = Counter(table.column("split").to_pylist())
    assert abs(sizes["train"] - 400) <= 25 and sizes["validation"] > 0 and sizes["test"] > 0


def test_group_by_errors(shared_dnia, tmp_path):
    root = tmp_path / "spk"
    write_with_speakers(shared_dnia, root, speakers=2)
    result = split_cli(str(root), "--group-by", "speaker")
    assert result.exit_code == 2 and "2 distinct values" in result.output
    result = split_cli(str(root), "--group-by", "room")
    assert result.exit_code == 2
    assert "no column 'room'" in result.output and "speaker" in result.output


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--ratios", "0.8,0.3"], "sum to 1.1"),
        (["--ratios", "a,b"], "comma-separated"),
        (["--ratios", "1"], "expected 2"),
        (["--ratios", "0.9,0.1", "--folds", "3"], "not both"),
        (["--folds", "1"], "1"),
        (["--stratify", "uncertainty,type"], "twice"),
    ],
)
def test_usage_errors(full_root, args, message):
    result = split_cli(str(full_root), *args)
    assert result.exit_code == 2, result.output
    assert message in result.output
    assert not (full_root / "derived").exists()


def test_help_explains_group_by():
    out = subprocess.run(
        [sys.executable, "-m", "dnia.cli", "split", "--help"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    text = " ".join(out.split())
    assert "no speaker ids" in text and "inflate scores" in text
    assert "splits.parquet" in text and "splits.csv" in text


def record(i: int, uncertainty: str, answer: str) -> ClipRecord:
    return ClipRecord(
        f"{uncertainty}_{i:04d}",
        f"{uncertainty}_{i:04d}.wav",
        uncertainty,
        "t",
        ("a", "b", "c", "d", "e"),
        answer,
        i + 2,
    )


@settings(max_examples=40, deadline=None)
@given(
    sizes=st.lists(st.integers(10, 60), min_size=1, max_size=10),
    ratios=st.sampled_from([(0.8, 0.1, 0.1), (0.7, 0.15, 0.15), (0.5, 0.5), (0.6, 0.2, 0.2)]),
    seed=st.integers(0, 2**31),
)
def test_stratification_within_one_clip_for_any_strata(sizes, ratios, seed):
    records = []
    for k, n in enumerate(sizes):
        u, a = ("LU", "VU")[k % 2], "ABCDE"[k // 2]
        records += [record(len(records) + j, u, a) for j in range(n)]
    spec = SplitSpec(seed=seed, ratios=ratios)
    assert_within_one_clip(records, assign_splits(records, spec), spec.names, spec.fractions)


def test_duplicate_clip_ids_are_refused():
    records = [record(1, "LU", "A")] * 12
    with pytest.raises(DniaError, match="already used"):
        assign_splits(records, SplitSpec(stratify=()))


def test_parquet_metadata_is_the_provenance(full_root):
    split_root(full_root, SplitSpec(seed=5, ratios=(0.6, 0.2, 0.2)))
    meta = pq.read_schema(full_root / "derived" / "splits.parquet").metadata
    assert b"dnia" in meta
    _, prov = read_table(full_root / "derived" / "splits.parquet")
    assert prov["table"] == "splits" and prov["seed"] == 5 and prov["clips"] == 500
    assert prov["counts"] == {"train": 300, "validation": 100, "test": 100}
