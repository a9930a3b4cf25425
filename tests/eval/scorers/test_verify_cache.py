"""The hf: scorer's verify verdict kept on disk: a second scorer of the same model and
software runs no plain pass; a change of dtype or dnia version runs it again."""

from __future__ import annotations

import json

import pytest

from dnia.eval.scorers.hf import verify_cache
from dnia.eval.scorers.hf.scorer import HfScorer
from dnia.prompting.item import PromptItem

torch = pytest.importorskip("torch", reason="the hf: backend needs torch")

PREFIX = "You are a robot in a building. Choose the next step.\n\n"
ITEMS = [
    PromptItem("LU_001", "transcript", PREFIX + "Human: go straight. Answer:"),
    PromptItem("LU_002", "transcript", PREFIX + "Human: um turn left at the hall. Answer:"),
    PromptItem("LU_003", "transcript", PREFIX + "Human: take the stairs and then right. Answer:"),
]


@pytest.fixture
def cache(tmp_path, monkeypatch):
    """A fresh ``DNIA_CACHE_DIR``."""
    folder = tmp_path / "dnia-cache"
    monkeypatch.setenv("DNIA_CACHE_DIR", str(folder))
    return folder


def _scorer(folder, dtype="float32") -> tuple[HfScorer, list[int]]:
    """A fresh scorer of the folder, its weights loaded, and a list that counts its plain
    full passes (no attention mask, no cache: what the verify check runs)."""
    scorer = HfScorer.from_pretrained(str(folder), dtype=dtype, batch_size=4)
    plain: list[int] = []

    def hook(_module, _args, kwargs):
        if "attention_mask" not in kwargs and kwargs.get("use_cache") is False:
            plain.append(1)

    scorer.load().register_forward_pre_hook(hook, with_kwargs=True)
    return scorer, plain


def _verdicts(cache):
    return sorted((cache / verify_cache.VERIFY_SUBDIR).glob("*.json"))


def test_a_second_scorer_of_the_same_model_runs_no_verify_pass(tiny_lm_folder, cache):
    first, plain = _scorer(tiny_lm_folder)
    want = first.score(ITEMS)
    assert len(plain) == 1 and first._verified and first._fast
    (path,) = _verdicts(cache)
    kept = json.loads(path.read_text(encoding="utf-8"))
    assert kept["fast"] is True and kept["key"]["revision"] == first.revision
    assert kept["key"]["dtype"] == "float32" and 0 <= kept["max_diff"] <= 1e-4

    second, plain = _scorer(tiny_lm_folder)
    got = second.score(ITEMS)
    assert plain == [] and second._verified and second._fast
    for a, b in zip(got, want):
        assert a == pytest.approx(b, abs=1e-5)


def test_a_changed_dtype_or_dnia_version_verifies_again(tiny_lm_folder, cache, monkeypatch):
    _scorer(tiny_lm_folder)[0].score(ITEMS)
    bf16, plain = _scorer(tiny_lm_folder, dtype="bfloat16")
    bf16.score(ITEMS)
    assert len(plain) == 1 and len(_verdicts(cache)) == 2

    import dnia

    monkeypatch.setattr(dnia, "__version__", dnia.__version__ + ".post1")
    again, plain = _scorer(tiny_lm_folder)
    again.score(ITEMS)
    assert len(plain) == 1 and len(_verdicts(cache)) == 3


def test_a_model_without_a_revision_is_verified_every_time(tiny_lm, cache):
    model, tokenizer = tiny_lm
    plain: list[int] = []
    hook = model.register_forward_pre_hook(
        lambda _m, _a, kw: (
            plain.append(1) if "attention_mask" not in kw and not kw["use_cache"] else None
        ),
        with_kwargs=True,
    )
    try:
        for _ in range(2):
            HfScorer(model, tokenizer, name="tiny").score(ITEMS)
    finally:
        hook.remove()
    assert len(plain) == 2 and _verdicts(cache) == []
