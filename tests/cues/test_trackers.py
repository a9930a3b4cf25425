"""The pitch trackers of ``--pitch-tracker`` on tones with known octave jumps and on the sample."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
import soundfile as sf
from click.testing import CliRunner

from dnia.cli import main
from dnia.cues import FeatureSettings, measure
from dnia.cues.clip import CueSettings, audio_clip_cues
from dnia.cues.detect import detect_cues
from dnia.cues.pipeline import precompute
from dnia.cues.trackers import PITCH_TRACKERS, pitch_tracker_help
from dnia.store import read_table
from tests.cues.signals import SR, voiced

#: Trackers whose range (75-600 Hz) holds the tones below.
FULL_RANGE = ("praat", "yin", "pyin-filled")


def _pitch(x: np.ndarray, tracker: str) -> np.ndarray:
    return measure(x, SR, FeatureSettings(pitch_tracker=tracker)).pitch_hz


@pytest.mark.parametrize("tracker", FULL_RANGE)
def test_an_octave_up_after_one_second_is_a_150_hz_change(tracker):
    x = voiced(2.0, f0=150.0, f0_spans=((1.0, 2.0, 300.0),))
    p = _pitch(x, tracker)
    assert p == pytest.approx([150.0, 300.0], abs=6.0)
    assert abs(p[1] - p[0]) == pytest.approx(150.0, abs=8.0)


@pytest.mark.parametrize("tracker", FULL_RANGE)
def test_a_120_to_480_hz_jump_fires_at_300_not_at_400(tracker):
    x = voiced(10.0, f0=120.0, f0_spans=((5.0, 10.0, 480.0),))
    s = measure(x, SR, FeatureSettings(pitch_tracker=tracker))
    hit = detect_cues(s.t, s.loudness, s.pitch_hz, duration_s=s.duration_s).pitch
    assert hit is not None and hit.time == 6.0 and hit.direction == "rise"
    assert hit.delta == pytest.approx(360.0, abs=12.0)
    none = detect_cues(s.t, s.loudness, s.pitch_hz, pitch_threshold_hz=400.0).pitch
    assert none is None


def test_piptrack_reads_a_voice_below_150_hz_as_its_second_harmonic():
    # librosa's default range starts at 150 Hz: a 120 Hz voice's strongest bin is
    # 240 Hz, so the 120 -> 480 Hz jump is a 240 Hz change and does not fire at 300.
    x = voiced(10.0, f0=120.0, f0_spans=((5.0, 10.0, 480.0),))
    s = measure(x, SR, FeatureSettings(pitch_tracker="piptrack"))
    assert s.pitch_hz[:5] == pytest.approx([240.0] * 5, abs=8.0)
    assert s.pitch_hz[5:] == pytest.approx([480.0] * 5, abs=8.0)
    assert detect_cues(s.t, s.loudness, s.pitch_hz).pitch is None
    # Inside its range it follows the fundamental: 200 -> 400 Hz is a 200 Hz change.
    p = _pitch(voiced(2.0, f0=200.0, f0_spans=((1.0, 2.0, 400.0),)), "piptrack")
    assert p == pytest.approx([200.0, 400.0], abs=8.0)


def test_without_a_voicing_decision_a_pause_has_a_pitch():
    x = voiced(6.0, f0=180.0)
    rng = np.random.default_rng(1)
    x[SR * 2 : SR * 4] = (0.003 * rng.standard_normal(2 * SR)).astype(np.float32)  # breath
    assert np.isnan(_pitch(x, "praat")[[2, 3]]).all()
    for tracker in ("piptrack", "yin", "pyin-filled"):
        p = _pitch(x, tracker)
        assert np.isfinite(p).all(), tracker
        assert p[0] == pytest.approx(180.0, abs=6.0), tracker


def test_every_tracker_has_help_a_label_and_rejects_unknown_names():
    said = pitch_tracker_help()
    labels = {e.label for e in PITCH_TRACKERS.values()}
    assert len(labels) == len(PITCH_TRACKERS)
    for name in PITCH_TRACKERS:
        assert f"{name}: " in said
    with pytest.raises(ValueError, match="praat, piptrack"):
        FeatureSettings(pitch_tracker="crepe")
    # An old frames provenance, before the trackers (no field): Praat's.
    assert FeatureSettings.from_dict({"frame_s": 0.025}).pitch_tracker == "praat"
    old = FeatureSettings.from_dict({"pitch_tracker": "praat-parselmouth to_pitch_ac"})
    assert old == FeatureSettings()


def test_on_the_sample_the_trackers_without_voicing_give_every_second_a_pitch(sample_root):
    x, sr = sf.read(sample_root / "audio" / "VU_002.wav", dtype="float32")
    s = measure(x, sr)
    praat = s.pitch_hz
    assert np.isnan(praat[0])  # the lead-in: Praat finds no voice
    heard = s.loudness > 1e-4  # piptrack has no peak in a second of near-digital silence
    series = {t: measure(x, sr, FeatureSettings(pitch_tracker=t)).pitch_hz for t in PITCH_TRACKERS}
    assert np.isfinite(series["yin"]).all() and np.isfinite(series["pyin-filled"]).all()
    assert np.isfinite(series["piptrack"][heard]).all()
    voice = np.isfinite(praat)
    # pYIN agrees with Praat where Praat hears a voice (the sample's rise at 8-9 s too) ...
    ratio = series["pyin-filled"][voice] / praat[voice]
    assert np.median(np.abs(np.log2(ratio))) < 0.1
    # ... piptrack's strongest bin is a harmonic, several times the voice's F0.
    assert np.median(series["piptrack"][voice] / praat[voice]) > 2.0
    by_name = audio_clip_cues("VU_002", x, sr, "", [], CueSettings(), pitch_tracker="yin")
    yin = CueSettings(features=FeatureSettings(pitch_tracker="yin"))
    by_settings = audio_clip_cues("VU_002", x, sr, "", [], yin)
    assert np.array_equal(by_name.series.pitch_hz, by_settings.series.pitch_hz, equal_nan=True)
    assert by_name.cue_text == by_settings.cue_text


def test_a_new_tracker_remeasures_the_frames_not_the_words(sample_root, tmp_path):
    root = tmp_path / "sample"
    shutil.copytree(sample_root, root)
    words_before = read_table(root / "derived" / "words.parquet", "words")[0]
    frames_before = read_table(root / "derived" / "frames.parquet", "frames")[0]
    # The shipped tables predate the trackers: with the default they are up to date.
    report = precompute(root, aligner="faster-whisper")
    assert {o.status for o in report.outcomes} == {"up-to-date"}

    got = CliRunner().invoke(
        main,
        ["precompute-cues", str(root), "--aligner", "faster-whisper", "--pitch-tracker", "yin"],
    )
    assert got.exit_code == 0, got.output
    assert "10 computed" in got.output
    frames, prov = read_table(root / "derived" / "frames.parquet", "frames")
    assert prov["pitch_tracker"] == "librosa yin" and "librosa_version" in prov
    assert prov["parameters"]["pitch_tracker"] == "librosa yin"
    cues_prov = read_table(root / "derived" / "cues.parquet", "cues")[1]
    assert cues_prov["cue_stage"]["features"]["pitch_tracker"] == "librosa yin"
    assert read_table(root / "derived" / "words.parquet", "words")[0].equals(words_before)
    assert frames.column("loudness").equals(frames_before.column("loudness"))
    assert not frames.column("pitch_hz").equals(frames_before.column("pitch_hz"))

    # Back to Praat: measured again (not aligned), the shipped frames come back.
    outcomes = precompute(root, aligner="faster-whisper").outcomes
    assert {(o.status, o.detail) for o in outcomes} == {("computed", "measured")}
    back = read_table(root / "derived" / "frames.parquet", "frames")
    assert back[0].equals(frames_before)
    assert back[1]["pitch_tracker"] == PITCH_TRACKERS["praat"].label
