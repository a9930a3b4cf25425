"""``dnia decide`` and ``dnia.Decider``: the whole method on one recording.

Real inputs: a real clip of the early release (skipped where ../shared/dnia is
absent), the sample's VU_002 (synthesised with a known pitch and loudness
change on its third phrase, 7.02-9.18 s: dnia/sample/ground_truth.csv), the
offline tiny.en Whisper and SmolLM2-135M-Instruct.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

import dnia
from dnia.audio.decode import load_mono
from dnia.cues.pipeline import precompute
from dnia.decision import DECISION_KEYS, STAGES, Decider
from dnia.errors import DniaError
from dnia.ingest.recordings import fill_annotation, ingest_recordings
from dnia.paths import sample_root
from dnia.store import read_table
from tests.synth import SHARED_DNIA

CHOICES = [
    "Go out of the cafeteria, turn right, follow the hallway and turn left at the glass doors",
    "Go out of the cafeteria, turn right, and ask other people for further instruction",
    "Go out of the cafeteria, turn left, follow the hallway and turn left at the glass doors",
    "Go out of the cafeteria, turn right, follow the hallway, at the glass doors ask again",
    "Ask another person near you for direction",
]
REAL_CLIP = SHARED_DNIA / "early" / "audio" / "LU_001.wav"
SAMPLE_CLIP = sample_root() / "audio" / "VU_002.wav"


@pytest.fixture(scope="module")
def decider() -> Decider:
    d = Decider("hf:smollm2")
    yield d
    d.close()


@pytest.fixture(scope="module")
def sample_decision(decider: Decider):
    clip = load_mono(SAMPLE_CLIP)
    return decider(clip.samples, clip.sample_rate, choices=CHOICES)


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "dnia.cli", "decide", *args],
        capture_output=True,
        text=True,
        timeout=600,
    )


def _check_types(d: dict) -> None:
    assert list(d) == list(DECISION_KEYS)
    assert isinstance(d["transcript"], str) and d["transcript"].strip()
    assert isinstance(d["cues"], str) and d["cues"].startswith("Large loudness")
    assert d["reasoning"] is None or isinstance(d["reasoning"], str)
    assert isinstance(d["choices"], list) and len(d["choices"]) == 5
    assert all(isinstance(c, str) and not c[:3].startswith(("A: ", "A)")) for c in d["choices"])
    assert d["pick"] in "ABCDE" and len(d["pick"]) == 1
    dist = d["distribution"]
    assert len(dist) == 5 and all(isinstance(p, float) and p > 0 for p in dist)
    assert math.isclose(sum(dist), 1.0, abs_tol=1e-9)
    assert d["pick"] == "ABCDE"[dist.index(max(dist))]
    t = d["timings_s"]
    assert set(t) == {*STAGES, "total"}
    assert all(isinstance(t[k], float) and t[k] >= 0 for k in t if k != "generate")


@pytest.mark.slow
@pytest.mark.skipif(not REAL_CLIP.is_file(), reason=f"no real clip at {REAL_CLIP}")
def test_decide_json_on_a_real_clip() -> None:
    choices = "|".join(CHOICES)
    done = _run(str(REAL_CLIP), "--choices", choices, "--json")
    assert done.returncode == 0, done.stderr
    d = json.loads(done.stdout)
    _check_types(d)
    assert d["timings_s"]["generate"] is None and d["reasoning"] is None
    assert d["choices"] == CHOICES
    assert "Duration:" in d["cues"]
    assert d["timings_s"]["total"] >= sum(
        d["timings_s"][k] for k in ("transcribe", "align", "cues", "score")
    )


def test_the_cue_block_is_what_precompute_cues_computes_from_the_same_transcript(
    sample_decision, tmp_path: Path
) -> None:
    """A root whose annotation holds decide's transcript gets decide's cue block."""
    folder = tmp_path / "recordings"
    folder.mkdir()
    shutil.copyfile(SAMPLE_CLIP, folder / "instruction.wav")
    root = tmp_path / "root"
    ingest_recordings(folder, root)
    fill_annotation(root, {"instruction": {"transcription": sample_decision.transcript}})
    report = precompute(root, aligner="whisper-words")
    assert [o.status for o in report.outcomes] == ["computed"]
    cues = read_table(root / "derived" / "cues.parquet")[0].to_pylist()
    assert [c["cue_text"] for c in cues] == [sample_decision.cues]


def test_the_known_cues_of_a_synthetic_clip(sample_decision) -> None:
    """VU_002's third phrase (7.02-9.18 s) was spoken higher and quieter."""
    lines = sample_decision.cues.splitlines()
    pitch = next(line for line in lines if line.startswith("Large pitch change"))
    loud = next(line for line in lines if line.startswith("Large loudness"))
    assert "No Change" not in pitch and "No Change" not in loud
    t_pitch = float(pitch.split("= ")[1].split()[0])
    t_loud = float(loud.split("= ")[1].split()[0])
    # Algorithm 1 names the second before the change: the change lies in [t, t + 2].
    assert 6.0 <= t_pitch <= 9.2 and 6.0 <= t_loud <= 9.2
    assert sum(line.startswith("Duration:") for line in lines) >= 4
    d = sample_decision.as_dict()
    _check_types(d)
    assert "cafeteria" in d["transcript"].lower()


def test_the_python_call_keeps_its_models_loaded(decider: Decider) -> None:
    clip = load_mono(SAMPLE_CLIP)
    aligner, scorer = decider.aligner, decider.scorer
    again = dnia.decide(clip.samples, clip.sample_rate, choices=CHOICES, decider=decider)
    assert decider.aligner is aligner and decider.scorer is scorer
    assert math.isclose(sum(again.distribution), 1.0, abs_tol=1e-9)


@pytest.mark.slow
def test_permute_averages_the_rotations_of_the_options() -> None:
    """always-A answers the letter A in every order: cyclic spreads it over options A-D,
    all over A-E; the CLI prints the same as the Python call."""
    from dnia.eval.scorers.baseline import FLOOR

    clip = load_mono(SAMPLE_CLIP)
    plain = Decider("baseline:always-A")(clip.samples, clip.sample_rate, choices=CHOICES)
    assert plain.distribution == pytest.approx([1 - 4 * FLOOR] + [FLOOR] * 4, abs=1e-12)
    cyc = Decider("baseline:always-A", permute="cyclic")
    d = cyc(clip.samples, clip.sample_rate, choices=CHOICES)
    assert d.distribution == pytest.approx([(1 - FLOOR) / 4] * 4 + [FLOOR], abs=1e-12)
    assert d.pick == "A" and d.choices == tuple(CHOICES)
    every = Decider("baseline:always-E", permute="all")(
        clip.samples, clip.sample_rate, choices=CHOICES
    )
    assert every.distribution == pytest.approx([0.2] * 5, abs=1e-12)
    done = _run(str(SAMPLE_CLIP), "--model", "baseline:always-A", "--permute", "cyclic",
                "--choices", "|".join(CHOICES), "--json")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["distribution"] == pytest.approx(list(d.distribution))
    with pytest.raises(DniaError, match="permute 'sorted'"):
        Decider("baseline:always-A", permute="sorted")


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (
            ["--choices", "Go left|Go right|Go back|Ask another person near you for direction"],
            "expected 5 texts",
        ),
        (["--choices", "Go left|Go right|Go back|Go up|Turn around"], "option E is"),
        (
            ["--choices", "Go left||Go back|Go up|Ask another person near you for direction"],
            "option B is empty",
        ),
        ([], "needs --choices"),
    ],
)
def test_bad_choices_are_a_usage_error_before_any_model_loads(args, needle) -> None:
    done = _run(str(SAMPLE_CLIP), *args)
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and needle in lines[0], done.stderr
    assert "Traceback" not in done.stderr


def test_unreadable_audio_is_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "notes.wav"
    bad.write_text("not audio")
    done = _run(str(bad), "--choices", "|".join(CHOICES))
    assert done.returncode == 2 and str(bad) in done.stderr and "Traceback" not in done.stderr


def test_a_generator_writes_the_reasoning_and_choices(tmp_path: Path) -> None:
    """A random tiny GPT-2 as generator and scorer: E comes out pinned to the fallback."""
    pytest.importorskip("lmformatenforcer", reason="constrained decoding needs 'dnia[eval]'")
    from click.testing import CliRunner

    from dnia.cli import main
    from tests.eval.tiny_models import build_long_tiny

    tiny = f"hf:{build_long_tiny(tmp_path / 'tiny')}"
    res = CliRunner().invoke(
        main, ["decide", str(SAMPLE_CLIP), "--model", tiny, "--generator", tiny, "--json"]
    )
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    _check_types(out)
    assert isinstance(out["reasoning"], str)
    assert out["choices"][-1] == "Ask another person near you for direction"
    assert len(set(out["choices"])) == 5 and all(c.strip() for c in out["choices"])
    assert isinstance(out["timings_s"]["generate"], float) and out["timings_s"]["generate"] > 0


@pytest.mark.slow
@pytest.mark.skipif(not REAL_CLIP.is_file(), reason=f"{REAL_CLIP} is absent")
def test_pitch_tracker_changes_only_the_pitch_cue_of_a_real_clip() -> None:
    # VU_003's largest per-second change: about 56 Hz with Praat (no cue at 300 Hz),
    # over 700 Hz with piptrack's strongest bin (scripts/pitch_trackers.py --per-clip).
    clip = REAL_CLIP.with_name("VU_003.wav")
    blocks = {}
    for tracker in ("praat", "piptrack"):
        args = ["--choices", "|".join(CHOICES), "--model", "baseline:always-A", "--json"]
        done = _run(str(clip), *args, "--pitch-tracker", tracker)
        assert done.returncode == 0, done.stderr
        blocks[tracker] = json.loads(done.stdout)["cues"].splitlines()
    assert blocks["praat"][1] == "Large pitch change: No Change"
    assert blocks["piptrack"][1].startswith("Large pitch change: at time = ")
    assert blocks["praat"][0] == blocks["piptrack"][0]  # the loudness line
    bad = _run(str(clip), "--choices", "|".join(CHOICES), "--pitch-tracker", "crepe")
    assert bad.returncode == 2 and "praat" in bad.stderr


def test_load_keeps_the_shared_prompt_so_a_new_clip_computes_only_its_own_tokens(
    tmp_path: Path,
) -> None:
    """``Decider(lazy=False)`` loads every model at construction and keeps the tokens every
    decision's prompt starts with: a decision on a clip never seen computes only the rest, and
    its distribution equals scoring that prompt alone from scratch (within float32 rounding)."""
    from tests.eval.tiny_models import build_long_tiny

    spec = f"hf:{build_long_tiny(tmp_path / 'tiny')}"
    lazy = Decider(spec)
    assert lazy._scorer is None and lazy._aligner is None and lazy.shared_prompt_tokens == 0
    d = Decider(spec, lazy=False)
    assert d._scorer is not None and d._aligner is not None and d.shared_prompt_tokens > 50
    seen: list[int] = []
    d.scorer.model.register_forward_pre_hook(
        lambda _m, args, kw: seen.append(
            int(kw.get("input_ids", args[0] if args else None).numel())
        ),
        with_kwargs=True,
    )
    clip = load_mono(SAMPLE_CLIP)
    got = d(clip.samples, clip.sample_rate, choices=CHOICES)
    (item,) = d.scoring_prompts(got.transcript, got.cues, got.reasoning, got.choices)
    total = len(d.scorer.encode(item.prompt))
    assert sum(seen) == total - d.shared_prompt_tokens
    d.scorer.forget_prefixes()
    alone = d(clip.samples, clip.sample_rate, choices=CHOICES)
    assert got.distribution == pytest.approx(alone.distribution, abs=1e-5)
    assert got.pick == alone.pick
    d.close()
