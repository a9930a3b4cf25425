"""``openai-audio:`` against a real HTTP server on 127.0.0.1 that runs the tiny Qwen2-Audio
model behind the chat-completions shape: the WAV it is sent is decoded and heard by the model."""

from __future__ import annotations

import hashlib
import json
import logging
import math
import shutil
from pathlib import Path

import pytest
import soundfile as sf

from dnia.errors import DniaError
from dnia.eval.metrics import rho
from dnia.eval.results import read_rows, results_files
from dnia.eval.run.audio_inputs import clip_audio
from dnia.eval.run.runner import run_eval
from dnia.eval.scorers import load_scorer
from dnia.paths import sample_root
from dnia.prompting.modes import parse_modes
from dnia.prompting.prompts import build_prompts
from dnia.root import open_root
from tests.eval.scorers.openai_server import FakeOpenAI

pytest.importorskip("torch", reason="the test server serves a local torch model")

SECRET = "sk-test-audio-DO-NOT-LEAK-fedcba9876543210"
FAST = {"backoff": 0.01, "max_backoff": 0.05}


@pytest.fixture(scope="module")
def served(tiny_audio_folder: Path):
    """The tiny audio model as the server runs it (one at a time: ``model_lock``)."""
    s = load_scorer(f"hf-audio:{tiny_audio_folder}", batch_size=1)
    yield s
    s.close()


@pytest.fixture
def key(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    return SECRET


@pytest.fixture(scope="module")
def items():
    root = open_root(sample_root())
    records = root.records()[:4] + root.records()[5:7]
    modes = parse_modes("audio,audio+transcript,transcript")
    return build_prompts(records, modes, audio=clip_audio(root, records, modes))


def int16_sha256(path: str) -> str:
    samples, _ = sf.read(path, dtype="int16")
    return hashlib.sha256(samples.tobytes()).hexdigest()


def test_the_audio_arrives_intact_and_the_served_model_hears_it(served, items, key) -> None:
    with FakeOpenAI(served, api_key=key) as srv:
        scorer = load_scorer(
            "openai-audio:tiny-audio", base_url=srv.base_url, concurrency=2, **FAST
        )
        got = scorer.score(items)
        ident = scorer.identity()
        heard = list(srv.state.heard)
        chats = [s for s in srv.state.seen if s.path == "/v1/chat/completions"]
    audio_items = [i for i in items if i.audio]
    # Every clip's samples reached the model bit for bit (the sample is 16-bit PCM).
    assert sorted(heard) == sorted(int16_sha256(i.audio) for i in audio_items)
    assert ident["backend"] == "openai-audio" and ident["endpoint"] == "chat"
    assert ident["logit_bias_source"] == "server /tokenize" and ident["sample_rate"] is None
    # The log-probabilities parsed are those of the model that heard the clip, at the chat
    # reply's first token "A".."E" (the bias of 100 on all five letters leaves rho as it is).
    import torch

    ids = [served.tokenizer.encode(c, add_special_tokens=False)[0] for c in "ABCDE"]
    direct = torch.log_softmax(served.last_logits(items).double(), -1)[:, ids]
    for lp, d in zip(got, direct.tolist()):
        assert all(math.isfinite(x) for x in lp)
        assert rho(lp) == pytest.approx(rho(d), abs=1e-6)
    # The message: the text before the slot, the input_audio part, the text after it.
    parts = next(
        s.body["messages"][0]["content"]
        for s in chats
        if isinstance(s.body["messages"][0]["content"], list)
    )
    assert [p["type"] for p in parts] == ["text", "input_audio", "text"]
    assert (
        parts[0]["text"].endswith("Human Response: ") and parts[1]["input_audio"]["format"] == "wav"
    )
    texts = [
        s.body["messages"][0]["content"]
        for s in chats
        if isinstance(s.body["messages"][0]["content"], str)
    ]
    assert sorted(texts) == sorted(i.prompt for i in items if not i.audio)


def test_a_sample_rate_option_resamples_before_sending(served, items, key, tmp_path: Path) -> None:
    with FakeOpenAI(served, api_key=key) as srv:
        scorer = load_scorer(
            "openai-audio:tiny-audio", base_url=srv.base_url, sample_rate=8000, **FAST
        )
        scorer.score([i for i in items if i.audio][:1])
        body = next(s.body for s in srv.state.seen if s.path == "/v1/chat/completions")
    import base64
    import io

    part = body["messages"][0]["content"][1]["input_audio"]
    info = sf.info(io.BytesIO(base64.b64decode(part["data"])))
    assert info.samplerate == 8000 and info.channels == 1 and info.subtype == "PCM_16"


def test_429_and_5xx_are_retried_and_each_item_is_answered_once(served, items, key, caplog) -> None:
    chosen = [i for i in items if i.audio][:4]
    faults = ["429", "500", None, "drop", "500", "429"]
    with FakeOpenAI(served, api_key=key, faults=list(faults), retry_after="0") as srv:
        scorer = load_scorer(
            "openai-audio:tiny-audio", base_url=srv.base_url, concurrency=2, **FAST
        )
        with caplog.at_level(logging.INFO, logger="dnia.eval.scorers.openai.scorer"):
            got = scorer.score(chosen)
        seen = [s for s in srv.state.seen if s.path == "/v1/chat/completions"]
        heard = list(srv.state.heard)
    assert len(got) == len(chosen)
    assert len(seen) == len(chosen) + 5  # five faults, each retried
    # Heard once per answer: each clip once, and once more for the answer cut off ("drop").
    assert set(heard) == {int16_sha256(i.audio) for i in chosen} and len(heard) == len(chosen) + 1
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert (
        "openai-audio:tiny-audio" in messages and "HTTP 429" in messages and "HTTP 500" in messages
    )


def test_the_key_never_reaches_any_output(served, items, key, caplog, tmp_path: Path) -> None:
    root = tmp_path / "root"
    shutil.copytree(sample_root(), root)
    out = tmp_path / "o"
    with (
        caplog.at_level(logging.DEBUG),
        FakeOpenAI(served, api_key=key, faults=["429"], retry_after="0") as srv,
    ):
        outcome = run_eval(
            root,
            "openai-audio:tiny-audio",
            "audio,transcript",
            out=out,
            limit_total=3,
            scorer_options={"base_url": srv.base_url, **FAST},
        )
        assert all(s.authorized for s in srv.state.seen)
        srv.state.api_key = "another-key"
        bad = load_scorer("openai-audio:tiny-audio", base_url=srv.base_url, **FAST)
        with pytest.raises(DniaError, match="HTTP 401") as info:
            bad.score([i for i in items if i.audio][:1])
    assert outcome.scored == 6
    written = "".join(p.read_text() for p in out.rglob("*") if p.is_file())
    assert SECRET not in written and "openai-audio" in written
    assert SECRET not in str(info.value) and "***" in str(info.value)
    assert all(SECRET not in r.getMessage() for r in caplog.records)
    rows = [r for p in results_files(out) for r in read_rows(p)]
    assert {r["mode"] for r in rows} == {"audio", "transcript"}
    assert SECRET not in json.dumps(rows)


def test_a_server_without_logprobs_is_a_clear_stop(served, items, key) -> None:
    with FakeOpenAI(served, api_key=key, faults=["nologprobs"]) as srv:
        scorer = load_scorer("openai-audio:tiny-audio", base_url=srv.base_url, **FAST)
        with pytest.raises(DniaError, match="has no log-probabilities"):
            scorer.score([i for i in items if i.audio][:1])


def test_options_are_checked(key) -> None:
    with pytest.raises(DniaError, match="option endpoint does not apply to openai-audio"):
        load_scorer("openai-audio:m", endpoint="completions")
    with pytest.raises(DniaError, match="sample_rate"):
        load_scorer("openai-audio:m", base_url="http://127.0.0.1:9/v1", sample_rate=0)
