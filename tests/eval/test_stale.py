"""Nothing stale is served: a changed label, rho*, scorer option or annotation re-scores,
and the report covers the current run's clips only (the run record ``current.json``)."""

from __future__ import annotations

import csv
import json
import logging
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.eval.metrics import kl_divergence
from dnia.eval.report import write_report
from dnia.eval.results import read_rows, results_files
from dnia.eval.run.current import record_path
from dnia.eval.run.runner import run_eval
from dnia.labels import distribution_from_votes
from dnia.paths import sample_root
from tests.eval.cue_root import make_cue_root
from tests.eval.tiny_models import build_long_tiny


def sample_copy(tmp_path: Path) -> Path:
    """The 10-clip sample root, copied so its annotation can be edited."""
    root = tmp_path / "root"
    shutil.copytree(sample_root(), root)
    return root


def edit_annotation(root: Path, *, label: str | None = None, keep: int | None = None) -> None:
    """Set every label to ``label`` and/or keep the first ``keep`` rows (the csv module)."""
    path = root / "annotation.csv"
    with open(path, newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        fields, rows = reader.fieldnames, list(reader)
    if label is not None:
        for row in rows:
            row["annotation"] = label
    if keep is not None:
        rows = rows[:keep]
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(rows)


def eval_cli(*args: str):
    result = CliRunner().invoke(main, ["eval", *args], catch_exceptions=False)
    return result


def summary_row(output: str, mode: str = "transcript") -> list[str]:
    return next(line for line in output.splitlines() if line.startswith(f"{mode} ")).split()


def current_of(out: Path) -> list[dict]:
    from dnia.eval.results import read_results
    from dnia.eval.run.current import current_rows

    return current_rows(out, read_results(out)).rows


def test_the_issue_scenario_labels_changed_then_rows_cut(tmp_path):
    root = sample_copy(tmp_path)
    ev = tmp_path / "EV"
    args = [str(root), "--model", "baseline:always-B", "--out", str(ev), "--no-progress"]
    first = eval_cli(*args)
    assert first.exit_code == 0, first.output
    # columns: mode, clips, scored, cached, re-scored, All, VU, LU
    assert summary_row(first.output)[:6] == ["transcript", "10", "10", "0", "0", "30.00%"]

    edit_annotation(root, label="B")
    again = eval_cli(*args)
    assert again.exit_code == 0, again.output
    # 3 clips were labelled B already: cached; the other 7 were stale and re-scored
    assert summary_row(again.output) == [
        "transcript", "10", "0", "3", "7", "100.00%", "100.00%", "100.00%",
    ]  # fmt: skip
    assert "7 cached results were stale" in again.output
    assert "Ignored 7 cached results for clips or inputs not in this run" in again.output
    fresh = eval_cli(str(root), "-m", "baseline:always-B", "-o", str(tmp_path / "fresh"))
    assert summary_row(fresh.output)[:6] == ["transcript", "10", "10", "0", "0", "100.00%"]

    edit_annotation(root, keep=3)  # LU_001 .. LU_003: no VU clip is left
    cut = eval_cli(*args)
    assert cut.exit_code == 0, cut.output
    assert summary_row(cut.output) == ["transcript", "3", "0", "3", "0", "100.00%", "-", "100.00%"]
    md = (ev / "report" / "report.md").read_text()
    assert "3 scored prompts, 3 clips, 1 model(s)" in md
    assert "Ignored 14 cached results for clips or inputs not in this run" in md
    assert "| `transcript` | 3 | 100.00% [100.0, 100.0] | - | 100.00% [100.0, 100.0] |" in md
    summary = json.loads((ev / "report" / "summary.json").read_text())
    assert summary["clips"] == 3 and summary["ignored_results"] == 14
    assert {c["group"] for c in summary["cells"]} == {"All", "LU"}  # no VU score
    assert summary["human_choices"]["All"] == {"A": 0, "B": 3, "C": 0, "D": 0, "E": 0}
    # 'dnia eval report DIR' alone reports the same: the folder's latest run
    alone = eval_cli("report", str(ev), "--out", str(tmp_path / "alone"), "--no-plots")
    assert alone.exit_code == 0, alone.output
    assert (tmp_path / "alone" / "report.md").read_text() == md
    # the rows of the three runs are all still in the results file (it is the cache)
    assert sum(len(read_rows(p)) for p in results_files(ev)) == 17


def write_votes(path: Path, votes: dict[str, str]) -> Path:
    """A votes CSV: for each clip, one vote per letter of the string (annotators a1, a2, ...)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["clip_id", "annotator", "choice"])
        for clip, letters in votes.items():
            for i, letter in enumerate(letters, start=1):
                w.writerow([clip, f"a{i}", letter])
    return path


def test_a_changed_votes_csv_rescores_the_clips_whose_rho_star_moved(tmp_path):
    root = sample_copy(tmp_path)
    out = tmp_path / "o"
    v1 = write_votes(tmp_path / "v1.csv", {"LU_001": "CCC", "LU_002": "BBA", "VU_001": "DDD"})
    v2 = write_votes(tmp_path / "v2.csv", {"LU_001": "CCA", "LU_002": "BBA", "VU_001": "DDD"})
    first = run_eval(root, "baseline:always-B", "transcript", out=out, votes=v1)
    assert first.scored == 10
    before = {r["clip_id"]: r for r in current_of(out)}
    second = run_eval(root, "baseline:always-B", "transcript", out=out, votes=v2)
    (mode,) = second.modes
    assert (mode.cached, mode.stale, mode.stale_reused, second.scored) == (9, 1, 1, 0)
    now = {r["clip_id"]: r for r in current_of(out)}
    assert now["LU_001"]["label_distribution"] != before["LU_001"]["label_distribution"]
    assert now["LU_001"]["label_distribution"] == distribution_from_votes([1, 0, 2, 0, 0])[0]
    for r in now.values():  # every confidence against the rho* of v2
        assert r["kl"] == pytest.approx(kl_divergence(r["rho"], r["label_distribution"]))
    assert now["LU_001"]["kl"] != before["LU_001"]["kl"]
    data = write_report(out, plots=False, resamples=200).data
    cell = data.cell(data.models[0], "transcript", "All")
    confidences = [1 / r["kl"] for r in now.values()]
    assert cell.confidence_mean == pytest.approx(sum(confidences) / len(confidences))
    assert data.ignored == 1
    # back to v1: its rows are still in the cache, so nothing is scored or copied
    back = run_eval(root, "baseline:always-B", "transcript", out=out, votes=v1)
    assert (back.modes[0].cached, back.modes[0].stale) == (10, 0)
    assert {r["clip_id"]: r["kl"] for r in current_of(out)} == {
        c: r["kl"] for c, r in before.items()
    }


def test_votes_for_clips_past_the_limit_are_fine(tmp_path):
    root = sample_copy(tmp_path)
    votes = write_votes(tmp_path / "v.csv", {"LU_001": "CCA", "VU_005": "DDD"})
    outcome = run_eval(
        root, "baseline:always-C", "transcript", out=tmp_path / "o", votes=votes, limit=1
    )
    assert outcome.clips == 2 and outcome.scored == 2


@pytest.fixture(scope="module")
def tiny_folder(tmp_path_factory) -> Path:
    return build_long_tiny(tmp_path_factory.mktemp("tiny-long"))


def weight_loads(caplog) -> int:
    return sum("loading the weights" in r.getMessage() for r in caplog.records)


def test_a_changed_scorer_option_rescores_an_unchanged_rerun_scores_nothing(
    tmp_path, tiny_folder, caplog
):
    root = sample_copy(tmp_path)
    out = tmp_path / "o"
    spec = f"hf:{tiny_folder}"
    caplog.set_level(logging.INFO, logger="dnia.eval.scorers.hf.scorer")
    first = run_eval(root, spec, "transcript", out=out, scorer_options={"threads": 1})
    assert first.scored == 10 and weight_loads(caplog) == 1
    caplog.clear()
    again = run_eval(root, spec, "transcript", out=out, scorer_options={"threads": 1})
    assert again.scored == 0 and again.modes[0].cached == 10 and weight_loads(caplog) == 0
    # the attention kernel can move the scores: another scorer, scored again
    eager = {"threads": 1, "attn_implementation": "eager"}
    other = run_eval(root, spec, "transcript", out=out, scorer_options=eager)
    assert other.scored == 10 and other.scorer_identity["attn_implementation"] == "eager"
    assert len(results_files(out)) == 2
    caplog.clear()
    # a changed label: re-scored from the log-probabilities already there, no weights loaded
    edit_annotation(root, label="E")  # the sample has no E label: all 10 change
    relabelled = run_eval(root, spec, "transcript", out=out, scorer_options=eager)
    (mode,) = relabelled.modes
    assert relabelled.scored == 0 and (mode.stale, mode.stale_reused) == (10, 10)
    assert weight_loads(caplog) == 0
    rows = current_of(out)
    assert {r["label"] for r in rows} == {4}
    # the first scorer's rows were scored against the old labels: not current any more
    assert {r["scorer_key"] for r in rows} == {_key(relabelled)}
    data = write_report(out, plots=False, resamples=200).data
    assert len(data.models) == 1 and data.ignored == 10 + 10


def _key(outcome) -> str:
    from dnia.eval.append_log import identity_key

    return identity_key(outcome.scorer_identity)


def test_report_alone_keeps_other_models_on_the_current_clips(tmp_path):
    root = sample_copy(tmp_path)
    out = tmp_path / "o"
    run_eval(root, "baseline:always-A", "transcript", out=out)
    run_eval(root, "baseline:always-B", "transcript", out=out)
    edit_annotation(root, keep=3)
    run_eval(root, "baseline:always-B", "transcript", out=out)
    result = eval_cli("report", str(out), "--no-plots", "--resamples", "200")
    assert result.exit_code == 0, result.output
    summary = json.loads((out / "report" / "summary.json").read_text())
    assert summary["models"] == ["baseline:always-A", "baseline:always-B"]
    assert {c["n"] for c in summary["cells"] if c["group"] == "All"} == {3}
    assert summary["ignored_results"] == 7 + 7
    md = (out / "report" / "report.md").read_text()
    assert "6 scored prompts, 3 clips, 2 model(s)" in md


def test_an_old_folder_without_a_record_says_to_rerun_which_scores_nothing(tmp_path):
    root = sample_copy(tmp_path)
    out = tmp_path / "o"
    run_eval(root, "baseline:keyword", "transcript", out=out)
    record_path(out).unlink()  # a folder of an older dnia: results, no run record
    result = CliRunner().invoke(main, ["eval", "report", str(out)])
    assert result.exit_code == 2
    (line,) = result.output.strip().splitlines()
    assert "current.json: no run record" in line and "re-run 'dnia eval ROOT" in line
    again = eval_cli(str(root), "-m", "baseline:keyword", "-o", str(out), "--no-progress")
    assert again.exit_code == 0, again.output
    assert summary_row(again.output)[:5] == ["transcript", "10", "0", "10", "0"]
    assert (out / "report" / "report.md").is_file()


def test_a_damaged_record_is_one_line_exit_2(tmp_path):
    root = sample_copy(tmp_path)
    out = tmp_path / "o"
    run_eval(root, "baseline:keyword", "transcript", out=out)
    record_path(out).write_text('{"format": 99}')
    result = CliRunner().invoke(main, ["eval", "report", str(out)])
    assert result.exit_code == 2
    (line,) = result.output.strip().splitlines()
    assert "current.json: not a valid run record (format 99, expected 1)" in line
    # a run into the folder stops before scoring anything, with the same line
    (path,) = results_files(out)
    before = path.read_bytes()
    run = CliRunner().invoke(main, ["eval", str(root), "-m", "baseline:always-A", "-o", str(out)])
    assert run.exit_code == 2 and "not a valid run record" in run.output.strip().splitlines()[-1]
    assert results_files(out) == [path] and path.read_bytes() == before
    record_path(out).write_text('{"format": 1, "latest": "x", "runs": {}, "scorers": {"k": 3}}')
    result = CliRunner().invoke(main, ["eval", "report", str(out)])
    assert result.exit_code == 2 and "scorer k is not an object" in result.output


def test_random_scores_are_never_copied_to_another_mode(tmp_path):
    """baseline:random draws per clip and mode: a threshold cell with the cues table's own
    prompts gets its own draws, as when run alone."""
    root = make_cue_root(tmp_path / "root")
    cell = "cues-noreason{l=0.03,p=300}"
    both = run_eval(root, "baseline:random", f"cues-noreason,{cell}", out=tmp_path / "both")
    assert both.modes[1].reused == 0 and both.modes[1].scored == 3
    alone = run_eval(root, "baseline:random", cell, out=tmp_path / "alone")
    assert alone.scored == 3
    picks = {
        out: {r["clip_id"]: r["pick"] for r in current_of(tmp_path / out) if r["mode"] == cell}
        for out in ("both", "alone")
    }
    assert picks["both"] == picks["alone"]
