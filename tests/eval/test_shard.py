"""``dnia eval --shard I/N``: the partition, concurrent shards into one folder, the merged report."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.errors import DniaError
from dnia.eval.gencache import GenerationCache
from dnia.eval.results import read_rows, results_files
from dnia.eval.shards import Shard, deal, parse_shard, select_shard
from dnia.lock import flocked
from dnia.paths import sample_root
from dnia.root import open_root
from tests.synth import REPO

MODES = "transcript,cues-noreason"


def _env(tmp_path: Path) -> dict[str, str]:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "DNIA_CACHE_DIR": str(tmp_path / "cache")}
    env["PYTHONPATH"] = str(REPO)
    return env


def _cmd(model: str, out: Path, *extra: str) -> list[str]:
    return [
        sys.executable, "-m", "dnia.cli", "eval", str(sample_root()), "--model", model,
        "--modes", MODES, "--out", str(out), "--no-progress", *extra,
    ]  # fmt: skip


def run_together(cmds: list[list[str]], env: dict[str, str]) -> list[subprocess.CompletedProcess]:
    """Start every command at once, then wait for all."""
    procs = [
        subprocess.Popen(c, env=env, cwd=REPO, stdout=subprocess.PIPE, stderr=subprocess.PIPE)
        for c in cmds
    ]
    done = []
    for c, p in zip(cmds, procs):
        out, err = p.communicate(timeout=600)
        done.append(subprocess.CompletedProcess(c, p.returncode, out.decode(), err.decode()))
    return done


def report_of(out: Path, *extra: str) -> tuple[dict, str]:
    """``dnia eval report OUT``: summary.json and report.md (the folder's path taken out)."""
    res = CliRunner().invoke(main, ["eval", "report", str(out), "--no-plots", *extra])
    assert res.exit_code == 0, res.output
    summary = json.loads((out / "report" / "summary.json").read_text())
    text = (out / "report" / "report.md").read_text().replace(str(out), "DIR")
    return summary, text


def sample_ids() -> list[str]:
    return [r.clip_id for r in open_root(sample_root()).records()]


# --- the partition ----------------------------------------------------------------------------


@pytest.mark.parametrize("count", [1, 2, 3, 4, 5])
def test_the_shards_are_disjoint_cover_every_clip_and_differ_by_one(count):
    ids = sample_ids()
    parts = [select_shard(ids, Shard(i, count), clip_id=str) for i in range(1, count + 1)]
    flat = [c for p in parts for c in p]
    assert sorted(flat) == sorted(ids) and len(flat) == len(set(flat))
    sizes = [len(p) for p in parts]
    assert max(sizes) - min(sizes) <= 1
    # each part keeps the annotation order
    for p in parts:
        assert p == [c for c in ids if c in set(p)]


def test_the_partition_depends_on_the_clip_ids_alone_not_their_order():
    ids = [f"clip-{i:04d}" for i in range(97)]
    shuffled = list(ids)
    random.Random(3).shuffle(shuffled)
    for count in (1, 2, 5, 7):
        assert deal(ids, count) == deal(shuffled, count)
    assert deal(["b", "a", "c"], 2) == {"a": 1, "b": 2, "c": 1}


@pytest.mark.parametrize(
    "value", ["0/2", "3/2", "x", "1/0", "-1/2", "1/2/3", "1", "/2", "1.5/2", "2/1"]
)
def test_bad_shard_values_are_one_line_usage_errors(value, tmp_path):
    out = tmp_path / "o"
    res = CliRunner().invoke(
        main,
        ["eval", str(sample_root()), "-m", "baseline:always-A", "-o", str(out), "--shard", value],
    )
    assert res.exit_code == 2, res.output
    lines = [line for line in res.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "--shard" in lines[0] and "expected I/N" in lines[0], res.output
    assert not out.exists()
    with pytest.raises(DniaError, match="expected"):
        parse_shard(value)


def test_grid_takes_shard_and_refuses_a_bad_one_in_one_line(tmp_path):
    out = tmp_path / "o"
    res = CliRunner().invoke(
        main, ["eval", "grid", str(sample_root()), "-m", "baseline:always-A", "-o", str(out),
               "--shard", "3/2"],
    )  # fmt: skip
    assert res.exit_code == 2
    assert res.output.strip() == "dnia: error: --shard 3/2: expected I/N with 1 <= I <= N, e.g. 1/4"
    assert "--shard I/N" in CliRunner().invoke(main, ["eval", "grid", "--help"]).output


def test_more_shards_than_clips_is_refused_naming_the_most(tmp_path):
    n = len(sample_ids())
    out = tmp_path / "o"
    res = CliRunner().invoke(
        main,
        ["eval", str(sample_root()), "-m", "baseline:always-A", "-o", str(out),
         "--shard", f"{n + 1}/{n + 1}"],
    )  # fmt: skip
    assert res.exit_code == 2
    assert f"use N <= {n}" in res.output
    assert not (out / "results").exists() or not list((out / "results").glob("*.jsonl"))


def test_run_eval_takes_a_shard_as_a_tuple(tmp_path):
    from dnia.eval.run.runner import run_eval

    a = run_eval(sample_root(), "baseline:always-A", "transcript", out=tmp_path, shard=(1, 2))
    b = run_eval(sample_root(), "baseline:always-A", "transcript", out=tmp_path, shard="2/2")
    assert a.results_path.name.endswith(".shard-1-of-2.jsonl")
    assert b.results_path.name.endswith(".shard-2-of-2.jsonl")
    assert a.clips + b.clips == len(sample_ids())


# --- concurrent shards into one folder ----------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("model", ["baseline:random", "baseline:keyword"])
def test_two_shards_run_at_once_into_one_folder_and_report_as_one_run(model, tmp_path):
    env = _env(tmp_path)
    whole, sharded = tmp_path / "whole", tmp_path / "sharded"
    runs = run_together(
        [_cmd(model, sharded, "--shard", "1/2"), _cmd(model, sharded, "--shard", "2/2")], env
    )
    for r in runs:
        assert r.returncode == 0, r.stderr
        assert "dnia eval report" in r.stdout and "no report written" in r.stdout
    assert not (sharded / "report").exists()
    names = sorted(p.name for p in results_files(sharded))
    assert len(names) == 2 and all(".shard-" in n for n in names), names
    one = subprocess.run(_cmd(model, whole), env=env, cwd=REPO, capture_output=True, text=True)
    assert one.returncode == 0, one.stderr
    assert report_of(sharded) == report_of(whole)
    # the rows themselves are the unsharded run's (the shard is no input of a row)
    key = lambda r: (r["mode"], r["clip_id"])  # noqa: E731
    got = sorted((key(r), r["logprobs"]) for p in results_files(sharded) for r in read_rows(p))
    want = sorted((key(r), r["logprobs"]) for p in results_files(whole) for r in read_rows(p))
    assert got == want

    # a later unsharded run into the same folder serves the shards' rows: it scores nothing
    again = subprocess.run(_cmd(model, sharded), env=env, cwd=REPO, capture_output=True, text=True)
    assert again.returncode == 0, again.stderr
    for line in again.stdout.splitlines():
        if line.startswith(("transcript ", "cues-noreason ")):
            assert line.split()[2] == "0", again.stdout  # scored
    assert report_of(sharded) == report_of(whole)


def test_the_same_shard_twice_is_refused_another_shard_is_not(tmp_path):
    out = tmp_path / "o"
    first = CliRunner().invoke(
        main, ["eval", str(sample_root()), "-m", "baseline:always-A", "-o", str(out),
               "--shard", "1/2", "--no-progress"],
    )  # fmt: skip
    assert first.exit_code == 0, first.output
    (path,) = results_files(out)
    with flocked(path.with_name(path.name + ".lock"), blocking=False):  # shard 1/2 at work
        same = subprocess.run(
            _cmd("baseline:always-A", out, "--shard", "1/2"),
            env=_env(tmp_path), cwd=REPO, capture_output=True, text=True,
        )  # fmt: skip
        other = subprocess.run(
            _cmd("baseline:always-A", out, "--shard", "2/2"),
            env=_env(tmp_path), cwd=REPO, capture_output=True, text=True,
        )  # fmt: skip
    assert same.returncode == 2 and "another dnia eval is writing" in same.stderr
    assert other.returncode == 0, other.stderr


def test_two_unsharded_runs_still_refuse_each_other(tmp_path):
    out = tmp_path / "o"
    first = subprocess.run(
        _cmd("baseline:always-A", out), env=_env(tmp_path), cwd=REPO, capture_output=True
    )
    assert first.returncode == 0
    (path,) = results_files(out)
    with flocked(path.with_name(path.name + ".lock"), blocking=False):
        second = subprocess.run(
            _cmd("baseline:always-A", out), env=_env(tmp_path), cwd=REPO, capture_output=True,
            text=True,
        )  # fmt: skip
    assert second.returncode == 2 and "another dnia eval is writing" in second.stderr


# --- the report of a folder with a shard missing -----------------------------------------------


def test_a_missing_shard_is_refused_naming_it_unless_partial(tmp_path):
    out = tmp_path / "o"
    for i in (1, 3):
        res = CliRunner().invoke(
            main, ["eval", str(sample_root()), "-m", "baseline:keyword", "-o", str(out),
                   "--shard", f"{i}/3", "--no-progress"],
        )  # fmt: skip
        assert res.exit_code == 0, res.output
    refused = CliRunner().invoke(main, ["eval", "report", str(out), "--no-plots"])
    assert refused.exit_code == 2
    assert "shard(s) 2/3" in refused.output and "--partial" in refused.output
    assert len(refused.output.strip().splitlines()) == 1
    assert not (out / "report").exists()
    _, text = report_of(out, "--partial")
    missing = [line for line in text.splitlines() if "shard 2/3 missing" in line]
    n2 = len(select_shard(sample_ids(), Shard(2, 3), clip_id=str))
    assert len(missing) == 1 and f"its {n2} clips" in missing[0]
    n = len(sample_ids()) - n2
    assert f"{n} clips" in text


def test_a_newer_unsharded_run_is_the_latest_run_over_older_shards(tmp_path):
    out = tmp_path / "o"
    res = CliRunner().invoke(
        main, ["eval", str(sample_root()), "-m", "baseline:keyword", "-o", str(out),
               "--shard", "1/2", "--no-progress"],
    )  # fmt: skip
    assert res.exit_code == 0
    # shard 2/2 never ran, but a whole run came after: the report is that run's, whole
    res = CliRunner().invoke(
        main, ["eval", str(sample_root()), "-m", "baseline:keyword", "-o", str(out),
               "--no-progress", "--no-report"],
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    _, text = report_of(out)
    assert f"{len(sample_ids())} clips" in text and "missing" not in text


# --- the shared generation cache under several jobs ----------------------------------------------


def test_generation_caches_of_two_shards_open_at_once_and_read_each_other(tmp_path):
    identity = {"backend": "test", "model": "gen"}
    with GenerationCache(tmp_path, identity, "reasoning stage", Shard(1, 2)) as one:
        one.put([("c1", "h1", "one")])
        with GenerationCache(tmp_path, identity, "reasoning stage", Shard(2, 2)) as two:
            assert two.get("c1", "h1") == "one"  # shard 1 is still open and writing
            two.put([("c2", "h2", "two")])
        # a torn line of a writer at work is left out by a reader opening now
        with open(one.path, "ab") as fh:
            fh.write(b'{"clip_id": "c3", "prompt_sha256": "h3", "gener')
        with pytest.raises(DniaError, match="another reasoning stage"):
            GenerationCache(tmp_path, identity, "reasoning stage", Shard(1, 2)).__enter__()
        with GenerationCache(tmp_path, identity, "reasoning stage") as whole:
            assert whole.get("c1", "h1") == "one" and whole.get("c2", "h2") == "two"
            assert whole.get("c3", "h3") is None
    written = sorted(p.name for p in tmp_path.glob("*.jsonl") if p.stat().st_size)
    assert len(written) == 2 and all(".shard-" in n for n in written), written


# --- openai: against the 127.0.0.1 test server ---------------------------------------------------


@pytest.mark.slow
def test_two_openai_shards_at_once_report_as_one_run(tiny_lm, tmp_path):
    from dnia.eval.scorers.hf.scorer import HfScorer
    from tests.eval.scorers.openai_server import FakeOpenAI

    model, tokenizer = tiny_lm
    env = {**_env(tmp_path), "OPENAI_API_KEY": "sk-test-shards"}
    env.pop("OPENAI_BASE_URL", None)
    with FakeOpenAI(HfScorer(model, tokenizer, name="tiny"), api_key="sk-test-shards") as srv:
        extra = ("--base-url", srv.base_url, "--option", "concurrency=2")
        sharded, whole = tmp_path / "sharded", tmp_path / "whole"
        runs = run_together(
            [
                _cmd("openai:tiny", sharded, *extra, "--shard", "1/2"),
                _cmd("openai:tiny", sharded, *extra, "--shard", "2/2"),
            ],
            env,
        )
        for r in runs:
            assert r.returncode == 0, r.stderr
        one = subprocess.run(
            _cmd("openai:tiny", whole, *extra), env=env, cwd=REPO, capture_output=True, text=True
        )
        assert one.returncode == 0, one.stderr
    a, b = report_of(sharded), report_of(whole)
    assert a[1] == b[1]
    assert json.dumps(a[0], sort_keys=True) == json.dumps(b[0], sort_keys=True)
