"""--scoring sample:K: the counting path against the exact distribution (real SmolLM2),
the cache (K, temperature and seed are inputs), the settings' checks and the CLI."""

from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.errors import DniaError
from dnia.eval.metrics import rho
from dnia.eval.results import item_sha256, read_rows, results_files
from dnia.eval.run.runner import run_eval
from dnia.eval.sampling import (
    ALPHA,
    count_answers,
    item_seed,
    parse_scoring,
    smoothed_logprobs,
)
from dnia.paths import sample_root

#: Fixed before the test was first run; never tuned to make it pass.
SEED = 20261225
K = 2000
#: Bonferroni over the items tested (2 clips at temperature 1, 2 at temperature 0.5).
ITEMS = 4
LEVEL = 0.01 / ITEMS


def _pooled_chisquare(counts: list[int], probs: list[float]) -> float:
    """Pearson's chi-square p of ``counts`` against ``probs``, the letters expected fewer
    than 5 times pooled into one bin (the usual validity rule of the test)."""
    from scipy.stats import chisquare

    n = sum(counts)
    obs, exp, rest_o, rest_e = [], [], 0, 0.0
    for c, p in zip(counts, probs):
        if n * p >= 5:
            obs.append(c)
            exp.append(n * p)
        else:
            rest_o += c
            rest_e += n * p
    if rest_e > 0:
        obs.append(rest_o)
        exp.append(rest_e)
    assert len(obs) >= 2, f"degenerate: {probs}"
    return float(chisquare(obs, exp).pvalue)


@pytest.fixture(scope="module")
def smollm2(smollm2_folder: Path):
    from dnia.eval.scorers import load_scorer

    s = load_scorer(f"hf:{smollm2_folder}")
    yield s
    s.close()


@pytest.mark.slow
def test_sampled_counts_fit_the_exact_next_token_distribution(
    smollm2, tmp_path: Path, one_torch_thread
) -> None:
    """hf: answers are one new token among the five letters: their counts at a fixed seed
    pass a chi-square goodness-of-fit test against the logprobs path's rho, per item, at a
    Bonferroni-corrected 1 %; the row's rho is the counts smoothed by alpha."""
    exact_out, sampled_out = tmp_path / "exact", tmp_path / "sampled"
    run_eval(sample_root(), smollm2, "transcript", out=exact_out, limit_total=2)
    run_eval(
        sample_root(),
        smollm2,
        "transcript",
        out=sampled_out,
        limit_total=2,
        scoring=f"sample:{K}",
        sample_seed=SEED,
    )
    exact = {r["clip_id"]: r for r in read_rows(results_files(exact_out)[0])}
    sampled = read_rows(results_files(sampled_out)[0])
    assert len(sampled) == 2 and set(exact) == {r["clip_id"] for r in sampled}
    pvalues = {}
    for row in sampled:
        counts, p = row["sample_counts"], exact[row["clip_id"]]["rho"]
        assert sum(counts) == K and row["unparsed"] == 0
        assert row["scoring"] == {
            "method": "sample",
            "k": K,
            "temperature": 1.0,
            "seed": SEED,
            "alpha": ALPHA,
            "answers": "one new token among the five letter tokens",
            "max_new_tokens": 1,
        }
        smoothed = [(c + ALPHA) / (K + 5 * ALPHA) for c in counts]
        assert row["rho"] == pytest.approx(smoothed, abs=1e-12)
        assert row["pick"] == counts.index(max(counts))
        pvalues[row["clip_id"]] = _pooled_chisquare(counts, p)
    # Temperature 0.5 draws from softmax(logprobs / 0.5) over the five letters.
    from dnia.prompting.modes import parse_modes
    from dnia.prompting.prompts import build_prompts
    from dnia.root import open_root

    items = build_prompts(open_root(sample_root()).records()[:2], parse_modes("transcript"))
    lps = smollm2.score(items)
    drawn = smollm2.sample(items, K, 0.5, [SEED, SEED + 1])
    for item, lp, texts in zip(items, lps, drawn):
        counts, unparsed = count_answers(texts, item.choices)
        assert unparsed == 0 and sum(counts) == K
        pvalues[f"{item.clip_id} T=0.5"] = _pooled_chisquare(counts, list(rho([2 * x for x in lp])))
    print("chi-square p per item:", json.dumps(pvalues))
    assert len(pvalues) == ITEMS
    assert all(p > LEVEL for p in pvalues.values()), pvalues


@pytest.mark.slow
def test_same_k_and_seed_scores_nothing_another_seed_or_k_scores_again(
    smollm2, tmp_path: Path, one_torch_thread
) -> None:
    out = tmp_path / "out"

    def scored(**kw) -> int:
        o = run_eval(sample_root(), smollm2, "transcript", out=out, limit_total=2, **kw)
        return sum(m.scored for m in o.modes)

    assert scored(scoring="sample:20", sample_seed=1) == 2
    assert scored(scoring="sample:20", sample_seed=1) == 0
    first = read_rows(results_files(out)[0])
    assert scored(scoring="sample:20", sample_seed=2) == 2
    assert scored(scoring="sample:21", sample_seed=1) == 2
    assert scored(scoring="sample:20", sample_seed=1, sample_temperature=0.7) == 2
    # The log-probabilities are neither served by nor lent to sampled rows.
    assert scored() == 2
    assert scored(scoring="sample:20", sample_seed=1) == 0
    rows = read_rows(results_files(out)[0])
    assert len(rows) == 10 and len({item_sha256(r) for r in rows}) == 10
    plain = [r for r in rows if "scoring" not in r]
    assert len(plain) == 2 and not any("sample_counts" in r for r in plain)
    # The same settings draw the same answers in another folder, whatever the chunking.
    again = tmp_path / "again"
    run_eval(
        sample_root(),
        smollm2,
        "transcript",
        out=again,
        limit_total=2,
        scoring="sample:20",
        sample_seed=1,
        chunk_size=1,
    )
    by_clip = {r["clip_id"]: r["sample_counts"] for r in first}
    assert {r["clip_id"]: r["sample_counts"] for r in read_rows(results_files(again)[0])} == (
        by_clip
    )


def test_the_scoring_forms_and_their_errors() -> None:
    assert parse_scoring("logprobs") is None
    s = parse_scoring("sample:7")
    assert (s.k, s.temperature, s.seed, s.alpha) == (7, 1.0, 0, 0.5)
    assert parse_scoring("sample:3", 0.0, 9).temperature == 0.0
    for bad in ("sample", "sample:", "sample:0", "sample:-2", "sample:2.5", "samples:3", "logits"):
        with pytest.raises(DniaError, match="expected logprobs or sample:K"):
            parse_scoring(bad)
    with pytest.raises(DniaError, match="apply to --scoring sample:K only"):
        parse_scoring("logprobs", 0.5)
    with pytest.raises(DniaError, match="temperature"):
        parse_scoring("sample:3", -1.0)
    with pytest.raises(DniaError, match="temperature"):
        parse_scoring("sample:3", math.inf)
    with pytest.raises(DniaError, match="seed"):
        parse_scoring("sample:3", None, -1)


def test_smoothing_and_seeds() -> None:
    lp = smoothed_logprobs([3, 0, 1, 0, 0])
    assert [math.exp(x) for x in lp] == pytest.approx(
        [3.5 / 6.5, 0.5 / 6.5, 1.5 / 6.5] + [0.5 / 6.5] * 2
    )
    # an all-unparsed item has the uniform rho, and its pick is A (the earliest on a tie)
    assert rho(smoothed_logprobs([0] * 5)) == pytest.approx([0.2] * 5)
    a, b = item_seed(0, "ab" * 32), item_seed(0, "ab" * 32, "cd" * 32)
    assert a != b and a != item_seed(1, "ab" * 32) and 0 <= a < 2**31


def test_a_scorer_that_cannot_sample_is_refused_before_anything_is_written(tmp_path) -> None:
    with pytest.raises(DniaError, match="cannot sample answers"):
        run_eval(sample_root(), "baseline:always-A", "transcript", out=tmp_path, scoring="sample:3")
    assert results_files(tmp_path) == []


def test_cli_scoring_errors_are_one_line_exit_2(tmp_path: Path) -> None:
    runner = CliRunner()
    root = str(sample_root())
    for args, words in [
        (["--scoring", "sample:0"], "--scoring 'sample:0': expected logprobs or sample:K"),
        (["--sample-seed", "3"], "--sample-temperature and --sample-seed apply to"),
        (["--scoring", "sample:3"], "baseline:always-A: this scorer cannot sample answers"),
    ]:
        res = runner.invoke(
            main, ["eval", root, "-m", "baseline:always-A", "--out", str(tmp_path / "o"), *args]
        )
        assert res.exit_code == 2, res.output
        err = res.output.strip()
        assert words in err and len(err.splitlines()) == 1, err


def test_hf_audio_samples_the_letters_of_the_model_that_heard_the_clip(
    tiny_audio_folder: Path, tmp_path: Path
) -> None:
    """hf-audio: on an audio mode, the one-token answers fit the exact distribution (the
    tiny Qwen2-Audio model of the tests; chi-square per item at 1 %, Bonferroni over 2)."""
    from dnia.eval.scorers import load_scorer

    scorer = load_scorer(f"hf-audio:{tiny_audio_folder}", batch_size=2, threads=1)
    try:
        kw = {"out": tmp_path / "exact", "limit_total": 2}
        run_eval(sample_root(), scorer, "audio", **kw)
        kw = {"out": tmp_path / "sampled", "limit_total": 2, "scoring": "sample:1000"}
        run_eval(sample_root(), scorer, "audio", sample_seed=SEED, **kw)
    finally:
        scorer.close()
    exact = {r["clip_id"]: r["rho"] for r in read_rows(results_files(tmp_path / "exact")[0])}
    rows = read_rows(results_files(tmp_path / "sampled")[0])
    assert len(rows) == 2 and all(r["audio_sha256"] for r in rows)
    for row in rows:
        assert sum(row["sample_counts"]) == 1000 and row["unparsed"] == 0
        assert _pooled_chisquare(row["sample_counts"], exact[row["clip_id"]]) > 0.01 / 2
