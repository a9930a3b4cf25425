"""``dnia options``: the paper's stage 1 (a reasoning and five choices per clip, as JSON).

Real models only: the random tiny GPT-2 of ``tests/eval/conftest.py`` (saved
with ``save_pretrained`` and loaded through ``hf:FOLDER``, so the whole
command runs in seconds; it writes random text, so under the default schema
its E is never the fallback and every set fails the checks, while with
``--pin-fallback`` its sets pass), SmolLM2-135M-Instruct on every clip of the
sample, and the tiny model behind a real HTTP server on 127.0.0.1 for
``openai:``.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner, Result

from dnia.cli import main
from dnia.errors import DniaError
from dnia.eval.options.checks import AnswerRejected, parse_answer
from dnia.eval.options.generate import RETRY_TEMPERATURE, generate_options
from dnia.eval.options.table import read_options
from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT, generation_prompt
from dnia.ingest.recordings import fill_annotation
from dnia.paths import sample_root
from dnia.prompting.cue_texts import load_cue_texts
from dnia.prompting.modes import parse_mode
from dnia.prompting.prompts import build_prompt, prompt_sha256
from dnia.root import open_root
from dnia.sources import FALLBACK_OPTION, read_annotation
from dnia.store import read_table
from tests.ingest.test_recordings import SOURCES, findings, recordings_root, validate_json
from tests.transcribe.conftest import writable_copy

pytest.importorskip(
    "lmformatenforcer", reason="constrained decoding needs pip install 'dnia[eval]'"
)

#: Short fields keep the random model's answers (one character a token) quick.
SHORT = ["--reasoning-max-chars", "60", "--option-max-chars", "30"]
#: The pinned fallback (the random model's sets then pass), its retries and short fields.
PINNED = ["--pin-fallback", "--retries", "4", *SHORT]
SECRET = "sk-test-DO-NOT-LEAK-options-0123456789"

pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(autouse=True)
def _private_cache(private_cache: Path) -> Path:
    return private_cache


@pytest.fixture
def tiny(tiny_lm_folder: Path) -> str:
    return f"hf:{tiny_lm_folder}"


@pytest.fixture
def sample(tmp_path: Path) -> Path:
    return writable_copy(sample_root(), tmp_path / "sample")


def dnia(*args: str | Path) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def options(root: Path, generator: str, *extra: str | Path, json_path: Path | None = None):
    """``dnia options`` and its ``--json`` report."""
    json_path = json_path or root.parent / "options-report.json"
    res = dnia(
        "options", root, "--generator", generator, "--no-progress", "--json", json_path, *extra
    )
    assert "Traceback" not in res.output, res.output
    report = json.loads(json_path.read_text(encoding="utf-8")) if json_path.is_file() else None
    return res, report


def _ids(root: Path) -> list[str]:
    return [r.clip_id for r in read_annotation(root / "annotation.csv")]


@pytest.mark.slow
def test_a_set_failing_the_checks_is_retried_then_reported_never_replaced(sample, tiny) -> None:
    res, report = options(sample, tiny, "--shape", "no-cue", "--retries", "2", *SHORT)
    clips = {c["clip_id"]: c for c in report["clips"]}
    assert sorted(clips) == sorted(_ids(sample))
    for c in clips.values():
        for a in c["attempts"]:
            parse_answer(a["output"])  # well-formed JSON of the schema, whatever the model
    failed = [cid for cid, c in clips.items() if not c["ok"]]
    assert failed, "a random model wrote the exact fallback text as E"
    for cid in failed:
        attempts = clips[cid]["attempts"]
        assert [(a["temperature"], a["seed"]) for a in attempts] == [
            (0.0, 0),
            (RETRY_TEMPERATURE, 1),
            (RETRY_TEMPERATURE, 2),
        ]
        assert all(a["reason"] for a in attempts)
        assert clips[cid]["reason"] == attempts[-1]["reason"]
        assert "option E is" in clips[cid]["reason"]
        assert clips[cid]["choices"] is None
    assert res.exit_code == 1
    assert "failed the checks after the retries: " in res.stderr
    assert all(cid in res.stderr for cid in failed)
    rows = read_options(sample / "derived" / "options.parquet")
    assert sorted(rows) == sorted(cid for cid, c in clips.items() if c["ok"])
    _, prov = read_table(sample / "derived" / "options.parquet", "options")
    assert set(prov["failed"]) == set(failed)
    # The release's annotation is read only: nothing was filled into it.
    assert (sample / "annotation.csv").read_bytes() == (
        sample_root() / "annotation.csv"
    ).read_bytes()


@pytest.mark.slow
def test_pinned_fallback_passes_and_a_rerun_generates_nothing(sample, tiny) -> None:
    res, report = options(sample, tiny, "--shape", "no-cue", *PINNED)
    assert res.exit_code == 0, res.output
    assert report["failed"] == [] and report["cached"] == 0
    attempts = sum(len(c["attempts"]) for c in report["clips"])
    assert report["generated"] == attempts
    rows = read_options(sample / "derived" / "options.parquet")
    assert list(rows) == _ids(sample)  # annotation order
    records = {r.clip_id: r for r in read_annotation(sample / "annotation.csv")}
    for cid, row in rows.items():
        assert len(row["choices"]) == 5 and row["choices"][-1] == FALLBACK_OPTION
        assert len(set(row["choices"])) == 5 and all(c.strip() for c in row["choices"])
        assert isinstance(row["reasoning"], str) and row["shape"] == "no-cue"
        assert row["generator"] == tiny
        prompt = generation_prompt(records[cid].transcription)
        assert row["prompt_sha256"] == prompt_sha256(f"{GENERATION_SYSTEM_PROMPT}\x00{prompt}")
    assert f"({len(rows)} of {len(rows)} clips;" in res.output

    again, report2 = options(sample, tiny, "--shape", "no-cue", *PINNED)
    assert again.exit_code == 0
    assert report2["generated"] == 0 and report2["cached"] == attempts
    assert read_options(sample / "derived" / "options.parquet") == rows

    forced, report3 = options(sample, tiny, "--shape", "no-cue", "--force", *PINNED)
    assert forced.exit_code == 0
    assert report3["generated"] == attempts and report3["cached"] == 0
    assert read_options(sample / "derived" / "options.parquet") == rows  # seeded: the same


def test_an_extra_check_that_refuses_removes_the_earlier_rows(sample, tiny) -> None:
    res, _ = options(sample, tiny, "--shape", "no-cue", *PINNED)
    assert res.exit_code == 0, res.output
    before = read_options(sample / "derived" / "options.parquet")

    def no_sets(options) -> None:
        raise AnswerRejected("this lab wants every option to name a landmark")

    from dnia.eval.options.schema import options_schema

    schema = options_schema(reasoning_max_chars=60, option_max_chars=30, pin_fallback=True)
    outcome = generate_options(
        sample, tiny, shape="no-cue", retries=0, schema=schema, extra_checks=[no_sets]
    )
    assert outcome.generated == 0 and outcome.cached == len(before)  # the greedy answers, cached
    assert sorted(outcome.removed) == sorted(before)
    assert all(c.reason == "this lab wants every option to name a landmark" for c in outcome.clips)
    assert read_options(sample / "derived" / "options.parquet") == {}


@pytest.mark.slow
def test_the_cue_shape_puts_each_clips_cue_block_in_its_prompt(sample, tiny) -> None:
    res, _ = options(sample, tiny, *PINNED)
    assert res.exit_code == 0, res.output
    r = open_root(sample)
    records = r.records()
    blocks = load_cue_texts(r, records, [parse_mode("cues")])
    rows = read_options(sample / "derived" / "options.parquet")
    for rec in records:
        prompt = generation_prompt(rec.transcription, cue_block=blocks[rec.clip_id])
        assert blocks[rec.clip_id] in prompt
        assert rows[rec.clip_id]["prompt_sha256"] == prompt_sha256(
            f"{GENERATION_SYSTEM_PROMPT}\x00{prompt}"
        )
        assert rows[rec.clip_id]["shape"] == "cue"


def test_what_the_prompt_needs_is_named_in_one_line(tmp_path, sample, tiny) -> None:
    (sample / "derived" / "cues.parquet").unlink()
    res, report = options(sample, tiny, *SHORT)
    assert res.exit_code == 2 and report is None
    [line] = res.stderr.strip().splitlines()
    assert "cues.parquet not found" in line and f"dnia precompute-cues {sample}" in line
    assert "--shape no-cue" in line
    assert not (sample / "derived" / "options.parquet").exists()

    root = recordings_root(tmp_path)
    res, _ = options(root, tiny, "--shape", "no-cue", *SHORT)
    assert res.exit_code == 2
    [line] = res.stderr.strip().splitlines()
    assert "no transcription yet for hallway_01, hallway_02, stairs" in line
    assert f"dnia transcribe {root} --fill" in line


@pytest.mark.slow
def test_transcribe_fill_and_options_complete_new_recordings(tmp_path, tiny) -> None:
    root = recordings_root(tmp_path)
    res = dnia("transcribe", root, "--fill", "-j", "1")
    assert res.exit_code == 0, res.output
    res, report = options(root, tiny, "--shape", "no-cue", *PINNED)
    assert res.exit_code == 0, res.output
    rows = read_options(root / "derived" / "options.parquet")
    annotation = {r.clip_id: r for r in open_root(root).records()}
    assert sorted(rows) == sorted(SOURCES) == report["filled"]
    for cid, row in rows.items():
        assert list(annotation[cid].choices) == row["choices"]
    assert "choices filled into the annotation: hallway_01, hallway_02, stairs" in res.output
    # What is left to fill: the organiser's type and the listeners' label.
    report = validate_json(root, tmp_path)
    assert findings(report, "annotation.") == {
        ("warning", f"annotation.missing_{w}", c) for c in SOURCES for w in ("type", "label")
    }

    # Choices the organiser corrected by hand are kept on a forced rerun.
    edited = (
        "Take the stairs up",
        "Take the stairs down",
        "Take the lift",
        "Wait",
        FALLBACK_OPTION,
    )
    fill_annotation(root, {"stairs": {"choices": edited}})
    res, report = options(root, tiny, "--shape", "no-cue", "--force", *PINNED)
    assert res.exit_code == 0
    assert report["kept_in_annotation"] == ["stairs"] and report["filled"] == []
    assert {r.clip_id: r for r in open_root(root).records()}["stairs"].choices == edited
    assert "the annotation's own choices kept (edited by hand): stairs" in res.output


def test_eval_choices_from_generated_scores_against_the_table(tmp_path, sample, tiny) -> None:
    res, _ = options(sample, tiny, "--shape", "no-cue", *PINNED)
    assert res.exit_code == 0, res.output
    rows = read_options(sample / "derived" / "options.parquet")
    out = {}
    for source in ("release", "generated"):
        out[source] = tmp_path / f"eval-{source}"
        res = dnia(
            "eval", "run", sample, "--model", tiny, "--modes", "transcript",
            "--choices-from", source, "--out", out[source], "--no-report",
        )  # fmt: skip
        assert res.exit_code == 0, res.output
    scored = {}
    for source, folder in out.items():
        [results] = (folder / "results").glob("*.jsonl")
        scored[source] = {
            row["clip_id"]: row for row in map(json.loads, results.read_text().splitlines())
        }
    for rec in read_annotation(sample / "annotation.csv"):
        gen = rec.__class__(**{**rec.__dict__, "choices": tuple(rows[rec.clip_id]["choices"])})
        want = prompt_sha256(build_prompt(gen, "transcript").prompt)
        assert scored["generated"][rec.clip_id]["prompt_sha256"] == want
        assert scored["release"][rec.clip_id]["prompt_sha256"] != want
        assert all(math.isfinite(x) for x in scored["generated"][rec.clip_id]["logprobs"])

    # A clip with no row is named before anything is scored.
    table = sample / "derived" / "options.parquet"
    shutil.move(table, tmp_path / "options.parquet")
    res = dnia(
        "eval", "run", sample, "--model", tiny, "--modes", "transcript",
        "--choices-from", "generated", "--out", tmp_path / "eval-none", "--no-report",
    )  # fmt: skip
    assert res.exit_code == 2
    assert "options.parquet not found: no options for LU_001" in res.stderr
    assert f"dnia options {sample} --generator SPEC" in res.stderr


def test_openai_generators_get_the_schema_as_response_format(sample, tiny_lm, monkeypatch):
    from dnia.eval.scorers.hf.scorer import HfScorer
    from tests.eval.scorers.openai_server import FakeOpenAI

    monkeypatch.setenv("OPENAI_API_KEY", SECRET)
    model, tokenizer = tiny_lm
    with FakeOpenAI(HfScorer(model, tokenizer, name="tiny"), api_key=SECRET) as srv:
        res, report = options(
            sample, "openai:tiny", "--base-url", srv.base_url, "--shape", "no-cue",
            "--pin-fallback", "--retries", "0", *SHORT,
        )  # fmt: skip
        seen = [s for s in srv.state.seen if s.path.endswith("/chat/completions")]
    assert len(seen) == 10 and all(s.authorized for s in seen)
    for s in seen:
        fmt = s.body["response_format"]
        assert fmt["type"] == "json_schema"
        assert fmt["json_schema"]["schema"]["properties"]["Answer"]["properties"]["E"] == {
            "type": "string",
            "enum": [FALLBACK_OPTION],
        }
        assert s.body["temperature"] == 0 and s.body["seed"] == 0
    for c in report["clips"]:
        parse_answer(c["attempts"][0]["output"])  # decoded to the schema server-side
    assert res.exit_code in (0, 1)
    written = [res.output, res.stderr, json.dumps(report)]
    table = sample / "derived" / "options.parquet"
    written.append(table.read_bytes().decode("latin-1"))
    assert not any(SECRET in w for w in written)


def test_bad_options_are_one_line_usage_errors(sample, tiny) -> None:
    for args, needle in (
        (["--retries", "-1"], "--retries"),
        (["--retry-temperature", "0"], "--retry-temperature"),
        (["--shape", "loud"], "--shape"),
        (["--reasoning-max-chars", "0"], "--reasoning-max-chars"),
    ):
        res = dnia("options", sample, "--generator", tiny, *args)
        assert res.exit_code == 2 and needle in res.output
    with pytest.raises(DniaError, match="retries must be 0 or more"):
        generate_options(sample, tiny, retries=-1)
    assert not (sample / "derived" / "options.parquet").exists()


# -- SmolLM2-135M-Instruct on every clip of the sample -----------------------------------------


@pytest.fixture(scope="module")
def smollm2_run(smollm2_folder: Path, tmp_path_factory: pytest.TempPathFactory):
    """``dnia options`` with hf:smollm2 over the sample's ten clips (the cue prompt, one retry).

    About 4-5 minutes on a 2-core CPU, once for the module's five tests: it is the one
    test of the real pretrained generator writing schema-constrained JSON end to end
    through the CLI (17 answers of up to 2 x 420 tokens each); the tiny random models of
    the other tests cannot show that a real model's answers parse and pass the checks."""
    import os
    import subprocess
    import sys

    base = tmp_path_factory.mktemp("smollm2-options")
    root = writable_copy(sample_root(), base / "sample")
    cache = base / "cache"
    cache.mkdir()
    (cache / "models").symlink_to(smollm2_folder.parent, target_is_directory=True)
    env = {**os.environ, "DNIA_CACHE_DIR": str(cache)}
    report = base / "report.json"
    cmd = [sys.executable, "-m", "dnia.cli", "options", str(root), "--generator", "hf:smollm2"]
    cmd += ["--reasoning-max-chars", "300", "--option-max-chars", "120", "--retries", "1"]
    cmd += ["--json", str(report), "--no-progress"]
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=1500)
    assert "Traceback" not in proc.stderr, proc.stderr
    return root, proc, json.loads(report.read_text(encoding="utf-8"))


def test_smollm2_answers_every_sample_clip_in_well_formed_json(smollm2_run) -> None:
    _, _, report = smollm2_run
    assert len(report["clips"]) == 10
    for c in report["clips"]:
        assert 1 <= len(c["attempts"]) <= 2
        for a in c["attempts"]:
            answer = parse_answer(a["output"])  # raises for anything but the schema's JSON
            assert len(answer.reasoning) <= 300
            assert all(len(o) <= 120 for o in answer.choices)


def test_smollm2_failures_are_reported_and_the_passes_written(smollm2_run) -> None:
    root, proc, report = smollm2_run
    failed = report["failed"]
    assert proc.returncode == (1 if failed else 0), proc.stderr
    rows = read_options(root / "derived" / "options.parquet")
    assert sorted(rows) == sorted(c["clip_id"] for c in report["clips"] if c["ok"])
    for c in report["clips"]:
        if c["ok"]:
            assert rows[c["clip_id"]]["choices"][-1] == FALLBACK_OPTION
            assert rows[c["clip_id"]]["attempts"] == len(c["attempts"])
        else:
            assert len(c["attempts"]) == 2 and c["clip_id"] in proc.stderr
    print(
        f"SmolLM2 options: {len(rows)} of 10 clips passed the checks "
        f"({report['first_time']} first time); failed: {failed}"
    )
