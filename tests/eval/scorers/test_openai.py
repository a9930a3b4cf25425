"""The openai: backend against a real HTTP server on 127.0.0.1 serving a real local model
(the tiny GPT-2 through the hf scorer), with injected faults."""

from __future__ import annotations

import json
import logging
import math

import pytest

from dnia.errors import DniaError
from dnia.eval.scorers import load_generator, load_scorer
from dnia.eval.scorers.hf.generator import HfGenerator
from dnia.eval.scorers.hf.scorer import HfScorer
from dnia.eval.scorers.openai.client import parse_retry_after, public_url
from dnia.eval.scorers.openai.scorer import PAPER_LETTER_IDS
from dnia.prompting.item import PromptItem
from tests.eval.scorers.openai_server import FakeOpenAI

torch = pytest.importorskip("torch", reason="the test server serves a local torch model")

SECRET = "sk-test-DO-NOT-LEAK-0123456789abcdef"
PREFIX = "You are a robot exploring a building. Choose the next step.\n\nHuman Response:"
TEXTS = [
    " go straight and maybe turn left. Answer:",
    " um, take the stairs, I think. Answer:",
    " turn right at the library. Answer:",
    " pass the lab and the locker room then left. Answer:",
    " uh like you will see the door? Answer:",
    " first left, second right. Answer:",
]
FAST = {"backoff": 0.01, "max_backoff": 0.05}


@pytest.fixture
def items():
    return [
        PromptItem(clip_id=f"LU_{i:03d}", mode="transcript", prompt=PREFIX + t, prefix=PREFIX)
        for i, t in enumerate(TEXTS)
    ]


@pytest.fixture
def local(tiny_lm):
    model, tokenizer = tiny_lm
    return HfScorer(model, tokenizer, name="tiny")


@pytest.fixture
def key(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    return SECRET


def _rho(logprobs):
    m = max(logprobs)
    e = [math.exp(x - m) for x in logprobs]
    return [x / sum(e) for x in e]


def _expected(local, items, letters=(" A", " B", " C", " D", " E")):
    """rho of the letters straight from the local model (what the server must reproduce)."""
    ids = [local.tokenizer.encode(c, add_special_tokens=False)[0] for c in letters]
    logits = local.last_logits([i.prompt for i in items])
    return [_rho(torch.log_softmax(row.double(), -1)[ids].tolist()) for row in logits]


def _close(rows_a, rows_b, tol):
    return max(abs(a - b) for x, y in zip(rows_a, rows_b) for a, b in zip(x, y)) < tol


def test_completions_with_tokenize_bias_equal_the_local_model(local, items, key):
    with FakeOpenAI(local, api_key=key) as srv:
        scorer = load_scorer("openai:tiny", base_url=srv.base_url, concurrency=3, **FAST)
        got = scorer.score(items)
        ident = scorer.identity()
        seen = srv.state.seen
    assert len(got) == len(items)
    assert _close([_rho(lp) for lp in got], _expected(local, items), 1e-6)
    # The bias went on the five " A".." E" ids the server's /tokenize gave, at 100.
    letter_ids = [str(i) for i in local.letter_ids]
    requests = [s for s in seen if s.path == "/v1/completions" and s.body.get("logprobs")]
    assert len(requests) == len(items)
    for s in requests:
        assert s.authorized
        assert s.body["max_tokens"] == 1 and s.body["temperature"] == 0
        assert s.body["logprobs"] == 5
        assert s.body["logit_bias"] == dict.fromkeys(letter_ids, 100)
    assert ident["logit_bias_source"] == "server /tokenize"
    assert ident["endpoint"] == "completions"
    # Under an equal bias the five letters take all the mass.
    assert all(sum(math.exp(x) for x in lp) == pytest.approx(1.0, abs=1e-6) for lp in got)


def test_without_bias_the_raw_logprobs_equal_the_local_scorer(local, items, key):
    with FakeOpenAI(local, api_key=key, tokenize=False) as srv:
        scorer = load_scorer(
            "openai:tiny", base_url=srv.base_url, top_logprobs=len(local.tokenizer)
        )
        got = scorer.score(items)
        assert scorer.identity()["logit_bias"] is None
    assert _close(got, local.score(items), 1e-4)


def test_paper_letter_ids_are_used_for_gpt35_instruct(local, key):
    scorer = load_scorer("openai:gpt-3.5-turbo-instruct", base_url="http://127.0.0.1:9/v1")
    ids, source = scorer.bias_ids("completions")
    assert ids == PAPER_LETTER_IDS["gpt-3.5-turbo-instruct"] == (362, 426, 356, 423, 469)
    assert source.startswith("paper table")


def test_faults_are_retried_and_nothing_is_lost_or_duplicated(local, items, key, caplog):
    faults = ["429", "500", "drop", None, "reset", "500", "429", "drop"]
    with FakeOpenAI(local, api_key=key, faults=list(faults), retry_after="1") as srv:
        scorer = load_scorer(
            "openai:tiny", base_url=srv.base_url, endpoint="completions", concurrency=2, **FAST
        )
        with caplog.at_level(logging.INFO, logger="dnia.eval.scorers.openai.scorer"):
            got = scorer.score(items)
        seen = [s for s in srv.state.seen if s.path == "/v1/completions" and s.body.get("logprobs")]
    assert len(got) == len(items)
    assert _close([_rho(lp) for lp in got], _expected(local, items), 1e-6)
    # Every item was asked until it succeeded: 6 answers + 7 faults in between.
    failed = [s for s in seen if s.fault not in (None,)]
    assert len(seen) == len(items) + len(failed) == len(items) + 7
    ok_prompts = [s.body["prompt"] for s in seen if s.fault is None]
    assert sorted(ok_prompts) == sorted(i.prompt for i in items)  # each answered exactly once
    # Retry-After: 1 was honoured before the retry of a rate-limited prompt.
    for s in seen:
        if s.fault == "429":
            later = [t.at for t in seen if t.body["prompt"] == s.body["prompt"] and t.at > s.at]
            assert later and min(later) - s.at >= 0.95
    messages = " ".join(r.getMessage() for r in caplog.records)
    assert "HTTP 429" in messages and "HTTP 500" in messages and "connection problem" in messages


def test_a_400_stops_at_once_without_retrying(local, items, key):
    with FakeOpenAI(local, api_key=key, faults=[None, "400"]) as srv:
        scorer = load_scorer(
            "openai:tiny", base_url=srv.base_url, endpoint="completions", concurrency=1, **FAST
        )
        with pytest.raises(DniaError, match=r"answered HTTP 400.*max_tokens is too large") as info:
            scorer.score(items)
        seen = [s for s in srv.state.seen if s.path == "/v1/completions" and s.body.get("logprobs")]
    assert len(seen) == 2  # the first item, then the 400: no retry, nothing after
    assert "\n" not in str(info.value)


def test_retries_are_bounded(local, items, key):
    with FakeOpenAI(local, api_key=key, faults=["500"] * 10) as srv:
        scorer = load_scorer(
            "openai:tiny",
            base_url=srv.base_url,
            endpoint="completions",
            concurrency=1,
            max_retries=3,
            **FAST,
        )
        with pytest.raises(DniaError, match=r"gave up after 4 attempts; last: HTTP 500"):
            scorer.score(items[:1])
        assert len([s for s in srv.state.seen if s.fault == "500"]) == 4


def test_a_response_without_logprobs_is_a_clear_stop(local, items, key):
    with FakeOpenAI(local, api_key=key, faults=["nologprobs"]) as srv:
        scorer = load_scorer(
            "openai:tiny", base_url=srv.base_url, endpoint="completions", concurrency=1, **FAST
        )
        with pytest.raises(DniaError, match="no log-probabilities") as info:
            scorer.score(items)
        scored = [
            s for s in srv.state.seen if s.path == "/v1/completions" and s.body.get("logprobs")
        ]
    assert len(scored) == 1
    assert "chance" in str(info.value)


def test_letters_missing_from_the_top_logprobs_are_a_clear_stop(local, items, key):
    with FakeOpenAI(local, api_key=key, tokenize=False) as srv:
        scorer = load_scorer("openai:tiny", base_url=srv.base_url, top_logprobs=2)
        with pytest.raises(DniaError, match=r"not among the top log-probabilities.*no logit bias"):
            scorer.score(items)


def test_chat_is_used_where_completions_is_absent(local, items, key):
    with FakeOpenAI(local, api_key=key, completions=False) as srv:
        scorer = load_scorer("openai:tiny", base_url=srv.base_url, **FAST)
        got = scorer.score(items)
        ident = scorer.identity()
        chats = [s for s in srv.state.seen if s.path == "/v1/chat/completions"]
    assert ident["endpoint"] == "chat"
    assert len(chats) == len(items)
    assert all(c.body["logprobs"] is True and c.body["top_logprobs"] == 5 for c in chats)
    # In chat the reply's first token is the bare letter: the bias is on "A".."E".
    assert _close([_rho(lp) for lp in got], _expected(local, items, letters="ABCDE"), 1e-6)


def test_the_api_key_never_appears_in_outputs_logs_or_errors(local, items, key, caplog, tmp_path):
    with (
        caplog.at_level(logging.DEBUG),
        FakeOpenAI(local, api_key=key, faults=["429", "drop"], retry_after="0") as srv,
    ):
        scorer = load_scorer("openai:tiny", base_url=srv.base_url, **FAST)
        got = scorer.score(items)
        ident = scorer.identity()
        assert all(s.authorized for s in srv.state.seen)
        # A server that rejects the key and quotes it back: the message is redacted.
        srv.state.api_key = "another-key"
        bad = load_scorer("openai:tiny", base_url=srv.base_url, **FAST)
        with pytest.raises(DniaError, match="HTTP 401") as info:
            bad.score(items[:1])
    written = json.dumps({"identity": ident, "results": got, "spec": scorer.spec})
    (tmp_path / "out.json").write_text(written)
    assert SECRET not in written
    assert SECRET not in str(info.value) and "***" in str(info.value)
    assert SECRET not in repr(scorer.client) and SECRET not in str(vars(scorer.endpoint))
    assert all(SECRET not in r.getMessage() for r in caplog.records)


def test_generator_over_completions_and_chat_equals_local_greedy(local, key):
    prompts = ["go straight and", "turn left at the library then"]
    ref_gen = HfGenerator(local.model, local.tokenizer, name="tiny")
    with FakeOpenAI(local, api_key=key) as srv:
        gen = load_generator("openai:tiny", base_url=srv.base_url, **FAST)
        assert gen.generate(prompts, max_new_tokens=6) == ref_gen.generate(
            prompts, max_new_tokens=6
        )
        assert gen.identity()["decoding"] == "greedy"
    with FakeOpenAI(local, api_key=key, completions=False) as srv:
        gen = load_generator("openai:tiny", base_url=srv.base_url, endpoint="auto", **FAST)
        got = gen.generate(prompts, system="You are a robot.", max_new_tokens=6)
        assert got == ref_gen.generate(prompts, system="You are a robot.", max_new_tokens=6)
        assert gen.identity()["endpoint"] == "chat"


def test_options_and_urls_are_checked(key, monkeypatch):
    with pytest.raises(DniaError, match="not an http"):
        load_scorer("openai:m", base_url="ftp://example.org/v1")
    with pytest.raises(DniaError, match="endpoint must be one of"):
        load_scorer("openai:m", base_url="http://127.0.0.1:9/v1", endpoint="responses")
    with pytest.raises(DniaError, match="letter_token_ids"):
        load_scorer("openai:m", base_url="http://127.0.0.1:9/v1", letter_token_ids=[1, 2])
    with pytest.raises(DniaError, match="does not apply"):
        load_scorer("openai:m", base_url="http://127.0.0.1:9/v1", dtype="bfloat16")
    monkeypatch.delenv("OPENAI_API_KEY")
    with pytest.raises(DniaError, match="OPENAI_API_KEY"):
        load_scorer("openai:gpt-3.5-turbo-instruct")
    monkeypatch.setenv("OPENAI_BASE_URL", "http://user:pw@127.0.0.1:9/v1?x=1")
    scorer = load_scorer("openai:m")
    assert scorer.client.public_base_url == "http://127.0.0.1:9/v1"
    assert public_url("https://a:b@h.example:8443/v1?k=v#f") == "https://h.example:8443/v1"


def test_unreachable_server_gives_up_with_a_clear_message(key):
    scorer = load_scorer(
        "openai:m", base_url="http://127.0.0.1:9/v1", endpoint="completions", max_retries=1, **FAST
    )
    with pytest.raises(DniaError, match=r"gave up after 2 attempts; last: connection problem"):
        scorer.score([PromptItem("LU_001", "t", "Answer:")])


def test_retry_after_parsing():
    assert parse_retry_after("3") == 3.0
    assert parse_retry_after("0.5") == 0.5
    assert parse_retry_after("Wed, 21 Oct 2015 07:28:00 GMT", now=1445412470.0) == 10.0
    assert parse_retry_after("soon") is None and parse_retry_after(None) is None
