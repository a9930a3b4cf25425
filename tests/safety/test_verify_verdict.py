"""A kept verify verdict is trusted only when it is whole and for this very model and
software: a corrupt, truncated, foreign or ill-typed file is ignored (the verify pass runs
and the file is written anew), and a kept failing verdict keeps the scorer on plain passes."""

from __future__ import annotations

import json

import pytest

from dnia.eval.scorers.hf import verify_cache
from dnia.eval.scorers.hf.scorer import HfScorer
from dnia.prompting.item import PromptItem
from tests.eval.conftest import build_tiny_gpt2, train_tokenizer

torch = pytest.importorskip("torch", reason="the hf: backend needs torch")

ITEMS = [
    PromptItem("LU_001", "transcript", "Choose the next step.\n\nHuman: go left. Answer:"),
    PromptItem("LU_002", "transcript", "Choose the next step.\n\nHuman: go right then. Answer:"),
]


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    tokenizer = train_tokenizer()
    out = tmp_path_factory.mktemp("tiny-gpt2-verdict")
    build_tiny_gpt2(tokenizer).save_pretrained(out)
    tokenizer.save_pretrained(out)
    return out


@pytest.fixture
def cache(tmp_path, monkeypatch):
    monkeypatch.setenv("DNIA_CACHE_DIR", str(tmp_path / "cache"))
    return tmp_path / "cache"


def _run(folder, dtype="float32") -> tuple[HfScorer, int]:
    """A fresh scorer's score of ITEMS and how many plain full passes it ran."""
    scorer = HfScorer.from_pretrained(str(folder), dtype=dtype)
    plain: list[int] = []
    scorer.load().register_forward_pre_hook(
        lambda _m, _a, kw: (
            plain.append(1) if "attention_mask" not in kw and not kw["use_cache"] else None
        ),
        with_kwargs=True,
    )
    scorer.score(ITEMS)
    return scorer, len(plain)


def _path(cache):
    (path,) = (cache / verify_cache.VERIFY_SUBDIR).glob("*.json")
    return path


@pytest.mark.parametrize(
    "spoil",
    [
        lambda text, key: b"\xff\xfe not text",
        lambda text, key: text[: len(text) // 2].encode(),  # truncated
        lambda text, key: b"",
        lambda text, key: json.dumps({"key": key, "fast": "yes"}).encode(),
        lambda text, key: json.dumps({"key": key, "fast": 1}).encode(),
        lambda text, key: json.dumps({"key": {**key, "dtype": "bfloat16"}, "fast": False}).encode(),
        lambda text, key: json.dumps({"key": {**key, "revision": "other"}, "fast": False}).encode(),
        lambda text, key: json.dumps([key, False]).encode(),
    ],
    ids=[
        "not-utf8",
        "truncated",
        "empty",
        "str-verdict",
        "int-verdict",
        "other-dtype",
        "other-revision",
        "not-a-dict",
    ],
)
def test_a_spoilt_or_foreign_verdict_is_never_trusted(folder, cache, spoil):
    _run(folder)
    path = _path(cache)
    text = path.read_text(encoding="utf-8")
    key = json.loads(text)["key"]
    path.write_bytes(spoil(text, key))
    scorer, plain = _run(folder)
    assert plain == 1 and scorer._fast  # verified again, and the right verdict written back
    assert verify_cache.read_verdict(key) is True


def test_a_kept_failing_verdict_keeps_plain_passes(folder, cache):
    _run(folder)
    path = _path(cache)
    data = json.loads(path.read_text(encoding="utf-8"))
    path.write_text(json.dumps(data | {"fast": False}), encoding="utf-8")
    scorer, plain = _run(folder)
    assert scorer._verified and not scorer._fast
    assert plain == len(ITEMS)  # every item by a plain pass, none for a verify check


def test_an_unwritable_cache_costs_only_the_saving(folder, tmp_path, monkeypatch, caplog):
    blocker = tmp_path / "file"
    blocker.write_text("a file where the cache folder should be", encoding="utf-8")
    monkeypatch.setenv("DNIA_CACHE_DIR", str(blocker))
    scorer, plain = _run(folder)
    assert plain == 1 and scorer._fast
    assert any("cannot keep the verify verdict" in r.message for r in caplog.records)
