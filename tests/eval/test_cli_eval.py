"""``dnia eval``, ``dnia eval grid`` and ``dnia eval report`` from the command line."""

from __future__ import annotations

import math
import subprocess
import sys
from collections.abc import Sequence
from typing import Any

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.eval import scorers
from dnia.eval.results import read_rows, results_files
from dnia.eval.scorers import Backend, PromptItem, Scorer
from dnia.vocabulary import LETTERS
from tests.eval.cue_root import make_cue_root
from tests.eval.tiny_models import build_long_tiny
from tests.synth import REPO


def invoke(*args: str):
    return CliRunner().invoke(main, ["eval", *args], catch_exceptions=False)


def modes_in(out) -> set[str]:
    return {r["mode"] for p in results_files(out) for r in read_rows(p)}


def test_help_shows_the_three_forms():
    result = invoke("--help")
    assert result.exit_code == 0
    assert "Usage: dnia eval ROOT --model SPEC --out DIR [OPTIONS]" in result.output
    assert "dnia eval grid ROOT --model SPEC --out DIR" in result.output
    assert "dnia eval report DIR" in result.output
    for name in ("run", "grid", "report"):
        assert name in result.output
    run_help = invoke("run", "--help").output
    for option in ("--model", "--modes", "--cues", "--attack", "--generator", "--limit", "--out"):
        assert option in run_help
    assert "DIR/results/<scorer>.jsonl" in run_help
    assert "frames.parquet" in invoke("grid", "--help").output
    assert "McNemar" in invoke("report", "--help").output


def test_default_command_and_rerun(shared_dnia, tmp_path):
    out = tmp_path / "out"
    result = invoke(str(shared_dnia), "--model", "baseline:always-B", "--out", str(out))
    assert result.exit_code == 0, result.output
    lines = result.output.splitlines()
    row = next(line for line in lines if line.startswith("transcript "))
    assert row.split() == ["transcript", "500", "500", "0", "0", "30.80%", "29.77%", "31.58%"]
    assert (out / "report" / "report.md").is_file()
    again = invoke(
        "run", str(shared_dnia), "-m", "baseline:always-B", "-o", str(out), "--no-report"
    )
    assert again.exit_code == 0
    row = next(line for line in again.output.splitlines() if line.startswith("transcript "))
    assert row.split()[:5] == ["transcript", "500", "0", "500", "0"]  # nothing scored again


def test_cues_and_attack_options_expand_the_modes(tmp_path):
    root = make_cue_root(tmp_path / "root")
    out = tmp_path / "out"
    result = invoke(
        str(root), "-m", "baseline:keyword", "-o", str(out), "--modes",
        "transcript,cues-noreason", "--cues", "pitch,duration", "--attack", "rule", "--no-report",
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert modes_in(out) == {
        "transcript",
        "transcript+attack=rule",
        "cues-noreason[pitch,duration]",
        "cues-noreason[pitch,duration]+attack=rule",
    }


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--modes", "transcript,telepathy"], "unknown mode 'telepathy'"),
        (["--modes", "cues"], "cues.parquet not found"),
        (["--cues", "pitch"], "--cues applies to cue modes"),
        (["--modes", "cues", "--cues", "tone"], "--cues 'tone': expected some of"),
        (["--option", "nonsense"], "expected KEY=VALUE"),
        (["--option", "temperature=1"], "option temperature does not apply to baseline"),
        (["--modes", "reasoning"], "need a generator"),
    ],
)
def test_usage_errors_are_one_line_exit_2(tmp_path, args, message):
    root = make_cue_root(tmp_path / "root", with_cues=False)
    result = CliRunner().invoke(
        main, ["eval", str(root), "-m", "baseline:always-A", "-o", str(tmp_path / "o"), *args]
    )
    assert result.exit_code == 2, result.output
    err = result.output.strip().splitlines()
    assert message in err[-1] and err[-1].startswith(("dnia: error:", "Error:"))


def test_bad_root_and_report_errors_without_traceback(tmp_path):
    proc = subprocess.run(
        [sys.executable, "-m", "dnia.cli", "eval", str(tmp_path / "nowhere"), "-m",
         "baseline:always-A", "-o", str(tmp_path / "o")],
        capture_output=True, text=True, cwd=REPO,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "Traceback" not in proc.stderr
    assert proc.stderr.strip().splitlines() == [
        f"dnia: error: {tmp_path / 'nowhere'}: no such folder; expected a DNIA root holding "
        "annotation.csv and audio/"
    ]
    result = CliRunner().invoke(main, ["eval", "report", str(tmp_path)])
    assert result.exit_code == 2 and "no results" in result.output


@pytest.mark.slow
def test_grid_then_report(tmp_path):
    root = make_cue_root(tmp_path / "root")
    tiny = build_long_tiny(tmp_path / "tiny")
    out = tmp_path / "out"
    result = invoke(
        "grid", str(root), "-m", "baseline:keyword", "-o", str(out), "--generator",
        f"hf:{tiny}", "--limit", "1", "--max-new-tokens", "4", "--cache-dir", str(tmp_path / "c"),
    )  # fmt: skip
    assert result.exit_code == 0, result.output
    assert len(modes_in(out)) == 22
    # --limit 1: the first clip of each LU/VU group
    assert {r["clip_id"] for p in results_files(out) for r in read_rows(p)} == {"LU_001", "VU_001"}
    md = (out / "report" / "report.md").read_text()
    assert "### Ablation: winning rate by vocal cue" in md
    assert "### Threshold sensitivity" in md
    dest = tmp_path / "elsewhere"
    rep = invoke("report", str(out), "--out", str(dest), "--no-plots", "--resamples", "200")
    assert rep.exit_code == 0
    assert (dest / "report.md").is_file() and not (dest / "confidence.png").exists()


class FixedScorer(Scorer):
    """A test backend: every item gets the same log-probabilities, most on one letter."""

    def __init__(self, name: str, *, records: Any = None, weight: float = 0.6) -> None:
        self.spec = f"fixed:{name}"
        self.letter = name.upper()
        self.weight = weight

    def identity(self) -> dict[str, Any]:
        return {"backend": "fixed", "model": self.letter, "weight": self.weight}

    def score(self, items: Sequence[PromptItem]) -> list[list[float]]:
        rest = (1 - self.weight) / 4
        row = [math.log(self.weight if c == self.letter else rest) for c in LETTERS]
        return [list(row) for _ in items]


def test_a_scorer_backend_registered_at_run_time_evaluates_through_the_cli(tmp_path, monkeypatch):
    backend = Backend(f"{__name__}:FixedScorer", frozenset({"records", "weight"}), "fixed:LETTER")
    monkeypatch.setitem(scorers.SCORERS, "fixed", backend)
    root = make_cue_root(tmp_path / "root", with_cues=False)
    out = tmp_path / "out"
    result = invoke(
        str(root), "-m", "fixed:c", "-o", str(out), "--limit", "1", "--option", "weight=0.8"
    )
    assert result.exit_code == 0, result.output
    rows = [r for p in results_files(out) for r in read_rows(p)]
    assert {r["clip_id"] for r in rows} == {"LU_001", "VU_001"}  # --limit 1 of each group
    assert {r["scorer"]["backend"] for r in rows} == {"fixed"}
    assert all(r["scorer"] == {"backend": "fixed", "model": "C", "weight": 0.8} for r in rows)
    assert all(r["pick"] == LETTERS.index("C") for r in rows)  # pick: the letter's index
    assert all(abs(r["rho"][2] - 0.8) < 1e-9 for r in rows)
    assert (out / "report" / "report.md").is_file()
    # Registered for the test only: a generator backend it is not.
    assert "fixed" not in scorers.GENERATORS
    # --model's help is written from the table when it is shown.
    shown = " ".join(CliRunner().invoke(main, ["eval", "run", "--help"]).output.split())
    assert "fixed:LETTER" in shown
    monkeypatch.delitem(scorers.SCORERS, "fixed")
    assert "fixed:LETTER" not in " ".join(
        CliRunner().invoke(main, ["eval", "run", "--help"]).output.split()
    )
