"""``--permute``: the rotations of the option order, their rows, the debiased figures.

Real inputs: the embedded sample (10 clips), the baselines (whose pick depends
on the position only: ``baseline:always-A`` answers the letter A whatever it
shows), a real tiny generator for the shared reasonings, and SmolLM2 on two
sample clips (slow).
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from dnia.errors import DniaError
from dnia.eval.permutation import debiased
from dnia.eval.report import write_report
from dnia.eval.results import read_rows, results_files
from dnia.eval.run.current import read_record
from dnia.eval.run.runner import run_eval
from dnia.eval.scorers.baseline import FLOOR
from dnia.paths import sample_root
from dnia.prompting.prompts import build_prompt, build_prompts
from dnia.prompting.rotations import (
    IDENTITY,
    position_of,
    rotations,
    shown,
    to_options,
)
from dnia.root import open_root

REPO = Path(__file__).resolve().parents[2]


def _rows(out: Path) -> list[dict]:
    return [r for p in results_files(out) for r in read_rows(p)]


# --- the rotations, by hand ----------------------------------------------------------------


def test_the_rotations_of_each_permute() -> None:
    assert rotations("none") == ("ABCDE",)
    assert rotations("cyclic") == ("ABCDE", "BCDAE", "CDABE", "DABCE")
    assert rotations("all") == ("ABCDE", "BCDEA", "CDEAB", "DEABC", "EABCD")
    with pytest.raises(DniaError, match="permute 'pride': expected one of none, cyclic, all"):
        rotations("pride")


def test_mapping_back_a_made_up_distribution_by_hand() -> None:
    # "BCDAE" shows B at A, C at B, D at C, A at D, E at E.
    shown_probs = [0.10, 0.20, 0.30, 0.15, 0.25]
    assert to_options(shown_probs, "BCDAE") == [0.15, 0.10, 0.20, 0.30, 0.25]
    # "DEABC" shows D at A, E at B, A at C, B at D, C at E.
    assert to_options(shown_probs, "DEABC") == [0.30, 0.15, 0.25, 0.10, 0.20]
    assert to_options(shown_probs, IDENTITY) == shown_probs
    # shown() is the inverse: showing the options then mapping back is the identity.
    for rot in rotations("all") + rotations("cyclic"):
        assert to_options(list(shown(shown_probs, rot)), rot) == shown_probs
        assert [position_of(i, rot) for i in range(5)] == [rot.index(x) for x in "ABCDE"]
    # The debiased rho of two rotations, by hand: mean of each mapped back.
    lp = [math.log(p) for p in shown_probs]
    got = debiased({"ABCDE": lp, "BCDAE": lp})
    want = [(a + b) / 2 for a, b in zip(shown_probs, [0.15, 0.10, 0.20, 0.30, 0.25])]
    assert got.tolist() == pytest.approx(want, abs=1e-12)


def test_a_rotated_prompt_shows_the_options_in_its_order() -> None:
    record = open_root(sample_root()).records()[0]
    plain = build_prompt(record, "transcript")
    rot = build_prompt(record, "transcript", rotation="CDABE")
    assert build_prompt(record, "transcript", rotation=IDENTITY) == plain
    assert plain.rotation == "" and rot.rotation == "CDABE"
    c = record.choices
    assert rot.choices == (c[2], c[3], c[0], c[1], c[4])
    assert rot.prompt.endswith(
        "\n".join(f"{x}: {' '.join(t.split())}" for x, t in zip("ABCDE", rot.choices)) + "\nAnswer:"
    )
    # everything before the choices block is the plain prompt's
    head = plain.prompt[: plain.prompt.index("\nA: ")]
    assert rot.prompt.startswith(head) and rot.prompt != plain.prompt
    items = build_prompts([record], "transcript,cues-noreason", cue_texts={record.clip_id: "x"},
                          rotations=rotations("cyclic"))  # fmt: skip
    assert [(i.mode, i.rotation) for i in items] == [
        (m, r) for m in ("transcript", "cues-noreason") for r in ("", "BCDAE", "CDABE", "DABCE")
    ]


# --- runs with baselines ------------------------------------------------------------------


def test_always_a_spreads_over_a_to_d_under_cyclic(tmp_path: Path) -> None:
    out = tmp_path / "out"
    outcome = run_eval(sample_root(), "baseline:always-A", "transcript", out=out, permute="cyclic")
    assert outcome.scored == 40
    rows = _rows(out)
    assert Counter(r.get("rotation") for r in rows) == {
        None: 10, "BCDAE": 10, "CDABE": 10, "DABCE": 10
    }  # fmt: skip
    for r in rows:  # the letter A answered, the option shown there picked
        assert r["logprobs"][0] == pytest.approx(math.log(1 - 4 * FLOOR))
        assert r["choice"] == (r.get("rotation") or IDENTITY)[0]
    written = write_report(out, resamples=200, plots=False)
    with open(written.folder / "position_bias.csv", newline="") as f:
        table = {row["group"]: row for row in csv.DictReader(f)}
    all_ = table["All"]
    assert all_["permute"] == "cyclic" and all_["n"] == "10" and all_["rotations"] == "4"
    assert [float(all_[f"shown_{x}"]) for x in "ABCDE"] == [1.0, 0.0, 0.0, 0.0, 0.0]
    assert [float(all_[f"option_{x}"]) for x in "ABCDE"] == [0.25, 0.25, 0.25, 0.25, 0.0]
    # debiased rho = ((1 - 4f) + 3f) / 4 on each of A-D, f on E; its C by hand
    deb = [(1 - FLOOR) / 4] * 4 + [FLOOR]
    expected_c = []
    for r in rows:
        if "rotation" not in r:
            kl = sum(p * math.log(p / q) for p, q in zip(deb, r["label_distribution"]))
            expected_c.append(1 / kl)
    assert float(all_["debiased_confidence"]) == pytest.approx(sum(expected_c) / 10, rel=1e-9)
    summary = json.loads((written.folder / "summary.json").read_text())
    assert summary["position_bias"][0]["by_option"]["A"] == 0.25
    md = (written.folder / "report.md").read_text()
    assert "## Position bias (--permute)" in md and "| shown A |" in md


def test_always_a_under_all_and_always_e_under_cyclic(tmp_path: Path) -> None:
    out = tmp_path / "a"
    run_eval(sample_root(), "baseline:always-A", "transcript", out=out, permute="all")
    written = write_report(out, resamples=200, plots=False)
    b = json.loads((written.folder / "summary.json").read_text())
    (first,) = [x for x in b["position_bias"] if x["group"] == "All"]
    assert first["by_option"] == {x: 0.2 for x in "ABCDE"}
    # E kept last by cyclic: always-E stays on option E, debiased or not
    out = tmp_path / "e"
    run_eval(sample_root(), "baseline:always-E", "transcript", out=out, permute="cyclic")
    written = write_report(out, resamples=200, plots=False)
    (e,) = [x for x in json.loads((written.folder / "summary.json").read_text())["position_bias"]
            if x["group"] == "All"]  # fmt: skip
    assert e["by_position"]["E"] == 1.0 and e["by_option"]["E"] == 1.0
    assert e["plain_winning_rate"] == e["debiased_winning_rate"]


def test_plain_rows_serve_every_permute_and_rotations_are_their_own_items(tmp_path) -> None:
    out = tmp_path / "out"
    plain = run_eval(sample_root(), "baseline:keyword", "transcript", out=out)
    before = {r["clip_id"]: r for r in _rows(out)}
    cyc = run_eval(sample_root(), "baseline:keyword", "transcript", out=out, permute="cyclic")
    assert (plain.scored, cyc.scored, cyc.modes[0].cached, cyc.modes[0].stale) == (10, 30, 10, 0)
    every = run_eval(sample_root(), "baseline:keyword", "transcript", out=out, permute="all")
    # only the identity is shared by cyclic and all
    assert (every.scored, every.modes[0].cached) == (40, 10)
    again = run_eval(sample_root(), "baseline:keyword", "transcript", out=out, permute="cyclic")
    assert again.scored == 0 and again.modes[0].cached == 40
    rows = _rows(out)
    assert len(rows) == 10 + 30 + 40
    for r in rows:
        if "rotation" not in r:
            assert r == before[r["clip_id"]]
    entry = next(iter(read_record(out)["scorers"].values()))["modes"]["transcript"]
    assert entry["permute"] == "cyclic" and sorted(entry["rotations"]) == [
        "BCDAE",
        "CDABE",
        "DABCE",
    ]
    # --permute none afterwards: the record drops the rotations, the report its section
    run_eval(sample_root(), "baseline:keyword", "transcript", out=out)
    written = write_report(out, resamples=200, plots=False)
    assert "Position bias" not in (written.folder / "report.md").read_text()
    assert (written.folder / "position_bias.csv").read_text().count("\n") == 1


def test_resume_after_a_torn_write_keeps_every_rotation_row(tmp_path: Path) -> None:
    whole = tmp_path / "whole"
    run_eval(sample_root(), "baseline:keyword", "transcript,cues-noreason[duration]", out=whole,
             permute="cyclic")  # fmt: skip
    expected = sorted(json.dumps(r, sort_keys=True) for r in _rows(whole))
    killed = tmp_path / "killed"
    run_eval(sample_root(), "baseline:keyword", "transcript,cues-noreason[duration]", out=killed,
             permute="cyclic")  # fmt: skip
    (path,) = results_files(killed)
    lines = path.read_bytes().splitlines(keepends=True)
    assert len(lines) == 80
    # a kill after 37 rows, in the middle of the 38th, before the run record was written
    path.write_bytes(b"".join(lines[:37]) + lines[37][:40])
    (killed / "results" / "current.json").unlink()
    resumed = run_eval(sample_root(), "baseline:keyword", "transcript,cues-noreason[duration]",
                       out=killed, permute="cyclic")  # fmt: skip
    assert resumed.scored == 43 and sum(m.cached for m in resumed.modes) == 37
    assert sorted(json.dumps(r, sort_keys=True) for r in _rows(killed)) == expected
    a = write_report(whole, dest=tmp_path / "ra", resamples=200, plots=False)
    b = write_report(killed, dest=tmp_path / "rb", resamples=200, plots=False)
    assert (a.folder / "position_bias.csv").read_text() == (
        b.folder / "position_bias.csv"
    ).read_text()


def test_reasonings_are_generated_once_per_clip_and_mode(tmp_path, tiny_lm_folder) -> None:
    from dnia.eval.scorers import load_generator

    class Counting:
        """A real generator, counting the prompts it is given."""

        def __init__(self, inner):
            self.inner, self.prompts = inner, 0

        def identity(self):
            return self.inner.identity()

        def generate(self, prompts, **kw):
            self.prompts += len(prompts)
            return self.inner.generate(prompts, **kw)

    gen = Counting(load_generator(f"hf:{tiny_lm_folder}"))
    out = tmp_path / "out"
    outcome = run_eval(sample_root(), "baseline:keyword", "reasoning", out=out, generator=gen,
                       limit=1, permute="cyclic", max_new_tokens=8, cache_dir=tmp_path / "c")  # fmt: skip
    assert gen.prompts == 2 and outcome.scored == 8
    by_clip: dict[str, set] = {}
    for r in _rows(out):
        by_clip.setdefault(r["clip_id"], set()).add(r["reasoning"])
    assert len(by_clip) == 2 and all(len(v) == 1 for v in by_clip.values())


def test_cli_permute(tmp_path: Path) -> None:
    run = [sys.executable, "-m", "dnia.cli", "eval", str(sample_root()), "--model",
           "baseline:always-A", "--no-progress"]  # fmt: skip
    ok = subprocess.run([*run, "--out", str(tmp_path / "o"), "--permute", "cyclic"],
                        capture_output=True, text=True, cwd=REPO)  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "o" / "report" / "position_bias.csv").is_file()
    bad = subprocess.run([*run, "--out", str(tmp_path / "b"), "--permute", "sorted"],
                         capture_output=True, text=True, cwd=REPO)  # fmt: skip
    assert bad.returncode == 2 and "'sorted' is not one of 'none', 'cyclic', 'all'" in bad.stderr
    assert not (tmp_path / "b").exists()
    helptext = subprocess.run([sys.executable, "-m", "dnia.cli", "eval", "grid", "--help"],
                              capture_output=True, text=True, cwd=REPO).stdout  # fmt: skip
    assert "rotations of A-D with E" in " ".join(helptext.split())


def test_run_eval_refuses_an_unknown_permute(tmp_path: Path) -> None:
    with pytest.raises(DniaError, match="permute 'sorted'"):
        run_eval(sample_root(), "baseline:always-A", "transcript", out=tmp_path, permute="sorted")
    assert not (tmp_path / "results").exists()


# --- SmolLM2 -----------------------------------------------------------------------------


@pytest.mark.slow
def test_smollm2_two_clips_cyclic(tmp_path, smollm2_cache, one_torch_thread) -> None:
    """Each rotation's row equals scoring its prompt alone; the debiased rho is their mean."""
    from dnia.eval.scorers import load_scorer

    out = tmp_path / "out"
    outcome = run_eval(sample_root(), "hf:smollm2", "transcript", out=out, limit_total=2,
                       permute="cyclic")  # fmt: skip
    assert outcome.scored == 8
    rows = _rows(out)
    records = open_root(sample_root()).records()[:2]
    scorer = load_scorer("hf:smollm2")
    try:
        for rec in records:
            mine = {r.get("rotation") or IDENTITY: r for r in rows if r["clip_id"] == rec.clip_id}
            assert sorted(mine) == sorted(rotations("cyclic"))
            for rot, r in mine.items():
                (alone,) = scorer.score([build_prompt(rec, "transcript", rotation=rot)])
                assert r["logprobs"] == pytest.approx(alone, abs=1e-4)
                assert r["rho"] == pytest.approx(debiased({rot: r["logprobs"]}).tolist(), abs=1e-9)
            deb = debiased({k: v["logprobs"] for k, v in mine.items()})
            assert deb.sum() == pytest.approx(1.0)
    finally:
        scorer.close()
    written = write_report(out, resamples=200, plots=False)
    assert "## Position bias (--permute)" in (written.folder / "report.md").read_text()
