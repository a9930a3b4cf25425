"""The results JSONL: appends, a torn last line, corruption, locking, latest rows."""

from __future__ import annotations

import json

import pytest

from dnia.errors import DniaError
from dnia.eval.append_log import identity_key, identity_slug
from dnia.eval.results import (
    ResultsFile,
    item_sha256,
    read_results,
    read_rows,
    results_path,
)

IDENTITY = {"backend": "hf", "model": "/models/SmolLM2", "dtype": "float32"}


def row(clip: str, mode: str = "transcript", h: str = "h0", pick: int = 0) -> dict:
    return {
        "clip_id": clip,
        "mode": mode,
        "prompt_sha256": h,
        "logprobs": [-1.0, -2.0, -3.0, -4.0, -5.0],
        "rho": [0.6, 0.2, 0.1, 0.05, 0.05],
        "pick": pick,
        "label": 0,
        "uncertainty": "LU",
        "scorer": IDENTITY,
        "scorer_key": identity_key(IDENTITY),
    }


def test_identity_key_and_slug_are_stable():
    assert identity_key({"b": 1, "a": 2}) == identity_key({"a": 2, "b": 1})
    slug = identity_slug(IDENTITY)
    assert slug.startswith("hf-SmolLM2-") and len(slug.rsplit("-", 1)[1]) == 10
    assert results_path("/out", IDENTITY).name == slug + ".jsonl"


def test_append_read_and_skip_present_keys(tmp_path):
    path = tmp_path / "results" / "x.jsonl"
    with ResultsFile(path) as f:
        f.append([row("LU_001"), row("LU_002")])
        f.append([row("LU_002"), row("LU_003")])  # LU_002 already there: skipped
    assert [r["clip_id"] for r in read_rows(path)] == ["LU_001", "LU_002", "LU_003"]
    with ResultsFile(path) as f:
        assert len(f.rows) == 3 and len(f.keys) == 3
        f.append([row("LU_001")])
    assert len(read_rows(path)) == 3
    assert [r["clip_id"] for r in read_results(tmp_path)] == ["LU_001", "LU_002", "LU_003"]


def test_torn_last_line_is_dropped_and_cut_before_appending(tmp_path):
    path = tmp_path / "x.jsonl"
    with ResultsFile(path) as f:
        f.append([row("LU_001"), row("LU_002")])
    whole = path.read_bytes()
    torn = json.dumps(row("LU_003")).encode()[:57]  # a kill in the middle of a write
    path.write_bytes(whole + torn)
    assert [r["clip_id"] for r in read_rows(path)] == ["LU_001", "LU_002"]
    with ResultsFile(path) as f:
        assert len(f.rows) == 2
        f.append([row("LU_003")])
    lines = path.read_bytes().splitlines()
    assert len(lines) == 3
    assert [json.loads(x)["clip_id"] for x in lines] == ["LU_001", "LU_002", "LU_003"]


def test_complete_last_line_without_newline_is_kept(tmp_path):
    path = tmp_path / "x.jsonl"
    path.write_text(json.dumps(row("LU_001")) + "\n" + json.dumps(row("LU_002")))
    with ResultsFile(path) as f:
        assert len(f.rows) == 2
        f.append([row("LU_003")])
    assert [r["clip_id"] for r in read_rows(path)] == ["LU_001", "LU_002", "LU_003"]


def test_a_bad_line_before_the_last_is_an_error_naming_it(tmp_path):
    path = tmp_path / "x.jsonl"
    path.write_text(json.dumps(row("LU_001")) + "\n{oops\n" + json.dumps(row("LU_002")) + "\n")
    with pytest.raises(DniaError, match=r"x\.jsonl line 2: not a valid row"):
        read_rows(path)
    missing = dict(row("LU_001"))
    del missing["pick"]
    path.write_text(json.dumps(missing) + "\n" + json.dumps(row("LU_002")) + "\n")
    with pytest.raises(DniaError, match="missing pick"):
        read_rows(path)


def test_a_second_writer_is_refused(tmp_path):
    path = tmp_path / "x.jsonl"
    with (
        ResultsFile(path),
        pytest.raises(DniaError, match="another dnia eval is writing this file"),
    ):
        ResultsFile(path).__enter__()
    with ResultsFile(path):  # released on exit
        pass


def test_a_row_with_other_inputs_is_another_item(tmp_path):
    """The label, rho* and reasoning are in a row's key: a changed one is appended, not skipped."""
    path = tmp_path / "x.jsonl"
    relabelled = dict(row("LU_001"), label=3)
    other_star = dict(row("LU_001"), label_distribution=[0.2] * 5)
    with ResultsFile(path) as f:
        f.append([row("LU_001"), relabelled, other_star, dict(row("LU_001"), reasoning="r")])
        f.append([dict(row("LU_001")), dict(relabelled)])  # already there: skipped
    assert len(read_rows(path)) == 4
    assert item_sha256(row("LU_001")) == item_sha256(dict(row("LU_001"), reasoning=None))
    assert item_sha256(row("LU_001")) != item_sha256(row("LU_001", h="h1"))
    assert item_sha256(row("LU_001")) == item_sha256(row("LU_001", pick=3))  # an output


def test_non_finite_values_are_refused(tmp_path):
    bad = row("LU_001")
    bad["logprobs"] = [float("nan")] * 5
    with ResultsFile(tmp_path / "x.jsonl") as f, pytest.raises(ValueError):
        f.append([bad])


def test_a_refused_row_changes_nothing(tmp_path):
    bad = row("LU_002")
    bad["rho"] = [float("inf")] * 5
    with ResultsFile(tmp_path / "x.jsonl") as f:
        f.append([row("LU_001")])
        with pytest.raises(ValueError):
            f.append([bad, row("LU_003")])
        assert [r["clip_id"] for r in f.rows] == ["LU_001"]
        f.append([row("LU_002"), row("LU_003")])
    assert [r["clip_id"] for r in read_rows(tmp_path / "x.jsonl")] == ["LU_001", "LU_002", "LU_003"]
