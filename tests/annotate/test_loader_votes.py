"""``load_dataset``, ``dnia export`` and ``dnia eval`` take rho* from the root's own votes."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia import load_dataset
from dnia.annotate.evidence import read_evidence, smooth_posterior
from dnia.cli import main
from dnia.errors import DniaError
from dnia.labels import EPS
from tests.annotate.study_roots import cast_votes, sample_root

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.MissingDerivedWarning")

# Five listeners; clip LU_001 split 3 B / 2 C, VU_001 all five on E, and one contrarian.
PLAN = {
    "l1": {"LU_001": "B", "VU_001": "E"},
    "l2": {"LU_001": "B", "VU_001": "E"},
    "l3": {"LU_001": "B", "VU_001": "E"},
    "l4": {"LU_001": "C", "VU_001": "E"},
    "l5": {"LU_001": "C", "VU_001": "E"},
}


def _rows(ds: object) -> dict[str, dict]:
    table = ds["train"]  # type: ignore[index]
    return {r["clip_id"]: r for r in table}


@pytest.fixture
def voted(tmp_path: Path, private_cache: Path) -> Path:
    root = sample_root(tmp_path / "root")
    cast_votes(root, PLAN)
    return root


def test_a_root_with_votes_gives_their_distribution_with_no_option(voted: Path) -> None:
    rows = _rows(load_dataset("dnia", data_dir=str(voted)))
    lu, vu = rows["LU_001"], rows["VU_001"]
    assert lu["votes"] == [0, 3, 2, 0, 0]
    assert lu["label_source"] == f"votes, smoothed eps={EPS:g}"
    assert lu["label_distribution"] == pytest.approx(
        [EPS / 3, 0.95 * 3 / 5, 0.95 * 2 / 5, EPS / 3, EPS / 3]
    )
    assert vu["votes"] == [0, 0, 0, 0, 5]
    assert vu["label_distribution"] == pytest.approx([EPS / 4] * 4 + [1 - EPS])
    # Reading a database nobody has open leaves nothing beside it (no -wal, -shm).
    assert sorted(p.name for p in (voted / "votes").iterdir()) == ["votes.sqlite"]
    others = [r for c, r in rows.items() if c not in ("LU_001", "VU_001")]
    assert others and all(r["label_source"].startswith("majority") for r in others)
    assert all(r["votes"] is None for r in others)


def test_a_new_vote_reaches_the_next_load_and_a_csv_overrides(voted: Path, tmp_path: Path) -> None:
    assert _rows(load_dataset("dnia", data_dir=str(voted)))["LU_001"]["votes"] == [0, 3, 2, 0, 0]
    cast_votes(voted, {"l6": {"LU_001": "A", "LU_002": "D"}})
    rows = _rows(load_dataset("dnia", data_dir=str(voted)))
    assert rows["LU_001"]["votes"] == [1, 3, 2, 0, 0]  # the cache did not serve the old table
    assert rows["LU_001"]["label_source"] == "votes, smoothed eps=0.05"
    csv_path = tmp_path / "other.csv"
    csv_path.write_text("clip_id,annotator,choice\nVU_002,x,A\nVU_002,y,A\n", encoding="utf-8")
    over = _rows(load_dataset("dnia", data_dir=str(voted), votes_path=str(csv_path)))
    assert over["VU_002"]["votes"] == [2, 0, 0, 0, 0]
    assert over["LU_001"]["votes"] is None and over["LU_001"]["label_source"].startswith("majority")


def test_votes_csv_in_votes_folder_is_read_without_a_database(
    tmp_path: Path, private_cache: Path
) -> None:
    root = sample_root(tmp_path / "root")
    (root / "votes").mkdir()
    (root / "votes" / "votes.csv").write_text(
        "clip_id,annotator,choice,shown_order\n"
        + "".join(f"LU_003,p{i},{'ABCDE'[i % 5]},ABCDE\n" for i in range(10)),
        encoding="utf-8",
    )
    rows = _rows(load_dataset("dnia", data_dir=str(root)))
    assert rows["LU_003"]["votes"] == [2, 2, 2, 2, 2]
    assert rows["LU_003"]["label_source"] == "votes"
    assert rows["LU_003"]["label_distribution"] == pytest.approx([0.2] * 5)


def test_rho_dawid_skene_gives_the_posterior(voted: Path) -> None:
    rows = _rows(load_dataset("dnia", data_dir=str(voted), rho="dawid-skene"))
    lu = rows["LU_001"]
    assert lu["label_source"].startswith("dawid-skene")
    assert math.isclose(sum(lu["label_distribution"]), 1.0, rel_tol=1e-9)
    assert min(lu["label_distribution"]) > 0
    assert lu["label_distribution"][1] > lu["label_distribution"][2]  # B over C, as 3 to 2
    assert rows["VU_001"]["label_distribution"][4] > 0.9
    assert rows["LU_002"]["label_source"].startswith("majority")
    with pytest.raises(DniaError, match="rho 'dawid'"):
        load_dataset("dnia", data_dir=str(voted), rho="dawid")


def test_dawid_skene_without_votes_is_an_error(tmp_path: Path, private_cache: Path) -> None:
    root = sample_root(tmp_path / "root")
    with pytest.raises(DniaError, match="needs votes"):
        load_dataset("dnia", data_dir=str(root), rho="dawid-skene")


def test_smoothing_a_posterior_keeps_it_a_distribution() -> None:
    kept, source = smooth_posterior([0.2, 0.2, 0.2, 0.2, 0.2])
    assert source == "dawid-skene" and kept == [0.2] * 5
    p, source = smooth_posterior([1.0, 0.0, 0.0, 0.0, 0.0])
    assert source == "dawid-skene, smoothed eps=0.05"
    assert p == pytest.approx([0.96, 0.01, 0.01, 0.01, 0.01]) and sum(p) == pytest.approx(1.0)


def test_a_damaged_votes_database_is_a_one_line_error(tmp_path: Path, private_cache: Path) -> None:
    root = sample_root(tmp_path / "root")
    (root / "votes").mkdir()
    (root / "votes" / "votes.sqlite").write_bytes(b"not a database at all" * 100)
    with pytest.raises(DniaError, match=r"votes\.sqlite"):
        read_evidence(root)


def test_export_and_eval_take_the_roots_votes(voted: Path, tmp_path: Path) -> None:
    out = tmp_path / "jsonl"
    res = CliRunner().invoke(main, ["export", str(voted), "--format", "jsonl", "--out", str(out)])
    assert res.exit_code == 0, res.output
    clips = {json.loads(x)["clip_id"]: json.loads(x) for x in (out / "clips.jsonl").open()}
    assert clips["LU_001"]["votes_B"] == 3 and clips["LU_001"]["label_source"].startswith("votes")
    ds_out = tmp_path / "jsonl-ds"
    res = CliRunner().invoke(
        main,
        ["export", str(voted), "--format", "jsonl", "--out", str(ds_out), "--rho", "dawid-skene"],
    )
    assert res.exit_code == 0, res.output
    ds = {json.loads(x)["clip_id"]: json.loads(x) for x in (ds_out / "clips.jsonl").open()}
    assert ds["LU_001"]["label_source"].startswith("dawid-skene")
    ev = tmp_path / "eval"
    res = CliRunner().invoke(
        main,
        [
            "eval",
            str(voted),
            "--model",
            "baseline:always-A",
            "--modes",
            "transcript",
            "--out",
            str(ev),
        ],
    )
    assert res.exit_code == 0, res.output
    lines = [json.loads(x) for x in next((ev / "results").glob("*.jsonl")).open()]
    row = next(r for r in lines if r["clip_id"] == "LU_001")
    assert row["label_source"] == clips["LU_001"]["label_source"]
    assert row["label_distribution"] == pytest.approx([clips["LU_001"][f"p_{x}"] for x in "ABCDE"])
