"""The numpy fast path for 16-bit PCM WAV gives exactly soundfile's samples, or steps aside."""

from __future__ import annotations

import io

import numpy as np
import pytest
import soundfile as sf

from dnia.audio.decode import decode_audio_value
from dnia.audio.facts import measure_bytes, read_native
from dnia.audio.wav import pcm16_view


def _wav(
    channels: int = 1, fmt: str = "WAV", subtype: str = "PCM_16", frames: int = 24000
) -> bytes:
    rng = np.random.default_rng(channels)
    x = np.clip(rng.standard_normal((frames, channels)) * 0.4, -1, 1)
    x[100:104] = 1.0  # full-scale run
    buf = io.BytesIO()
    sf.write(buf, x, 48000, subtype=subtype, format=fmt)
    return buf.getvalue()


def _with_list_chunk(data: bytes) -> bytes:
    """Insert an odd-sized LIST chunk (padded) before the data chunk, as editors do."""
    pos = data.index(b"data")
    extra = b"LIST" + (5).to_bytes(4, "little") + b"INFOx" + b"\0"
    body = data[:pos] + extra + data[pos:]
    return body[:4] + (len(body) - 8).to_bytes(4, "little") + body[8:]


@pytest.mark.parametrize(
    "data",
    [_wav(1), _wav(2), _wav(1, "WAVEX"), _with_list_chunk(_wav(1))],
    ids=["mono", "stereo", "wavex", "list-chunk"],
)
def test_fast_path_equals_soundfile(data: bytes) -> None:
    assert pcm16_view(data) is not None
    ref_f32, sr = sf.read(io.BytesIO(data), dtype="float32")
    got = decode_audio_value({"bytes": data, "path": None})
    expected = ref_f32 if ref_f32.ndim == 1 else ref_f32.T
    assert got["sampling_rate"] == sr and got["array"].dtype == np.float32
    assert np.array_equal(got["array"], expected)
    native, rate, subtype = read_native(data)
    assert (rate, subtype) == (sr, "PCM_16")
    assert np.array_equal(native, sf.read(io.BytesIO(data), dtype="int16", always_2d=True)[0])
    facts = measure_bytes(data)
    info = sf.info(io.BytesIO(data))
    assert (facts.frames, facts.channels, facts.sample_rate) == (info.frames, info.channels, sr)
    assert facts.clipped_samples >= 4


@pytest.mark.parametrize(
    "data",
    [_wav(1, subtype="PCM_24"), _wav(1, subtype="FLOAT"), _wav(1, "FLAC"), _wav(1)[:5000], b""],
    ids=["pcm24", "float", "flac", "truncated", "empty"],
)
def test_other_inputs_fall_back(data: bytes) -> None:
    assert pcm16_view(data) is None
    if data and len(data) > 5000:
        ref, _ = sf.read(io.BytesIO(data), dtype="float32")
        assert np.array_equal(decode_audio_value({"bytes": data, "path": None})["array"], ref)


def test_decode_reads_a_path(tmp_path) -> None:
    p = tmp_path / "a.wav"
    p.write_bytes(_wav(1))
    out = decode_audio_value({"bytes": None, "path": str(p)})
    assert out["path"] == str(p) and out["array"].shape == (24000,)
