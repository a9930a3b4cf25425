"""``--limit N`` is N clips per LU/VU group, as lm-eval's ``--limit`` on the exported tasks;
``--limit-total N`` is the first N clips."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.errors import DniaError
from dnia.eval.results import read_rows, results_files
from dnia.eval.run.selection import select_clips
from dnia.paths import sample_root
from dnia.sources import read_annotation
from tests.synth import load_script


def clip_ids(out: Path) -> list[str]:
    (path,) = results_files(out)
    seen: list[str] = []
    for row in read_rows(path):
        if row["clip_id"] not in seen:
            seen.append(row["clip_id"])
    return seen


def run_cli(*args: str):
    return CliRunner().invoke(main, ["eval", *args], catch_exceptions=False)


def test_limit_takes_the_first_n_clips_of_each_group(shared_dnia):
    records = read_annotation(shared_dnia / "annotation.csv")
    lu = [r.clip_id for r in records if r.uncertainty == "LU"]
    vu = [r.clip_id for r in records if r.uncertainty == "VU"]
    assert [r.clip_id for r in select_clips(records, limit=3)] == lu[:3] + vu[:3]
    # The real annotation lists its 285 LU clips first: the first clips are all LU.
    assert [r.clip_id for r in select_clips(records, limit_total=3)] == lu[:3]
    assert len(select_clips(records, limit=250)) == 250 + 215
    with pytest.raises(DniaError, match="exclusive"):
        select_clips(records, limit=1, limit_total=1)


@pytest.mark.parametrize(
    ("option", "expected"),
    [
        ("--limit", ["LU_001", "LU_002", "VU_001", "VU_002"]),
        ("--limit-total", ["LU_001", "LU_002"]),
    ],
)
def test_dnia_eval_selects_the_clips(tmp_path, option, expected):
    out = tmp_path / "out"
    result = run_cli(
        str(sample_root()), "-m", "baseline:always-A", "-o", str(out), option, "2", "--no-report"
    )
    assert result.exit_code == 0, result.output
    assert clip_ids(out) == expected
    assert f"({len(expected)} clips)" in result.output


def test_both_limits_are_a_usage_error(tmp_path):
    result = run_cli(
        str(sample_root()), "-m", "baseline:always-A", "-o", str(tmp_path / "o"),
        "--limit", "1", "--limit-total", "1",
    )  # fmt: skip
    assert result.exit_code == 2
    assert result.output.strip().splitlines() == [
        "dnia: error: --limit (clips per LU/VU group) and --limit-total (first clips) are "
        "exclusive: give one"
    ]
    assert not (tmp_path / "o").exists()


@pytest.mark.slow
def test_lm_eval_limit_selects_the_clips_dnia_eval_limit_selects(tmp_path, tiny_lm_folder):
    """Export the lm-eval tasks of a split root, run lm-eval --limit 2 on a tiny model, and
    compare the clips it scored per subtask with those of ``dnia eval --limit 2``."""
    lm_eval = pytest.importorskip("lm_eval")
    from lm_eval.tasks import TaskManager

    from dnia.export import export

    root = tmp_path / "root"
    shutil.copytree(sample_root(), root)
    # A split that puts LU_002, LU_003, VU_001..VU_003 in "test", after "train" (seed 0):
    # the exported tasks must still list their clips in annotation order.
    split = CliRunner().invoke(
        main, ["split", str(root), "--ratios", "0.5,0.5", "--stratify", "none", "--seed", "0"]
    )
    assert split.exit_code == 0, split.output
    tasks = tmp_path / "tasks"
    export(root, "lm-eval", tasks, modes=["transcript"])
    results = lm_eval.simple_evaluate(
        model="hf",
        model_args=f"pretrained={tiny_lm_folder},dtype=float32",
        tasks=["dnia_transcript"],
        task_manager=TaskManager(include_path=str(tasks)),
        limit=2,
        log_samples=True,
        batch_size=4,
        device="cpu",
    )
    theirs = {
        kind: [s["doc"]["clip_id"] for s in sorted(samples, key=lambda s: s["doc_id"])]
        for kind, samples in (
            (k, results["samples"][f"dnia_transcript_{k.lower()}"]) for k in ("LU", "VU")
        )
    }
    out = tmp_path / "out"
    result = run_cli(str(root), "-m", "baseline:always-A", "-o", str(out), "--limit", "2")
    assert result.exit_code == 0, result.output
    ours = clip_ids(out)
    assert theirs == {
        "LU": [c for c in ours if c.startswith("LU")],
        "VU": [c for c in ours if c.startswith("VU")],
    }
    assert ours == ["LU_001", "LU_002", "VU_001", "VU_002"]


def test_bench_eval_selects_the_clips_dnia_eval_selects(shared_dnia):
    bench = load_script("bench_eval")
    annotation = shared_dnia / "annotation.csv"
    records = read_annotation(annotation)
    for limit, total in ((3, None), (None, 3), (300, None)):
        mine = bench.records_for(annotation, limit, total)
        assert [r.clip_id for r in mine] == [
            r.clip_id for r in select_clips(records, limit=limit, limit_total=total)
        ]
    assert [r.clip_id for r in bench.records_for(annotation, 2, None)] == [
        "LU_001", "LU_002", "VU_001", "VU_002"
    ]  # fmt: skip
    with pytest.raises(SystemExit, match="exclusive"):
        bench.records_for(annotation, 1, 1)
