"""``hf-audio:`` with a real (tiny, random) Qwen2-Audio model: finite scores, batches equal to
one item at a time, the audio heard (resampled, within the window), runs that resume."""

from __future__ import annotations

import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dnia.errors import DniaError
from dnia.eval.metrics import rho
from dnia.eval.results import read_rows, results_files
from dnia.eval.run.audio_inputs import clip_audio
from dnia.eval.run.runner import run_eval
from dnia.eval.scorers import load_scorer
from dnia.fsutil import sha256_file
from dnia.paths import sample_root
from dnia.prompting.item import AUDIO_SLOT, PromptItem
from dnia.prompting.modes import parse_modes
from dnia.prompting.prompts import PREFIX, build_prompts
from dnia.root import open_root
from tests.eval.kill import kill_when_written
from tests.synth import REPO

MODES = "transcript,audio,audio+transcript,audio+cues-noreason"


@pytest.fixture(scope="module")
def sample_items() -> list[PromptItem]:
    root = open_root(sample_root())
    records = root.records()
    modes = parse_modes("transcript,audio,audio+transcript")
    return build_prompts(records, modes, audio=clip_audio(root, records, modes))


@pytest.fixture(scope="module")
def scorer(tiny_audio_folder: Path):
    s = load_scorer(f"hf-audio:{tiny_audio_folder}", batch_size=8, threads=1)
    yield s
    s.close()


def test_opens_with_its_processor_and_letters(scorer, tiny_audio_folder: Path) -> None:
    ident = scorer.identity()
    assert ident["backend"] == "hf-audio" and ident["model"] == str(tiny_audio_folder)
    assert ident["sampling_rate"] == 16000 and ident["window_s"] == 30.0
    assert ident["audio_placeholder"] == "<|audio_bos|><|AUDIO|><|audio_eos|>"
    tok = scorer.tokenizer
    assert [tok.decode([i]) for i in ident["letter_token_ids"]] == [" A", " B", " C", " D", " E"]
    assert scorer.hears_audio and not scorer.loaded  # the weights wait for the first prompt


def test_scores_are_finite_and_batches_equal_one_at_a_time(
    scorer, tiny_audio_folder: Path, sample_items
) -> None:
    batched = scorer.score(sample_items)
    assert len(batched) == 30
    for lp in batched:
        assert len(lp) == 5 and all(math.isfinite(x) and x < 0 for x in lp)
        assert sum(rho(lp)) == pytest.approx(1.0, abs=1e-12)
    single = load_scorer(f"hf-audio:{tiny_audio_folder}", batch_size=1)
    one_by_one = [single.score([item])[0] for item in sample_items]
    worst = max(abs(a - b) for x, y in zip(batched, one_by_one) for a, b in zip(x, y))
    assert worst <= 1e-5


def test_the_model_hears_the_audio(scorer, sample_items, tmp_path: Path) -> None:
    by = {(i.mode, i.clip_id): i for i in sample_items}
    item = by[("audio", "LU_001")]
    # Same text, another clip's audio: other log-probabilities.
    other = PromptItem(
        **{**item.__dict__, "audio": by[("audio", "VU_001")].audio, "audio_sha256": ""}
    )
    quiet = tmp_path / "quiet.wav"
    x, sr = sf.read(item.audio, dtype="float32")
    sf.write(quiet, 0.1 * x, sr, subtype="FLOAT")
    softer = PromptItem(**{**item.__dict__, "audio": str(quiet), "audio_sha256": ""})
    a, b, c = scorer.score([item, other, softer])
    assert max(abs(p - q) for p, q in zip(a, b)) > 1e-4
    assert max(abs(p - q) for p, q in zip(a, c)) > 1e-4
    # The text mode's item is the text alone: no audio features.
    text = by[("transcript", "LU_001")]
    enc = scorer.encode(text)
    assert "input_features" not in enc and AUDIO_SLOT not in scorer.text_of(by[("audio", "LU_001")])
    heard = scorer.encode(item)
    n_audio = int((heard["input_ids"] == scorer.tokenizer.convert_tokens_to_ids("<|AUDIO|>")).sum())
    seconds = sf.info(item.audio).duration
    assert n_audio == pytest.approx(seconds * 25, abs=2)  # 25 audio tokens per second


def test_audio_at_another_rate_is_resampled_to_the_processor_rate(scorer, tmp_path: Path) -> None:
    from faster_whisper.audio import decode_audio

    t = np.arange(int(44100 * 1.5)) / 44100
    x = (0.3 * np.sin(2 * np.pi * 220 * t) * np.hanning(t.size)).astype(np.float32)
    high = tmp_path / "high.wav"
    sf.write(high, x, 44100, subtype="FLOAT")
    low = tmp_path / "low.wav"
    # dnia's one resampler is faster-whisper's decode_audio (dnia.audio.resample)
    sf.write(low, decode_audio(str(high), sampling_rate=16000), 16000, subtype="FLOAT")
    prompt = PREFIX + f" {AUDIO_SLOT}\n\nQuestion: where should you go next?\nAnswer:"
    a, b = scorer.score(
        [
            PromptItem("X", "audio", prompt, audio=str(high)),
            PromptItem("X", "audio", prompt, audio=str(low)),
        ]
    )
    assert a == pytest.approx(b, abs=1e-6)


def test_a_clip_longer_than_the_window_is_an_error_naming_it(scorer, tmp_path: Path) -> None:
    prompt = PREFIX + f" {AUDIO_SLOT}\nAnswer:"
    ok = tmp_path / "ok.wav"
    sf.write(ok, np.zeros(16000 * 29, np.float32) + 0.01, 16000, subtype="FLOAT")
    assert len(scorer.score([PromptItem("FITS", "audio", prompt, audio=str(ok))])) == 1
    long = tmp_path / "long.wav"
    sf.write(long, np.zeros(16000 * 31, np.float32) + 0.01, 16000, subtype="FLOAT")
    with pytest.raises(DniaError) as err:
        scorer.score([PromptItem("LONG_1", "audio", prompt, audio=str(long))])
    assert "clip LONG_1" in str(err.value) and "31.00 s" in str(err.value)
    assert "window of 30 s" in str(err.value) and "never cut short" in str(err.value)


def test_a_file_changed_after_the_run_hashed_it_is_an_error(scorer, tmp_path: Path) -> None:
    wav = tmp_path / "c.wav"
    sf.write(wav, np.full(16000, 0.01, np.float32), 16000, subtype="FLOAT")
    item = PromptItem(
        "C_1", "audio", PREFIX + f" {AUDIO_SLOT}\nAnswer:", audio=str(wav), audio_sha256="0" * 64
    )
    with pytest.raises(DniaError, match="the file changed while the run was scoring clip C_1"):
        scorer.score([item])


def test_a_text_model_is_not_an_audio_model(tiny_lm_folder: Path) -> None:
    with pytest.raises(DniaError, match=f"hf-audio:{tiny_lm_folder}: not an audio model") as err:
        load_scorer(f"hf-audio:{tiny_lm_folder}")
    assert f"hf:{tiny_lm_folder}" in str(err.value)
    with pytest.raises(DniaError, match="hf-audio:/no/such/model"):
        load_scorer("hf-audio:/no/such/model")


def sample_copy(tmp_path: Path) -> Path:
    root = tmp_path / "root"
    shutil.copytree(sample_root(), root)
    return root


def test_a_run_scores_text_and_audio_modes_side_by_side(
    tiny_audio_folder: Path, tmp_path: Path
) -> None:
    root = sample_copy(tmp_path)
    out = tmp_path / "o"
    spec = f"hf-audio:{tiny_audio_folder}"
    outcome = run_eval(root, spec, MODES, out=out, scorer_options={"threads": 1})
    assert [m.scored for m in outcome.modes] == [10, 10, 10, 10]
    (path,) = results_files(out)
    rows = read_rows(path)
    for r in rows:
        assert sum(r["rho"]) == pytest.approx(1.0) and all(math.isfinite(x) for x in r["logprobs"])
        wav = root / "audio" / f"{r['clip_id']}.wav"
        assert r.get("audio_sha256") == (sha256_file(wav) if r["mode"] != "transcript" else None)
    again = run_eval(root, spec, MODES, out=out)
    assert again.scored == 0


@pytest.mark.slow
def test_a_killed_audio_run_resumes(tiny_audio_folder: Path, tmp_path: Path) -> None:
    root = sample_copy(tmp_path)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "DNIA_CACHE_DIR": str(tmp_path / "cache")}
    modes = "audio,audio+transcript,audio+cues-noreason,audio+cues-noreason[pitch],audio+cues-noreason[duration],transcript"
    cmd = [
        sys.executable, "-m", "dnia.cli", "eval", str(root), "--model", f"hf-audio:{tiny_audio_folder}",
        "--modes", modes, "--no-report", "--no-progress", "--batch-size", "1",
    ]  # fmt: skip
    subprocess.run([*cmd, "--out", str(tmp_path / "whole")], env=env, check=True, cwd=REPO)
    expected = {
        (r["mode"], r["clip_id"]): r
        for p in results_files(tmp_path / "whole")
        for r in read_rows(p)
    }
    out = tmp_path / "killed"
    proc = subprocess.Popen([*cmd, "--out", str(out)], env=env, cwd=REPO)
    path = kill_when_written(proc, out, 10)
    proc.wait()
    assert path is not None, "the run finished before it could be killed"
    partial = len(read_rows(path))
    assert 10 <= partial < 60
    subprocess.run([*cmd, "--out", str(out)], env=env, check=True, cwd=REPO)
    got = [r for p in results_files(out) for r in read_rows(p)]
    assert len(got) == 60 and {(r["mode"], r["clip_id"]) for r in got} == set(expected)
    for r in got:
        e = expected[(r["mode"], r["clip_id"])]
        assert (
            r["audio_sha256"] == e["audio_sha256"]
            if "audio_sha256" in e
            else "audio_sha256" not in r
        )
        assert r["logprobs"] == pytest.approx(e["logprobs"], abs=1e-5)


def test_the_readme_walk_through_puts_audio_rows_beside_text_rows(
    tiny_lm_folder: Path, tiny_audio_folder: Path, tmp_path: Path
) -> None:
    """The README's side-by-side run through the CLI (a tiny text model for SmolLM2)."""
    from click.testing import CliRunner

    from dnia.cli import main

    out = tmp_path / "side"
    runner = CliRunner()
    text = runner.invoke(
        main,
        ["eval", str(sample_root()), "--model", f"hf:{tiny_lm_folder}", "--modes",
         "transcript,cues-noreason", "--out", str(out), "--no-report", "--threads", "1"],
    )  # fmt: skip
    assert text.exit_code == 0, text.output
    heard = runner.invoke(
        main,
        ["eval", str(sample_root()), "--model", f"hf-audio:{tiny_audio_folder}", "--modes",
         "transcript,cues-noreason,audio,audio+transcript,audio+cues-noreason", "--out", str(out),
         "--threads", "1"],
    )  # fmt: skip
    assert heard.exit_code == 0, heard.output
    for mode in ("audio", "audio+transcript", "audio+cues-noreason"):
        assert any(line.split()[:2] == [mode, "10"] for line in heard.output.splitlines())
    md = (out / "report" / "report.md").read_text()
    llm = md[md.index("## Winning rate on different LLMs") :].split("\n## ")[0]
    name = f"hf-audio:{tiny_audio_folder.name}"
    for label in ("Transcription Only", "Audio Only", "Audio + Transcription"):
        assert f"| {name} ({label}) |" in llm
    assert f"| hf:{tiny_lm_folder.name} (Transcription Only) |" in llm
    assert "| `cues-noreason` vs `audio+cues-noreason` | 10 |" in md
    assert "| Audio only (the clip in place of the transcript) |" in md


def test_letters_that_are_not_single_tokens_are_refused_up_front(tiny_audio_folder: Path) -> None:
    from transformers import Qwen2AudioProcessor, WhisperFeatureExtractor

    from dnia.eval.scorers.hf.audio import HfAudioScorer
    from tests.eval.conftest import train_tokenizer

    bytes_only = train_tokenizer(vocab_size=257)  # nothing merged: " A" is two tokens
    bytes_only.add_special_tokens(
        {"additional_special_tokens": ["<|AUDIO|>", "<|audio_bos|>", "<|audio_eos|>"]}
    )
    processor = Qwen2AudioProcessor(
        feature_extractor=WhisperFeatureExtractor(feature_size=128), tokenizer=bytes_only
    )
    with pytest.raises(DniaError) as err:
        HfAudioScorer(None, processor, name="bytes", dtype="float32", loader=lambda: None)
    message = str(err.value)
    assert message.startswith("hf-audio:bytes: the letter ' A' is 2 tokens")
    assert "expected a single token" in message


def test_audio_reasoning_modes_take_a_text_generator(
    tiny_audio_folder: Path, tiny_lm_folder: Path, tmp_path: Path
) -> None:
    """audio+reasoning needs a writer of reasonings; the audio scorer is not one."""
    with pytest.raises(DniaError) as err:
        run_eval(
            sample_root(), f"hf-audio:{tiny_audio_folder}", "audio+reasoning", out=tmp_path / "o"
        )
    assert "mode(s) audio+reasoning need a generator" in str(err.value)
    assert "give --generator hf:PATH_OR_NAME or openai:MODEL" in str(err.value)
    outcome = run_eval(
        sample_root(),
        f"hf-audio:{tiny_audio_folder}",
        "reasoning,audio+reasoning",
        out=tmp_path / "o",
        generator=f"hf:{tiny_lm_folder}",
        limit_total=2,
        max_new_tokens=8,
        cache_dir=tmp_path / "cache",
    )
    assert [m.scored for m in outcome.modes] == [2, 2]
    rows = [r for p in results_files(tmp_path / "o") for r in read_rows(p)]
    by = {(r["mode"], r["clip_id"]): r for r in rows}
    for clip in ("LU_001", "LU_002"):
        # The same reasoning in both modes: the audio is the one difference.
        assert by[("reasoning", clip)]["reasoning"] == by[("audio+reasoning", clip)]["reasoning"]
        assert "audio_sha256" in by[("audio+reasoning", clip)]
