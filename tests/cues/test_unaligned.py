"""A clip the aligner cannot align, and the loudness wording, through ``dnia precompute-cues``.

A root of two clips: the real LU_001 of ../shared/dnia/early (pocketsphinx
aligns all 33 of its words; its loudness cue is an increase at 6 s) and
12 s of white noise under a 20-word transcription, which pocketsphinx's
bundled en-us model cannot align at all.  Before ``segments.timing``
existed the noise clip was reported as computed, "0 failed", with no
warning, and its cue block carried durations spread by word count.
"""

from __future__ import annotations

import numpy as np
import pytest
import soundfile as sf
from click.testing import CliRunner

from dnia.cli import main
from dnia.cues.text import loudness_line
from dnia.root import open_root
from dnia.store import read_table
from tests.synth import make_root, row

pytest.importorskip("pocketsphinx", reason="pocketsphinx is not installed (pip install dnia[asr])")

NOISE_TEXT = (
    "Go straight down the hall and turn left at the library, then you will see the lab "
    "on your right."
)


@pytest.fixture
def noisy_root(early_release, tmp_path):
    real = open_root(early_release)
    (rec,) = [r for r in real.records() if r.clip_id == "LU_001"]
    samples, sr = sf.read(real.audio_path(rec), dtype="float32")
    noise = (0.1 * np.random.default_rng(0).standard_normal(12 * sr)).astype("float32")
    rows = [row("LU_001", transcription=rec.transcription), row("VU_009", transcription=NOISE_TEXT)]
    return make_root(
        tmp_path / "root", rows, audio={"LU_001.wav": samples, "VU_009.wav": noise}, sr=sr
    )


def _run(root, *args):
    return CliRunner().invoke(
        main,
        ["precompute-cues", str(root), "--aligner", "pocketsphinx", "-j", "1", *args],
        catch_exceptions=False,
    )


def _rows(root, name):
    table, prov = read_table(root / "derived" / f"{name}.parquet", name)
    by_clip: dict[str, list[dict]] = {}
    for r in table.to_pylist():
        by_clip.setdefault(r["clip_id"], []).append(r)
    return by_clip, prov


def test_a_clip_nothing_could_align_is_named_and_gets_no_durations(noisy_root):
    res = _run(noisy_root)
    assert res.exit_code == 0, res.output
    n = len(NOISE_TEXT.split())
    warning = (
        f"dnia: VU_009: warning: the pocketsphinx aligner timed none of its {n} words; "
        "its cue block has no Duration lines"
    )
    assert warning in res.stderr
    assert "LU_001: warning" not in res.stderr
    assert "0 failed; 1 with no aligned word (see the warnings)" in res.stdout
    words, _ = _rows(noisy_root, "words")
    assert {w["status"] for w in words["VU_009"]} == {"missing"}
    assert {w["status"] for w in words["LU_001"]} == {"aligned"}
    segments, seg_prov = _rows(noisy_root, "segments")
    assert {s["timing"] for s in segments["VU_009"]} == {"spread"}
    assert {s["timing"] for s in segments["LU_001"]} == {"aligned"}
    assert "spread" in seg_prov["timing"]
    cues, prov = _rows(noisy_root, "cues")
    assert "Duration:" not in cues["VU_009"][0]["cue_text"]
    real = cues["LU_001"][0]
    assert real["cue_text"].count("Duration:") == len(segments["LU_001"])
    # The loudness cue went up; the paper's wording names the largest change a decrease.
    assert real["loudness_direction"] == "increase"
    assert real["cue_text"].split("\n")[0] == "Large loudness decrease: at time = 6.000 second"
    assert prov["cue_wording"] == "paper"
    assert prov["parameters"]["allow_estimated_durations"] is False

    # Asked for: estimated durations.  Nothing is aligned again; the warning comes again.
    words_bytes = (noisy_root / "derived" / "words.parquet").read_bytes()
    res = _run(noisy_root, "--allow-estimated-durations")
    assert res.exit_code == 0, res.output
    assert "0 computed, 2 up to date" in res.stdout
    assert (
        f"VU_009: warning: the pocketsphinx aligner timed none of its {n} words; its Duration "
        "lines are estimates, spread by word count (--allow-estimated-durations)"
    ) in res.stderr
    assert (noisy_root / "derived" / "words.parquet").read_bytes() == words_bytes
    cues, prov = _rows(noisy_root, "cues")
    assert cues["VU_009"][0]["cue_text"].count("Duration:") == len(segments["VU_009"])
    assert prov["parameters"]["allow_estimated_durations"] is True


def test_directional_wording_is_an_option_recorded_in_the_provenance(noisy_root):
    assert _run(noisy_root).exit_code == 0
    res = _run(noisy_root, "--cue-wording", "directional")
    assert res.exit_code == 0, res.output
    assert "0 computed, 2 up to date" in res.stdout
    cues, prov = _rows(noisy_root, "cues")
    assert prov["cue_wording"] == "directional"
    assert prov["cue_stage"]["text"]["cue_wording"] == "directional"
    real = cues["LU_001"][0]
    assert real["cue_text"].split("\n")[0] == loudness_line(6.0, "increase", "directional")
    assert real["cue_text"].split("\n")[0] == "Large loudness increase: at time = 6.000 second"
    res = CliRunner().invoke(main, ["precompute-cues", str(noisy_root), "--cue-wording", "up"])
    assert res.exit_code == 2 and "'up' is not one of 'paper', 'directional'" in res.output
