"""A random tiny GPT-2 with a long context, for the reasoning and attack stages.

The paper's generation prompts (system prompt, in-context example, clip) run to
about 1900 tokens with the small tokenizer trained in ``tests/eval/conftest.py``,
beyond the 1024 positions of its ``tiny_lm``; this one has 4096.  It is a real
transformers model (random weights): its greedy answers are junk, which is what
the robust parsing and the fallbacks are for.
"""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.eval.conftest import build_tiny_gpt2, train_tokenizer


def build_long_tiny(folder: Path) -> Path:
    """Save a 2-layer, 64-wide GPT-2 with 4096 positions and its tokenizer into ``folder``."""
    pytest.importorskip("torch", reason="the hf: backend needs torch (pip install 'dnia[eval]')")
    import torch

    torch.set_num_threads(min(2, int(os.environ.get("OMP_NUM_THREADS", "2"))))
    tokenizer = train_tokenizer()
    build_tiny_gpt2(tokenizer, seed=1, initializer_range=0.02).save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    return folder


class CountingGenerator:
    """Wraps a real generator and counts the prompts it was asked (to see the cache work)."""

    def __init__(self, inner) -> None:
        self.inner = inner
        self.spec = inner.spec
        self.prompts = 0

    def identity(self):
        return self.inner.identity()

    def generate(self, prompts, *, system=None, max_new_tokens=256):
        self.prompts += len(prompts)
        return self.inner.generate(prompts, system=system, max_new_tokens=max_new_tokens)
