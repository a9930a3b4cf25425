"""--scoring sample:K against a 127.0.0.1 server that refuses ``logprobs`` as OpenAI's gpt-4o
audio models do, and serves sampled answers of a real model otherwise."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.errors import DniaError
from dnia.eval.results import read_rows, results_files
from dnia.eval.run.runner import run_eval
from dnia.eval.sampling import count_answers
from dnia.eval.scorers import load_scorer
from dnia.paths import sample_root
from dnia.prompting.modes import parse_modes
from dnia.prompting.prompts import build_prompts
from dnia.root import open_root
from tests.eval.scorers.openai_server import FakeOpenAI

pytest.importorskip("torch", reason="the test server serves a local torch model")

FAST = {"backoff": 0.01, "max_backoff": 0.05}


@pytest.fixture(scope="module")
def served(smollm2_folder: Path):
    s = load_scorer(f"hf:{smollm2_folder}")
    yield s
    s.close()


@pytest.fixture(autouse=True)
def _no_env(monkeypatch) -> None:
    monkeypatch.delenv("OPENAI_API_KEY", raising=False)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)


def _eval(base_url: str, out: Path, *extra: str):
    return CliRunner().invoke(
        main,
        [
            "eval",
            str(sample_root()),
            "-m",
            "openai-audio:gpt-4o-audio-preview",
            "--base-url",
            base_url,
            "--limit-total",
            "2",
            "--out",
            str(out),
            "--no-report",
            "--option",
            "backoff=0.01",
            *extra,
        ],
    )


def test_logprobs_refused_names_scoring_sample_and_sample_k_works(served, tmp_path) -> None:
    with FakeOpenAI(served, refuse_logprobs=True) as srv:
        refused = _eval(srv.base_url, tmp_path / "refused")
        sampled = _eval(srv.base_url, tmp_path / "sampled", "--scoring", "sample:12")
        bodies = [s.body for s in srv.state.seen if s.path == "/v1/chat/completions"]
        answered = list(srv.state.answered)
    # The default (logprobs): the one-line error naming the method to use, exit 2, no rows.
    assert refused.exit_code == 2, refused.output
    err = refused.output.strip()
    assert len(err.splitlines()) == 1
    assert "refuses log-probabilities" in err and "'logprobs' is not supported" in err
    assert "--scoring sample:K" in err
    assert not any(read_rows(p) for p in results_files(tmp_path / "refused"))
    # sample:12: 12 answers per prompt in one request (n), no logprobs, the seed stated.
    assert sampled.exit_code == 0, sampled.output
    asked = [b for b in bodies if "logprobs" not in b]
    assert len(asked) == 2
    assert all(b["n"] == 12 and b["temperature"] == 1.0 and b["max_tokens"] == 8 for b in asked)
    assert len({b["seed"] for b in asked}) == 2 and "logit_bias" not in asked[0]
    rows = read_rows(results_files(tmp_path / "sampled")[0])
    assert len(rows) == 2 and len(answered) == 24
    # The rows count what the server answered, read by the parser against the options.
    items = build_prompts(open_root(sample_root()).records()[:2], parse_modes("transcript"))
    by_prompt = {i.prompt.rstrip(): i for i in items}
    by_clip = {r["clip_id"]: r for r in rows}
    for n, body in enumerate(asked):
        item = by_prompt[body["messages"][0]["content"]]
        row = by_clip[item.clip_id]
        counts, unparsed = count_answers(answered[12 * n : 12 * (n + 1)], item.choices)
        assert (row["sample_counts"], row["unparsed"]) == (counts, unparsed)
        assert sum(counts) + unparsed == 12
        assert row["scoring"]["answers"] == "free text" and row["scoring"]["max_tokens"] == 8


@pytest.mark.slow
def test_a_server_without_n_is_asked_again_until_k_answers(served, tmp_path) -> None:
    root = open_root(sample_root())
    items = build_prompts(root.records()[:1], parse_modes("transcript"))
    with FakeOpenAI(served, refuse_logprobs=True, n_supported=False) as srv:
        scorer = load_scorer("openai-audio:gpt-4o-audio-preview", base_url=srv.base_url, **FAST)
        answers = scorer.sample(items, 3, 0.8, [100])
        bodies = [s.body for s in srv.state.seen if s.path == "/v1/chat/completions"]
        answered = list(srv.state.answered)
    assert answers == [answered]
    assert [b["seed"] for b in bodies] == [100, 101, 102]
    assert [b["n"] for b in bodies] == [3, 2, 1] and len(answered) == 3
    assert all(b["temperature"] == 0.8 for b in bodies)


def test_a_200_without_logprobs_names_scoring_sample_too(served, tmp_path) -> None:
    with (
        FakeOpenAI(served, faults=["nologprobs"] * 8) as srv,
        pytest.raises(DniaError, match="--scoring sample:K"),
    ):
        run_eval(
            sample_root(),
            "openai:served",
            "transcript",
            out=tmp_path,
            limit_total=1,
            scorer_options={"base_url": srv.base_url, "endpoint": "chat", **FAST},
        )


def test_openai_audio_samples_answers_of_the_model_that_heard_the_clip(
    tiny_audio_folder: Path, tmp_path: Path
) -> None:
    served = load_scorer(f"hf-audio:{tiny_audio_folder}", batch_size=1)
    try:
        with FakeOpenAI(served, refuse_logprobs=True) as srv:
            res = _eval(srv.base_url, tmp_path, "--modes", "audio", "--scoring", "sample:6")
            heard = list(srv.state.heard)
            answered = list(srv.state.answered)
    finally:
        served.close()
    assert res.exit_code == 0, res.output
    rows = read_rows(results_files(tmp_path)[0])
    assert len(rows) == 2 and len(heard) == 2 and len(answered) == 12
    assert all(sum(r["sample_counts"]) + r["unparsed"] == 6 for r in rows)
