"""Audio modes: their names, their prompts (the text mode's, with the audio slot), and the
usage errors (a text scorer asked for one, a clip without audio, a text-only export)."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia.cli import main
from dnia.errors import DniaError
from dnia.eval.run.runner import run_eval
from dnia.paths import sample_root
from dnia.prompting.item import AUDIO_SLOT, ClipAudio
from dnia.prompting.modes import Mode, ModeError, parse_mode, parse_modes
from dnia.prompting.prompts import PREFIX, build_prompt
from dnia.root import open_root

NAMES = {
    "audio": ("alone", False, ()),
    "audio+transcript": ("beside", False, ()),
    "audio+reasoning": ("beside", True, ()),
    "audio+cues": ("beside", True, ("pitch", "loudness", "duration")),
    "audio+cues-noreason[duration]": ("beside", False, ("duration",)),
    "audio+attack=rule": ("alone", False, ()),
}


@pytest.mark.parametrize("name", list(NAMES))
def test_audio_mode_names_parse_and_round_trip(name: str) -> None:
    mode = parse_mode(name)
    audio, reasoning, cues = NAMES[name]
    assert (mode.audio, mode.reasoning, mode.cues, mode.has_audio) == (audio, reasoning, cues, True)
    assert mode.name == name and parse_mode(mode.name) == mode
    assert not mode.without_audio().has_audio


def test_audio_modes_keep_their_audio_through_the_variants() -> None:
    mode = parse_mode("audio+cues")
    assert mode.with_attack("rule").name == "audio+cues+attack=rule"
    assert mode.with_attack("rule").clean() == mode
    assert mode.with_cues(["pitch"]).name == "audio+cues[pitch]"
    assert mode.with_wording("directional").name == "audio+cues+wording=directional"
    assert mode.without_audio().name == "cues" and parse_mode("cues").with_audio() == mode
    assert parse_mode("audio").without_audio().name == "transcript"
    assert parse_modes("audio+cues[pitch,duration],audio") == [
        parse_mode("audio+cues[pitch,duration]"),
        parse_mode("audio"),
    ]


@pytest.mark.parametrize(
    "bad, says",
    [
        ("audio[pitch]", "holds no cue block"),
        ("audio+wording=directional", "holds no cue block"),
        ("transcript+audio", "audio+ before"),
        ("audio+audio", "unknown mode"),
        ("audio+", "unknown mode"),
    ],
)
def test_bad_audio_mode_names_are_refused(bad: str, says: str) -> None:
    with pytest.raises(ModeError, match=r".*") as err:
        parse_mode(bad)
    assert says in str(err.value)


def test_the_audio_mode_holds_no_reasoning() -> None:
    with pytest.raises(ModeError, match="audio\\+reasoning"):
        Mode(True, audio="alone")


RECORD = {
    "clip_id": "LU_001",
    "transcription": "Go to the   library, um, then turn left",
    "choices": ["a", "b", "c", "d", "e"],
    "uncertainty": "LU",
}
CLIP = ClipAudio("/data/LU_001.wav", "ab" * 32)


@pytest.mark.parametrize("text", ["transcript", "reasoning", "cues-noreason"])
def test_an_audio_mode_is_its_text_mode_with_the_audio_slot(text: str) -> None:
    kw = {"cue_text": "Pitch: nothing notable"} if "cues" in text else {}
    if "reasoning" in text:
        kw["reasoning"] = "The speaker hesitates."
    plain = build_prompt(RECORD, text, **kw)
    heard = build_prompt(RECORD, "audio+" + text, audio=CLIP, **kw)
    # The audio goes right after "Human Response:" and before the transcription.
    assert heard.prompt == plain.prompt.replace(PREFIX + " ", PREFIX + f" {AUDIO_SLOT} ", 1)
    assert (heard.audio, heard.audio_sha256, heard.mode) == (
        CLIP.path,
        CLIP.sha256,
        "audio+" + text,
    )
    assert (plain.audio, plain.audio_sha256) == ("", "")
    before, after = heard.around_audio()
    assert before == PREFIX + " " and after.startswith(" Go to the library, um, then turn left\n")


def test_the_audio_mode_replaces_the_transcription() -> None:
    item = build_prompt(RECORD, "audio", audio=CLIP)
    assert "library" not in item.prompt.split("Your goal is to find")[0]
    assert item.prompt.startswith(PREFIX + f" {AUDIO_SLOT}\n")
    # The goal sentence and the choices stay: only the transcription slot changed.
    plain = build_prompt(RECORD, "transcript").prompt
    assert item.prompt.split("Your goal is to find")[1] == plain.split("Your goal is to find")[1]
    assert item.prompt.endswith("E: e\nAnswer:")


def test_an_audio_mode_needs_the_clip_audio_and_a_free_slot() -> None:
    with pytest.raises(DniaError, match="clip LU_001: mode audio attaches the clip's audio"):
        build_prompt(RECORD, "audio")
    odd = {**RECORD, "transcription": f"go left {AUDIO_SLOT} then right"}
    with pytest.raises(DniaError, match="clip LU_001: its text holds"):
        build_prompt(odd, "audio+transcript", audio=CLIP)
    with pytest.raises(ValueError, match="expected an audio file"):
        build_prompt(RECORD, "transcript").around_audio()


def sample_copy(tmp_path: Path) -> Path:
    root = tmp_path / "root"
    shutil.copytree(sample_root(), root)
    return root


def test_a_text_scorer_is_refused_audio_modes(tmp_path: Path) -> None:
    with pytest.raises(DniaError) as err:
        run_eval(sample_root(), "baseline:keyword", "transcript,audio", out=tmp_path / "o")
    message = str(err.value)
    assert "mode(s) audio attach the clip's audio" in message
    assert "baseline:keyword reads text only" in message
    assert "hf-audio:PATH_OR_NAME" in message and "openai-audio:MODEL" in message
    assert not (tmp_path / "o").exists()


def test_the_cli_refuses_a_text_scorer_for_audio_modes_in_one_line(tmp_path: Path) -> None:
    out = tmp_path / "o"
    r = CliRunner().invoke(
        main,
        [
            "eval",
            str(sample_root()),
            "-m",
            "baseline:prior",
            "--modes",
            "audio+cues",
            "-o",
            str(out),
        ],
    )
    assert r.exit_code == 2
    lines = [line for line in r.output.splitlines() if line.strip()]
    assert len(lines) == 1 and "audio+cues" in lines[0] and "reads text only" in lines[0]
    assert not (out / "results").exists()


def test_an_audio_mode_on_a_clip_without_audio_names_the_clip(tmp_path: Path) -> None:
    root = sample_copy(tmp_path)
    (root / "audio" / "VU_002.wav").unlink()
    scorer = AudioHearing()
    with pytest.raises(DniaError) as err:
        run_eval(root, scorer, "audio", out=tmp_path / "o")
    assert "VU_002" in str(err.value) and "VU_002.wav" in str(err.value)
    assert not scorer.seen
    # A text mode on the same root needs no audio.
    run_eval(root, scorer, "transcript", out=tmp_path / "o2")
    assert len(scorer.seen) == 10


class AudioHearing:
    """A scorer that hears audio and scores nothing but what it was given (the clip's
    mean absolute sample, read from the file, spread over the letters)."""

    hears_audio = True
    spec = "test:hearing"

    def __init__(self) -> None:
        self.seen: list = []

    def identity(self) -> dict:
        return {"backend": "test", "model": "hearing"}

    def score(self, items):
        import numpy as np
        import soundfile as sf

        out = []
        for item in items:
            self.seen.append(item)
            level = float(np.abs(sf.read(item.audio)[0]).mean()) if item.audio else 0.0
            out.append([-1.0 - level * k for k in range(5)])
        return out


def test_audio_rows_record_the_audio_and_a_changed_file_is_scored_again(tmp_path: Path) -> None:
    import numpy as np
    import soundfile as sf

    from dnia.eval.results import read_rows, results_files
    from dnia.fsutil import sha256_file

    root = sample_copy(tmp_path)
    out = tmp_path / "o"
    first = run_eval(root, AudioHearing(), "transcript,audio,audio+transcript", out=out)
    assert [m.scored for m in first.modes] == [10, 10, 10]
    (path,) = results_files(out)
    rows = read_rows(path)
    by = {(r["mode"], r["clip_id"]): r for r in rows}
    wav = root / "audio" / "LU_003.wav"
    assert by[("audio", "LU_003")]["audio_sha256"] == sha256_file(wav)
    assert "audio_sha256" not in by[("transcript", "LU_003")]
    again = run_eval(root, AudioHearing(), "transcript,audio,audio+transcript", out=out)
    assert again.scored == 0 and [m.cached for m in again.modes] == [10, 10, 10]
    # The same words, other audio: the audio modes of that clip are scored again, alone.
    x, sr = sf.read(wav)
    sf.write(wav, (0.5 * x).astype(np.float32), sr, subtype="FLOAT")
    scorer = AudioHearing()
    third = run_eval(root, scorer, "transcript,audio,audio+transcript", out=out)
    assert [m.scored for m in third.modes] == [0, 1, 1]
    assert {(i.mode, i.clip_id) for i in scorer.seen} == {
        ("audio", "LU_003"),
        ("audio+transcript", "LU_003"),
    }
    assert [m.stale for m in third.modes] == [0, 1, 1]


def test_the_prompts_config_and_lm_eval_export_refuse_audio_modes(tmp_path: Path) -> None:
    from dnia.loader import load_dataset

    with pytest.raises(DniaError, match="attach the clip's audio, and the prompts config"):
        load_dataset(str(sample_root()), "prompts", prompt_modes=["audio"])
    r = CliRunner().invoke(
        main,
        ["export", str(sample_root()), "--format", "lm-eval", "--modes", "audio+transcript",
         "--out", str(tmp_path / "x")],
    )  # fmt: skip
    assert r.exit_code == 2 and "hold text only" in r.output
    assert open_root(sample_root()).records()  # the sample is untouched
