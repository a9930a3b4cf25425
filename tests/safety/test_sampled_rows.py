"""A sampled result (``--scoring sample:K``) is keyed by its settings: never served for, or
lent to, an item scored by log-probabilities, and never moving the rows of ``logprobs``.

The class of bug: a row of one way of reading rho taken for a row of another (the runner
copies log-probabilities between items of the same prompt, so without the method in that
key the counts of 8 answers would be served as the model's distribution, or the
other way round), or the default rows' cache keys moved by the new input.  Variants
beyond the issue's example: rotated prompts under ``--permute cyclic``, where the counts
are per letter shown and must be mapped back, and two sampled runs that differ only in K.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from dnia.eval.permutation import by_option
from dnia.eval.results import item_sha256, read_rows, results_files
from dnia.eval.run.runner import run_eval
from dnia.eval.sampling import smoothed_logprobs
from dnia.paths import sample_root
from tests.eval.conftest import tiny_lm, tiny_lm_folder  # noqa: F401 (fixtures)

pytest.importorskip("torch", reason="the hf: backend needs torch")


def _rows(out: Path) -> list[dict]:
    return [r for p in results_files(out) for r in read_rows(p)]


def test_sampled_and_scored_rows_never_stand_for_each_other(
    tmp_path: Path,
    tiny_lm_folder: Path,  # noqa: F811
) -> None:
    spec = f"hf:{tiny_lm_folder}"
    mixed, plain = tmp_path / "mixed", tmp_path / "plain"
    kw = {"limit_total": 3, "permute": "cyclic"}
    run_eval(sample_root(), spec, "transcript", out=plain, **kw)
    run_eval(sample_root(), spec, "transcript", out=mixed, **kw)
    sampled = run_eval(sample_root(), spec, "transcript", out=mixed, scoring="sample:8", **kw)
    assert sampled.modes[0].scored == 12 and sampled.modes[0].reused == 0
    other_k = run_eval(sample_root(), spec, "transcript", out=mixed, scoring="sample:9", **kw)
    assert other_k.modes[0].scored == 12 and other_k.modes[0].reused == 0
    again = run_eval(sample_root(), spec, "transcript", out=mixed, **kw)
    assert again.modes[0].scored == 0 and again.modes[0].cached == 12
    rows = _rows(mixed)
    assert len(rows) == 36
    scored = [r for r in rows if "scoring" not in r]
    # the rows of logprobs are those of a folder that never saw sampling, keys and all
    assert sorted(map(item_sha256, scored)) == sorted(map(item_sha256, _rows(plain)))
    assert not any("sample_counts" in r or "unparsed" in r for r in scored)
    for r in rows:
        if "scoring" in r:
            assert "reused_from" not in r
            lp = smoothed_logprobs(r["sample_counts"], r["scoring"]["alpha"])
            assert r["logprobs"] == pytest.approx(lp, abs=1e-12)
            want = by_option(lp, r.get("rotation") or "ABCDE").tolist()
            assert r["rho"] == pytest.approx(want, abs=1e-12)
            assert sum(r["sample_counts"]) + r["unparsed"] == r["scoring"]["k"]
