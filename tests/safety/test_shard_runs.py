"""Shards of one evaluation at once into one folder: no shared file, a report equal to one run.

The issue's case is two shards of the paper's order; this is the variant of
three shards, ``--limit-total`` before the shard and ``--permute cyclic`` (the
rotations merged too), and a reader that meets the torn last line of a shard
still writing.  Before ``--shard``, a second ``dnia eval`` into one folder was
refused at once (one results file, one non-blocking lock).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.eval.results import read_rows, results_files
from dnia.paths import sample_root
from tests.synth import REPO

ARGS = ("--modes", "transcript,cues-noreason", "--limit-total", "8", "--permute", "cyclic")


def _cmd(out: Path, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "dnia.cli", "eval", str(sample_root()), "-m", "baseline:keyword",
        "--out", str(out), "--no-progress", *ARGS, *extra,
    ]  # fmt: skip


def _report(out: Path) -> tuple[str, str, str]:
    res = CliRunner().invoke(main, ["eval", "report", str(out), "--no-plots", "--no-html"])
    assert res.exit_code == 0, res.output
    folder = out / "report"
    text = (folder / "report.md").read_text().replace(str(out), "DIR")
    return (folder / "summary.json").read_text(), text, (folder / "position_bias.csv").read_text()


@pytest.mark.slow
def test_three_shards_at_once_with_limit_and_permute_report_as_one_run(tmp_path):
    env = {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(REPO)}
    sharded, whole = tmp_path / "sharded", tmp_path / "whole"
    procs = [
        subprocess.Popen(_cmd(sharded, "--shard", f"{i}/3"), env=env, cwd=REPO,
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for i in (1, 2, 3)
    ]  # fmt: skip
    for p in procs:
        _, err = p.communicate(timeout=600)
        assert p.returncode == 0, err.decode()
    files = results_files(sharded)
    assert [f.name.split(".", 1)[1] for f in files] == [f"shard-{i}-of-3.jsonl" for i in (1, 2, 3)]
    per_shard = [{r["clip_id"] for r in read_rows(f)} for f in files]
    assert sum(map(len, per_shard)) == 8 and len(set.union(*per_shard)) == 8
    res = CliRunner().invoke(main, ["eval", str(sample_root()), "-m", "baseline:keyword",
                                    "-o", str(whole), "--no-progress", "--no-report", *ARGS])  # fmt: skip
    assert res.exit_code == 0, res.output
    assert _report(sharded) == _report(whole)


def test_a_torn_line_of_a_shard_still_writing_is_no_error_and_no_row(tmp_path):
    out = tmp_path / "o"
    base = ["eval", str(sample_root()), "-m", "baseline:keyword", "-o", str(out), "--no-progress"]
    res = CliRunner().invoke(main, [*base, "--shard", "1/2", "--no-report"])
    assert res.exit_code == 0, res.output
    (path,) = results_files(out)
    rows = read_rows(path)
    torn = json.dumps(rows[-1])[:40]
    with open(path, "ab") as fh:  # shard 1/2 killed (or still at work) mid-line
        fh.write(torn.encode())
    res = CliRunner().invoke(main, [*base, "--shard", "2/2", "--no-report"])
    assert res.exit_code == 0, res.output
    res = CliRunner().invoke(main, [*base, "--no-report"])  # unsharded: serves both shards
    assert res.exit_code == 0, res.output
    line = next(line for line in res.output.splitlines() if line.startswith("transcript"))
    assert line.split()[2] == "0", res.output  # scored: none
    # the torn tail is still there for shard 1/2 to cut off when it resumes, and no row is lost
    assert path.read_bytes().endswith(torn.encode())
    res = CliRunner().invoke(main, [*base, "--shard", "1/2", "--no-report"])
    assert res.exit_code == 0, res.output
    assert not path.read_bytes().endswith(torn.encode()) and read_rows(path) == rows
