"""Clips that are too long, or not files, are refused before decoding; decoding is bounded.

Issue 26, items 11 and 12: a 2-hour recording went into ``transcribe`` with
no guard (one process grew to 6.2 GB), and ``decide FIFO`` hung.  Now
``transcribe``, ``decide`` and ``ingest --recordings`` refuse a clip longer
than ``--max-duration-s`` (600 s) from its header, naming it and its
duration, and a FIFO or device clip before opening it; dnia's own downmix
and resampling hold float64 only a block at a time.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
import time
import tracemalloc
import zipfile
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dnia.align.signal import to_model_rate
from dnia.audio.clip_file import ClipRefused, check_clip
from dnia.audio.decode import load_mono, mix_to_mono
from dnia.audio.resample import resample
from dnia.errors import DniaError
from tests.safety.conftest import copy_sample, dnia, one_line_error

CHOICES = "go left|go right|wait|turn around|Ask another person near you for direction"


def long_wav(path: Path, seconds: float, rate: int = 8000, *, fmt: str = "WAV") -> Path:
    """A quiet noise recording of ``seconds`` at ``rate`` Hz, written a second at a time."""
    rng = np.random.default_rng(0)
    with sf.SoundFile(path, "w", samplerate=rate, channels=1, format=fmt) as f:
        left = int(seconds * rate)
        while left:
            n = min(rate, left)
            f.write((rng.standard_normal(n) * 0.05).astype(np.float32))
            left -= n
    return path


@pytest.fixture(scope="module")
def eleven_minutes(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return long_wav(tmp_path_factory.mktemp("long") / "talk.wav", 660.0)


def test_decide_refuses_a_long_clip_from_its_header_before_any_model(eleven_minutes: Path) -> None:
    t0 = time.monotonic()
    res = dnia("decide", str(eleven_minutes), "--choices", CHOICES, "--model", "hf:no-such-model")
    one_line_error(res, str(eleven_minutes), "660.0 s", "11 min 00 s", "--max-duration-s")
    assert time.monotonic() - t0 < 60


def test_a_flac_over_a_lower_limit_is_refused_too(tmp_path: Path) -> None:
    clip = long_wav(tmp_path / "walk.flac", 130.0, 16000, fmt="FLAC")
    res = dnia("decide", str(clip), "--choices", CHOICES, "--max-duration-s", "120")
    one_line_error(res, str(clip), "130.0 s", "120 s")
    # Under the limit the header check passes and the clip decodes in full.
    audio = load_mono(clip, max_duration_s=131)
    assert audio.samples.dtype == np.float32 and len(audio.samples) == 130 * 16000


@pytest.mark.parametrize("value", ["nan", "inf", "-inf", "0", "-5"])
def test_the_limit_must_be_finite_and_positive(eleven_minutes: Path, value: str) -> None:
    res = dnia("decide", str(eleven_minutes), "--choices", CHOICES, f"--max-duration-s={value}")
    assert res.returncode == 2 and "Traceback" not in res.stderr
    assert "--max-duration-s" in res.stderr


def test_transcribe_fails_a_long_clip_and_a_fifo_clip_without_decoding(
    tmp_path: Path, eleven_minutes: Path
) -> None:
    root = copy_sample(tmp_path / "ROOT", clips=2)
    clips = sorted((root / "audio").iterdir())
    first, second = [c for c in clips if c.stem in (root / "annotation.csv").read_text()][:2]
    shutil.copyfile(eleven_minutes, first)
    second.unlink()
    os.mkfifo(second)
    res = dnia("transcribe", str(root), timeout=120)
    assert res.returncode == 1, (res.stdout, res.stderr)
    assert "Traceback" not in res.stderr
    lines = res.stderr.splitlines()
    assert any(first.stem in line and "660.0 s" in line for line in lines), res.stderr
    assert any(second.stem in line and "FIFO" in line for line in lines), res.stderr


def test_ingest_recordings_refuses_a_long_recording_in_a_folder_or_a_zip(
    tmp_path: Path, eleven_minutes: Path
) -> None:
    folder = tmp_path / "recordings"
    folder.mkdir()
    long_wav(folder / "short.wav", 2.0)
    shutil.copyfile(eleven_minutes, folder / "long_one.wav")
    archive = tmp_path / "recordings.zip"
    with zipfile.ZipFile(archive, "w") as z:
        for p in folder.iterdir():
            z.write(p, f"session/{p.name}")
    for source, named in [(folder, "long_one.wav"), (archive, "session/long_one.wav")]:
        to = tmp_path / f"root-{source.name}"
        res = dnia("ingest", str(source), "--recordings", "--to", str(to))
        one_line_error(res, named, "660.0 s")
        assert not to.exists()
    ok = dnia("ingest", str(folder), "--recordings", "--to", str(tmp_path / "ok"),
              "--max-duration-s", "700")  # fmt: skip
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "ok" / "audio" / "long_one.wav").is_file()


def test_a_fifo_or_device_clip_is_refused_without_blocking(tmp_path: Path) -> None:
    fifo = tmp_path / "clip.wav"
    os.mkfifo(fifo)
    code = (
        "import sys\n"
        "from dnia.audio.decode import load_mono\n"
        "from dnia.errors import DniaError\n"
        "for p in sys.argv[1:]:\n"
        "    try:\n"
        "        load_mono(p, max_duration_s=600)\n"
        "    except DniaError as exc:\n"
        "        print(exc)\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", code, str(fifo), "/dev/zero"],
        capture_output=True,
        text=True,
        timeout=30,
    )
    assert out.returncode == 0, out.stderr
    assert out.stdout.splitlines() == [
        f"{fifo}: is a FIFO (named pipe); expected an audio file",
        "/dev/zero: is a device; expected an audio file",
    ]
    with pytest.raises(ClipRefused, match="a folder"):
        check_clip(tmp_path, 600)
    with pytest.raises(DniaError, match="cannot read"):
        load_mono(tmp_path / "missing.wav")


def test_resampling_equals_decode_audio_and_holds_no_float64_copy(tmp_path: Path) -> None:
    from faster_whisper.audio import decode_audio

    rng = np.random.default_rng(1)
    for n, rate, subtype in [
        (48_000 * 3 + 5, 48_000, "PCM_16"),
        (44_100 * 2 + 1, 44_100, "FLOAT"),
        (8_000 * 4, 8_000, "PCM_24"),
    ]:
        path = tmp_path / f"{rate}.wav"
        sf.write(path, (rng.standard_normal(n) * 0.2).clip(-1, 0.99), rate, subtype=subtype)
        x, _ = sf.read(path, dtype="float32")
        want = decode_audio(str(path), sampling_rate=16_000)
        assert np.array_equal(to_model_rate(x, rate), want), (rate, subtype)
        assert np.array_equal(resample(x, rate, 16_000), want), (rate, subtype)
    x = (rng.standard_normal(48_000 * 60) * 0.2).astype(np.float32)  # a minute at 48 kHz
    peak = _peak_bytes(lambda: to_model_rate(x, 48_000))
    out = 16_000 * 60 * 4
    # A float64 copy of the input alone would be 23 MB; the float32 output, its 16-bit parts.
    assert peak < out + out // 2 + 2**20, peak


def test_a_downmix_holds_float64_a_block_at_a_time(tmp_path: Path) -> None:
    rng = np.random.default_rng(2)
    x = (rng.standard_normal((48_000 * 30, 2)) * 0.2).astype(np.float32)
    assert np.array_equal(mix_to_mono(x), x.mean(axis=1, dtype=np.float64).astype(np.float32))
    peak = _peak_bytes(lambda: mix_to_mono(x))
    assert peak < x.shape[0] * 4 + 3 * 2**20, peak  # float64 of the whole mix was 11.5 MB more
    path = tmp_path / "stereo.wav"
    sf.write(path, x, 48_000, subtype="PCM_16")
    file_bytes = path.stat().st_size
    peak = _peak_bytes(lambda: load_mono(path, max_duration_s=600))
    decoded = x.size * 4 + x.shape[0] * 4  # (frames, 2) float32 and the float32 mix
    assert peak < file_bytes + decoded + 4 * 2**20, peak


def _ratio(rate: int) -> tuple[int, int]:
    from math import gcd

    g = gcd(rate, 16_000)
    return 16_000 // g, rate // g


def _peak_bytes(fn: object) -> int:
    """The most memory (bytes, numpy's buffers included) ``fn()`` held at once."""
    tracemalloc.start()
    try:
        tracemalloc.reset_peak()
        result = fn()  # type: ignore[operator]
        _, peak = tracemalloc.get_traced_memory()
        del result
    finally:
        tracemalloc.stop()
    return peak
