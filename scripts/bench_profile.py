"""The ``--profile`` half of ``scripts/bench_eval.py``: where dnia's scoring time goes, by stage.

:func:`profile_scoring` scores the bench's prompts with a fresh
:class:`dnia.eval.scorers.hf.scorer.HfScorer` and times, from the outside
(wrappers and forward hooks, nothing in ``dnia`` changed for it):

* model load (``scorer.load()``, the weights read and bound);
* set-up per call: the time in ``score()`` outside every stage below
  before its first forward pass (length checks, the letter tensor);
* tokenising (``scorer.encode``);
* tree build (:func:`dnia.eval.scorers.hf.fast.prefix_tree.build_tree`);
* the verify pass (``_check_fast_path``: its fast passes and the plain one);
* every other forward pass by its padded size (rows x width tokens): count,
  padded tokens, real tokens (the attention mask's new positions) and seconds;
  a pass over a prompt's first shared run alone (the system prompt, no
  attention mask given) is counted as its own line;
* Python between passes: the rest of ``score()`` (cache slicing and
  left-padding, log-softmax per row, the tree walk).

Seconds are wall seconds of this process (``time.perf_counter``); on a
shared machine the counts (passes, tokens) are the steadier measure.

:func:`op_profile` (``bench_eval.py --profile --profile-ops``) runs the call
once more under ``torch.profiler`` and sums each operator's self time
(the time in it, not in the operators it calls; an operator's own threads
counted once) by kind (:data:`OP_KINDS`): the linear layers' matmuls, the
attention kernel, element-wise ops and norms, copies and indexing, other.
"""

from __future__ import annotations

import contextlib
import time
from collections import defaultdict
from collections.abc import Iterator
from typing import Any

#: Upper bounds of the pass-size buckets, in padded tokens (rows x width).
SIZE_BUCKETS = (64, 256, 1024, 4096)


def bucket(tokens: int) -> str:
    """The name of the size bucket of a pass of ``tokens`` padded tokens."""
    low = 1
    for high in SIZE_BUCKETS:
        if tokens < high:
            return f"pass {low}-{high - 1} tok"
        low = high
    return f"pass >={low} tok"


class StageProfile:
    """Counts, tokens and seconds per stage of one ``score()`` call (module docstring)."""

    def __init__(self) -> None:
        self.count: dict[str, int] = defaultdict(int)
        self.tokens: dict[str, int] = defaultdict(int)
        self.real: dict[str, int] = defaultdict(int)
        self.seconds: dict[str, float] = defaultdict(float)
        self.stage: str | None = None  # the wrapped stage now running (forwards inside it are its)
        self.first_pass_at: float | None = None
        self.stage_before_first = 0.0  # seconds of stages before the first pass
        self._t0 = 0.0
        self._pass_key = ""

    def add(self, key: str, seconds: float, tokens: int = 0, real: int = 0) -> None:
        self.count[key] += 1
        self.seconds[key] += seconds
        self.tokens[key] += tokens
        self.real[key] += real

    @contextlib.contextmanager
    def timing(self, key: str) -> Iterator[None]:
        """Time a stage; nested stages and passes inside it count as it."""
        if self.stage is not None:
            yield
            return
        self.stage, t0 = key, time.perf_counter()
        try:
            yield
        finally:
            dt = time.perf_counter() - t0
            self.add(key, dt)
            if self.first_pass_at is None:
                self.stage_before_first += dt
            self.stage = None

    def pre_hook(self, module: Any, args: tuple, kwargs: dict) -> None:
        ids = kwargs.get("input_ids", args[0] if args else None)
        rows, width = (int(ids.shape[0]), int(ids.shape[1])) if ids is not None else (0, 0)
        mask = kwargs.get("attention_mask")
        real = rows * width
        if mask is not None:
            real = int(mask[:, -width:].sum()) if width else 0
        if self.stage is not None:
            self._pass_key = ""
        elif mask is None and kwargs.get("use_cache") is not False:
            self._pass_key = "first shared run alone"
        else:
            self._pass_key = bucket(rows * width)
        self._tokens = (rows * width, real)
        self._t0 = time.perf_counter()
        if self.first_pass_at is None:
            self.first_pass_at = self._t0

    def post_hook(self, module: Any, args: tuple, kwargs: dict, out: Any) -> None:
        if self._pass_key:
            self.add(self._pass_key, time.perf_counter() - self._t0, *self._tokens)


@contextlib.contextmanager
def profiled(scorer: Any, profile: StageProfile) -> Iterator[None]:
    """Wrap ``scorer``'s stages and hook its model's forward for ``profile``."""
    from dnia.eval.scorers.hf.fast import tree_passes

    model = scorer.model
    encode, check, build = scorer.encode, scorer._check_fast_path, tree_passes.build_tree

    def timed_encode(prompt):
        with profile.timing("tokenising"):
            return encode(prompt)

    def timed_check(first):
        with profile.timing("verify pass"):
            return check(first)

    def timed_build(*a, **k):
        with profile.timing("tree build"):
            return build(*a, **k)

    scorer.encode, scorer._check_fast_path, tree_passes.build_tree = (
        timed_encode,
        timed_check,
        timed_build,
    )
    pre = model.register_forward_pre_hook(profile.pre_hook, with_kwargs=True)
    post = model.register_forward_hook(profile.post_hook, with_kwargs=True)
    try:
        yield
    finally:
        pre.remove()
        post.remove()
        del scorer.encode, scorer._check_fast_path
        tree_passes.build_tree = build


def profile_scoring(make_scorer, items: list) -> tuple[StageProfile, list[list[float]]]:
    """Load a scorer (``make_scorer()``), score ``items`` once under :func:`profiled`."""
    profile = StageProfile()
    t0 = time.perf_counter()
    scorer = make_scorer()
    scorer.load()
    profile.add("model load", time.perf_counter() - t0)
    with profiled(scorer, profile):
        t0 = time.perf_counter()
        out = scorer.score(items)
        total = time.perf_counter() - t0
    first = (profile.first_pass_at or t0) - t0
    profile.add("set-up per call", max(first - profile.stage_before_first, 0.0))
    measured = sum(v for k, v in profile.seconds.items() if k != "model load")
    profile.add("Python between passes", max(total - measured, 0.0))
    profile.add("score() total", total)
    return profile, out


def profile_table(profile: StageProfile) -> str:
    """The profile as a table: stage, count, padded and real tokens, seconds, share of score()."""
    total = profile.seconds["score() total"] or 1.0
    order = ["model load", "set-up per call", "tokenising", "tree build", "verify pass"]
    order += ["first shared run alone"]
    order += sorted((k for k in profile.seconds if k.startswith("pass ")), key=_bucket_order)
    order += ["Python between passes", "score() total"]
    lines = [f"{'stage':<26} {'count':>6} {'tokens':>8} {'real':>8} {'seconds':>8} {'share':>6}"]
    for key in order:
        if key not in profile.seconds:
            continue
        tok = f"{profile.tokens[key]:8d}" if profile.tokens[key] else f"{'':8}"
        real = f"{profile.real[key]:8d}" if profile.real[key] else f"{'':8}"
        share = "" if key == "model load" else f"{profile.seconds[key] / total:6.1%}"
        lines.append(
            f"{key:<26} {profile.count[key]:6d} {tok} {real} {profile.seconds[key]:8.2f} {share:>6}"
        )
    passes = [k for k in profile.seconds if k.startswith("pass ") or k.startswith("first ")]
    lines.append(
        f"forward passes outside verify: {sum(profile.count[k] for k in passes)}, "
        f"padded tokens {sum(profile.tokens[k] for k in passes)}, "
        f"real tokens {sum(profile.real[k] for k in passes)}"
    )
    return "\n".join(lines)


def _bucket_order(key: str) -> int:
    digits = "".join(c if c.isdigit() else " " for c in key).split()
    return int(digits[0]) if digits else 0


#: torch operators by kind, for :func:`op_table` (self time; anything else is "other").
OP_KINDS: dict[str, tuple[str, ...]] = {
    "matmul (linear layers)": ("aten::mm", "aten::addmm", "aten::bmm", "aten::baddbmm"),
    "attention kernel": (
        "aten::_scaled_dot_product_flash_attention_for_cpu",
        "aten::_scaled_dot_product_attention_math",
        "aten::_softmax",
    ),
    "element-wise and norms": (
        "aten::mul", "aten::add", "aten::add_", "aten::silu", "aten::rsqrt", "aten::pow",
        "aten::mean", "aten::neg", "aten::sub", "aten::div", "aten::exp", "aten::sum",
        "aten::log_softmax", "aten::_log_softmax", "aten::where", "aten::masked_fill",
    ),
    "copies, cat, indexing": (
        "aten::copy_", "aten::cat", "aten::index", "aten::index_select", "aten::embedding",
        "aten::clone", "aten::contiguous", "aten::fill_", "aten::zero_", "aten::empty",
        "aten::gather", "aten::scatter", "aten::_to_copy", "aten::index_put_",
    ),
}  # fmt: skip


def op_profile(scorer: Any, items: list) -> dict[str, float]:
    """Self seconds of one ``scorer.score(items)`` by kind of torch operator (:data:`OP_KINDS`).

    Runs the call under ``torch.profiler`` (CPU activities, no shapes): the
    profiler adds some overhead per operator, so the shares, not the
    seconds, are the measure.  The key ``"score() wall"`` holds the call's
    wall seconds.
    """
    import torch

    kind_of = {name: kind for kind, names in OP_KINDS.items() for name in names}
    t0 = time.perf_counter()
    with torch.profiler.profile(activities=[torch.profiler.ProfilerActivity.CPU]) as prof:
        scorer.score(items)
    wall = time.perf_counter() - t0
    out: dict[str, float] = defaultdict(float)
    for event in prof.key_averages():
        out[kind_of.get(event.key, "other")] += event.self_cpu_time_total / 1e6
    out["score() wall"] = wall
    return dict(out)


def op_table(ops: dict[str, float]) -> str:
    """:func:`op_profile` as a table: kind, self seconds of its operators, share of them all."""
    total = sum(v for k, v in ops.items() if k != "score() wall") or 1.0
    lines = [f"{'operator kind':<26} {'self s':>10} {'share':>6}"]
    for kind in [*OP_KINDS, "other"]:
        if kind in ops:
            lines.append(f"{kind:<26} {ops[kind]:10.2f} {ops[kind] / total:6.1%}")
    lines.append(f"under the profiler the call took {ops['score() wall']:.2f} s wall")
    return "\n".join(lines)
