"""The runner: baselines on the release, resume after a kill, cue and threshold modes,
reasoning and the LLM attack with a real generator, and SmolLM2 on the 500 real rows."""

from __future__ import annotations

import json
import logging
import math
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import pytest

from dnia.errors import DniaError, StaleTableError
from dnia.eval.report import write_report
from dnia.eval.results import read_rows, results_files
from dnia.eval.run.runner import grid_modes, run_eval
from dnia.prompting.cue_texts import load_cue_texts, threshold_cue_texts
from dnia.prompting.modes import parse_mode
from dnia.root import open_root
from tests.eval.cue_root import TEXTS, make_cue_root
from tests.eval.kill import kill_when_written
from tests.eval.tiny_models import CountingGenerator, build_long_tiny
from tests.synth import REPO

#: The paper's Table "Human Choices Distribution" (and the release's labels).
HUMAN = {
    "All": {"A": 66, "B": 154, "C": 95, "D": 96, "E": 89},
    "LU": {"A": 40, "B": 90, "C": 52, "D": 53, "E": 50},
    "VU": {"A": 26, "B": 64, "C": 43, "D": 43, "E": 39},
}


@pytest.fixture(scope="module")
def tiny_folder(tmp_path_factory) -> Path:
    return build_long_tiny(tmp_path_factory.mktemp("tiny-long"))


def rows_of(out: Path) -> list[dict]:
    rows = []
    for path in results_files(out):
        rows.extend(read_rows(path))
    return rows


@pytest.mark.parametrize("letter", list("ABCDE"))
def test_always_x_baselines_give_the_papers_label_table(shared_dnia, tmp_path, letter):
    outcome = run_eval(shared_dnia, f"baseline:always-{letter}", "transcript", out=tmp_path)
    assert outcome.clips == 500 and outcome.scored == 500
    rows = rows_of(tmp_path)
    assert len(rows) == 500 and len({r["clip_id"] for r in rows}) == 500
    for group in ("All", "LU", "VU"):
        members = [r for r in rows if group == "All" or r["uncertainty"] == group]
        correct = sum(r["pick"] == r["label"] for r in members)
        assert correct == HUMAN[group][letter]
    data = write_report(tmp_path, plots=False, resamples=200).data
    model = data.models[0]
    for group in ("All", "LU", "VU"):
        assert data.cell(model, "transcript", group).correct == HUMAN[group][letter]
    assert data.human == HUMAN


def test_a_finished_run_rerun_scores_nothing(shared_dnia, tmp_path):
    run_eval(shared_dnia, "baseline:random", "transcript,transcript+attack=rule", out=tmp_path)
    (path,) = results_files(tmp_path)
    before = path.read_bytes()
    again = run_eval(
        shared_dnia, "baseline:random", "transcript,transcript+attack=rule", out=tmp_path
    )
    assert again.scored == 0
    assert [m.cached for m in again.modes] == [500, 500]
    assert path.read_bytes() == before


def test_resume_after_a_torn_write(shared_dnia, tmp_path):
    whole = tmp_path / "whole"
    run_eval(shared_dnia, "baseline:keyword", "transcript", out=whole, limit_total=80)
    expected = rows_of(whole)
    killed = tmp_path / "killed"
    run_eval(shared_dnia, "baseline:keyword", "transcript", out=killed, limit_total=80)
    (path,) = results_files(killed)
    lines = path.read_bytes().splitlines(keepends=True)
    path.write_bytes(b"".join(lines[:25]) + lines[25][: len(lines[25]) // 2])
    resumed = run_eval(shared_dnia, "baseline:keyword", "transcript", out=killed, limit_total=80)
    assert (resumed.scored, resumed.modes[0].cached) == (55, 25)
    assert rows_of(killed) == expected


@pytest.mark.slow
def test_kill_a_real_run_midway_and_resume(shared_dnia, tiny_folder, tmp_path):
    """SIGKILL ``dnia eval`` with a real (tiny) model while it writes; resume; compare."""
    env = {**os.environ, "OMP_NUM_THREADS": "1", "DNIA_CACHE_DIR": str(tmp_path / "cache")}
    cmd = [
        sys.executable, "-m", "dnia.cli", "eval", str(shared_dnia), "--model",
        f"hf:{tiny_folder}", "--no-report", "--no-progress", "--limit-total", "320",
    ]  # fmt: skip
    subprocess.run([*cmd, "--out", str(tmp_path / "whole")], env=env, check=True, cwd=REPO)
    expected = {r["clip_id"]: r for r in rows_of(tmp_path / "whole")}
    out = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "--out", str(out)], env=env, cwd=REPO)
    path = kill_when_written(proc, out, 32)
    proc.wait()
    assert path is not None, "the run finished before it could be killed"
    partial = len(read_rows(path))
    assert 32 <= partial < 320
    subprocess.run([*cmd, "--out", str(out)], env=env, check=True, cwd=REPO)
    got = rows_of(out)
    assert len(got) == 320 and len({r["clip_id"] for r in got}) == 320
    for r in got:
        e = expected[r["clip_id"]]
        assert r["prompt_sha256"] == e["prompt_sha256"] and r["pick"] == e["pick"]
        assert r["logprobs"] == pytest.approx(e["logprobs"], abs=1e-5)


def test_text_only_modes_need_no_audio(tmp_path):
    root = make_cue_root(tmp_path / "root", with_cues=False)
    for wav in (root / "audio").iterdir():
        wav.unlink()
    (root / "audio").rmdir()
    outcome = run_eval(root, "baseline:keyword", "transcript+attack=rule", out=tmp_path / "o")
    rows = rows_of(tmp_path / "o")
    assert outcome.scored == 3 and {r["mode"] for r in rows} == {"transcript+attack=rule"}
    by_clip = {r["clip_id"]: r for r in rows}
    assert by_clip["LU_002"]["attack_transcription"] == (
        "Take a left, and then you will see the cafeteria."
    )
    assert by_clip["LU_001"]["attack_fallback"] is None


def test_cue_modes_need_the_cues_table(tmp_path):
    root = make_cue_root(tmp_path / "root", with_cues=False)
    with pytest.raises(DniaError, match=r"cues\.parquet not found.*dnia precompute-cues"):
        run_eval(root, "baseline:always-A", "transcript,cues-noreason", out=tmp_path / "o")
    assert not results_files(tmp_path / "o")  # nothing half-written


def test_cue_and_threshold_modes(tmp_path):
    root = make_cue_root(tmp_path / "root")
    modes = (
        "cues-noreason,cues-noreason[pitch],cues-noreason{l=0.03,p=300},"
        "cues-noreason{l=0.05,p=300},cues-noreason+attack=rule"
    )
    outcome = run_eval(root, "baseline:keyword", modes, out=tmp_path / "o")
    by_mode = {m.mode: m for m in outcome.modes}
    # At the table's own thresholds the prompts are the same: copied, not scored again.
    assert by_mode["cues-noreason{l=0.03,p=300}"].reused == 3
    assert by_mode["cues-noreason{l=0.05,p=300}"].scored == 3
    rows = rows_of(tmp_path / "o")
    hashes = {(r["mode"], r["clip_id"]): r["prompt_sha256"] for r in rows}
    for cid in TEXTS:
        assert hashes[("cues-noreason", cid)] == hashes[("cues-noreason{l=0.03,p=300}", cid)]
        assert hashes[("cues-noreason", cid)] != hashes[("cues-noreason{l=0.05,p=300}", cid)]
        assert hashes[("cues-noreason", cid)] != hashes[("cues-noreason[pitch]", cid)]
    r = open_root(root)
    records = r.records()
    texts = load_cue_texts(r, records, [parse_mode("cues")])
    high = threshold_cue_texts(r, records, texts, (0.05, 300.0))
    # The step at 7 s is an increase; the paper's wording names it a decrease.
    assert texts["LU_001"].splitlines()[0] == "Large loudness decrease: at time = 7.000 second"
    assert high["LU_001"].splitlines()[0] == "Large loudness decrease: No Change"
    assert high["LU_001"].splitlines()[2:] == texts["LU_001"].splitlines()[2:]


def test_stale_cues_are_refused(tmp_path):
    root = make_cue_root(tmp_path / "root")
    wav = root / "audio" / "LU_002.wav"
    data = bytearray(wav.read_bytes())
    data[-2:] = b"\x01\x02"
    wav.write_bytes(bytes(data))
    with pytest.raises(StaleTableError, match="LU_002"):
        run_eval(root, "baseline:always-A", "cues-noreason", out=tmp_path / "o")


def test_reasoning_needs_a_generator(tmp_path):
    root = make_cue_root(tmp_path / "root", with_cues=False)
    with pytest.raises(DniaError, match=r"need a generator.*--generator"):
        run_eval(root, "baseline:always-A", "reasoning", out=tmp_path / "o")


def test_reasoning_and_llm_attack_with_a_real_generator(tmp_path, tiny_folder):
    from dnia.eval.scorers import load_generator

    root = make_cue_root(tmp_path / "root")
    gen = CountingGenerator(load_generator(f"hf:{tiny_folder}"))
    modes = "reasoning,cues,cues[duration],transcript+attack=llm"
    kw = dict(out=tmp_path / "o", generator=gen, cache_dir=tmp_path / "cache", max_new_tokens=8)
    outcome = run_eval(root, "baseline:keyword", modes, **kw)
    assert outcome.scored == 12
    assert gen.prompts == 12  # 3 reasoning modes and the attack, 3 clips each
    rows = rows_of(tmp_path / "o")
    for r in rows:
        if parse_mode(r["mode"]).reasoning:
            assert isinstance(r["reasoning"], str)
            assert r["reasoning_source"] in ("json", "json-lenient", "field", "text", "empty")
            assert r["generator"] == gen.identity()
        if r["mode"] == "transcript+attack=llm":
            assert r["attack_fallback"] in (None, "rule") and r["attack_transcription"]
    counts = Counter(r["mode"] for r in rows)
    assert set(counts.values()) == {3} and len(counts) == 4
    again = run_eval(root, "baseline:keyword", modes, **kw)
    assert again.scored == 0 and gen.prompts == 12  # nothing generated or scored again


def test_a_finished_run_rerun_never_loads_the_weights(tmp_path, tiny_folder, caplog):
    """A re-run whose items are all in the results costs no model load (identity needs none)."""
    root = make_cue_root(tmp_path / "root")
    spec = f"hf:{tiny_folder}"
    kw = dict(out=tmp_path / "o", generator=spec, cache_dir=tmp_path / "cache", max_new_tokens=8)
    caplog.set_level(logging.INFO, logger="dnia.eval.scorers.hf.scorer")
    first = run_eval(root, spec, "transcript,reasoning", **kw)
    assert first.scored == 6
    loads = [r for r in caplog.records if "loading the weights" in r.getMessage()]
    assert len(loads) == 2  # the scorer's and the generator's
    caplog.clear()
    again = run_eval(root, spec, "transcript,reasoning", **kw)
    assert again.scored == 0 and [m.cached for m in again.modes] == [3, 3]
    assert not [r for r in caplog.records if "loading the weights" in r.getMessage()]
    assert len(rows_of(tmp_path / "o")) == 6  # nothing appended twice


def test_grid_on_a_small_root(tmp_path, tiny_folder):
    from dnia.eval.scorers import load_generator

    root = make_cue_root(tmp_path / "root")
    modes = grid_modes(attack="rule")
    names = [m.name for m in modes]
    assert names[:3] == ["transcript", "reasoning", "cues"]
    assert len(names) == 16 + 2 + 4 == len(set(names))
    gen = load_generator(f"hf:{tiny_folder}")
    run_eval(
        root,
        "baseline:keyword",
        modes,
        out=tmp_path / "o",
        generator=gen,
        cache_dir=tmp_path / "cache",
        max_new_tokens=4,
    )
    report = write_report(tmp_path / "o", resamples=200)
    data = report.data
    model = data.models[0]
    assert set(data.modes[model]) == set(names)
    from dnia.eval.report import ablation_rows, attack_rows, sensitivity_rows

    assert len(ablation_rows(data, model)) == 8
    assert all(c is not None for row in ablation_rows(data, model) for c in row[5:])
    assert [e["mode"] for e in attack_rows(data, model)] == ["transcript", "cues"]
    assert len(sensitivity_rows(data, model)) == 4


@pytest.mark.slow
def test_smollm2_on_the_500_real_rows(shared_dnia, smollm2_folder, tmp_path):
    """The real pretrained model, transcript only: 500 finite results; the report's
    winning rates equal the ones recomputed here from the JSONL.

    About 4 minutes on a 2-core CPU: every row of the real release through the real
    model is what shows no release row (its longest transcription, its odd characters)
    breaks the prompt, the tree or the report; fewer rows would not cover them."""
    outcome = run_eval(
        shared_dnia,
        f"hf:{smollm2_folder}",
        "transcript",
        out=tmp_path,
        scorer_options={"threads": 2, "batch_size": 8},
    )
    assert outcome.clips == 500 and outcome.scored == 500
    (path,) = results_files(tmp_path)
    rows = [json.loads(line) for line in path.read_text(encoding="utf-8").splitlines()]
    assert len(rows) == 500 and len({r["clip_id"] for r in rows}) == 500
    assert all(
        len(r["logprobs"]) == 5 and all(math.isfinite(x) for x in r["logprobs"]) for r in rows
    )
    assert all(r["logprobs"][r["pick"]] == max(r["logprobs"]) for r in rows)
    written = write_report(tmp_path, resamples=500)
    import csv

    with open(written.folder / "winning_rates.csv", newline="") as fh:
        table = {(row["mode"], row["group"]): row for row in csv.DictReader(fh)}
    for group in ("All", "LU", "VU"):
        members = [r for r in rows if group == "All" or r["uncertainty"] == group]
        wr = sum(r["pick"] == r["label"] for r in members) / len(members)
        assert float(table[("transcript", group)]["winning_rate"]) == pytest.approx(wr, abs=1e-12)
        assert int(table[("transcript", group)]["n"]) == len(members)
    assert (written.folder / "choice_distribution.png").stat().st_size > 1000
