"""The gain, the peaks and the rewriting of a file's samples (dnia.audio.gain, dnia.audio.encode)."""

from __future__ import annotations

import io
import struct

import numpy as np
import pytest
import soundfile as sf
from hypothesis import given, settings
from hypothesis import strategies as st

from dnia.audio.encode import encode_like, locate_wav_data, splice_wav
from dnia.audio.facts import read_native
from dnia.audio.gain import apply_gain, gain_for, sample_peak, true_peak


def wav_bytes(samples: np.ndarray, subtype: str, sr: int = 16000, **meta: str) -> bytes:
    buf = io.BytesIO()
    with sf.SoundFile(
        buf, "w", sr, samples.shape[1] if samples.ndim == 2 else 1, subtype, format="WAV"
    ) as f:
        for k, v in meta.items():
            setattr(f, k, v)
        f.write(samples)
    return buf.getvalue()


def chunks(data: bytes) -> dict[bytes, bytes]:
    out, pos = {}, 12
    while pos + 8 <= len(data):
        cid = data[pos : pos + 4]
        (size,) = struct.unpack_from("<I", data, pos + 4)
        out[cid] = data[pos + 8 : pos + 8 + size]
        pos += 8 + size + (size & 1)
    return out


def test_int16_gain_rounds_half_to_even_and_keeps_dtype():
    x = np.array([[1], [3], [5], [-3], [-32768], [32767]], dtype=np.int16)
    y = apply_gain(x, "PCM_16", 0.5)
    assert y.dtype == np.int16 and y.shape == x.shape
    # 0.5 -> 0, 1.5 -> 2, 2.5 -> 2, -1.5 -> -2 (ties to even)
    assert y[:4, 0].tolist() == [0, 2, 2, -2]
    assert y[4, 0] == -16384 and y[5, 0] == 16384  # 16383.5 -> 16384


def test_int16_gain_clips_to_the_code_range():
    x = np.array([[20000], [-20000]], dtype=np.int16)
    y = apply_gain(x, "PCM_16", 2.0)
    assert y[:, 0].tolist() == [32767, -32768]


@settings(max_examples=50, deadline=None)
@given(
    st.lists(st.integers(-(2**15), 2**15 - 1), min_size=1, max_size=64),
    st.floats(0.05, 1.5),
)
def test_int16_gain_is_exact_rounding_of_the_double_product(values, gain):
    x = np.array(values, dtype=np.int16).reshape(-1, 1)
    expected = np.clip(np.rint(np.array(values, dtype=np.float64) * gain), -32768, 32767)
    assert apply_gain(x, "PCM_16", gain)[:, 0].tolist() == expected.astype(int).tolist()


def test_pcm24_gain_stays_left_justified():
    units = np.array([[1000], [-8388608], [8388607], [3]], dtype=np.int32)
    x = np.left_shift(units, 8)
    y = apply_gain(x, "PCM_24", 0.5)
    assert y.dtype == np.int32
    assert np.all(np.bitwise_and(y, 0xFF) == 0)
    assert np.right_shift(y, 8)[:, 0].tolist() == [500, -4194304, 4194304, 2]


def test_float_gain_keeps_float32():
    x = np.array([[0.5], [-1.25]], dtype=np.float32)
    y = apply_gain(x, "FLOAT", 0.5)
    assert y.dtype == np.float32
    assert y[:, 0].tolist() == [0.25, -0.625]


def test_gain_for_and_bad_parameters():
    assert gain_for(0.5, 20 * np.log10(0.25)) == pytest.approx(0.5)
    with pytest.raises(ValueError):
        gain_for(0.0, -2.0)
    with pytest.raises(ValueError):
        apply_gain(np.zeros((2, 1), np.int16), "ULAW", 0.5)
    with pytest.raises(ValueError):
        apply_gain(np.zeros((2, 1), np.int16), "PCM_16", -1.0)


def test_true_peak_finds_the_peak_between_samples():
    # A sine at a quarter of the rate, phase 45 degrees: every sample at +-0.707 of the peak.
    sr = 16000
    t = np.arange(4000) / sr
    fade = np.minimum(1.0, np.minimum(t, t[::-1]) / 0.05)  # no abrupt start or end
    x = (0.5 * fade * np.sin(2 * np.pi * (sr / 4) * t + np.pi / 4)).reshape(-1, 1)
    assert sample_peak(x, "DOUBLE") == pytest.approx(0.5 / np.sqrt(2), rel=1e-6)
    assert true_peak(x, "DOUBLE") == pytest.approx(0.5, rel=0.01)


@pytest.mark.parametrize("subtype", ["PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE"])
def test_splice_reproduces_the_file_from_its_own_samples(subtype):
    x = np.random.default_rng(0).uniform(-0.5, 0.5, (500, 2))
    data = wav_bytes(x, subtype, title="a clip", artist="someone")
    samples, _, st_ = read_native(data)
    assert st_ == subtype
    assert splice_wav(data, samples, subtype) == data


def test_splice_changes_only_the_samples_and_keeps_other_chunks():
    x = np.random.default_rng(1).uniform(-0.5, 0.5, (800, 1))
    data = wav_bytes(x, "PCM_16", title="kept title", comment="kept comment")
    before = chunks(data)
    assert b"LIST" in before
    samples, _, _ = read_native(data)
    new = apply_gain(samples, "PCM_16", 0.5)
    out = encode_like(data, new, "PCM_16")
    after = chunks(out)
    assert len(out) == len(data)
    assert {k: v for k, v in after.items() if k != b"data"} == {
        k: v for k, v in before.items() if k != b"data"
    }
    decoded, _, _ = read_native(out)
    assert np.array_equal(decoded, new)


def test_float_wav_peak_chunk_describes_the_new_samples():
    x = np.zeros((1000, 2), np.float32)
    x[100, 0], x[700, 1] = 0.9, -0.6
    data = wav_bytes(x, "FLOAT")
    assert b"PEAK" in chunks(data)
    samples, _, _ = read_native(data)
    out = encode_like(data, apply_gain(samples, "FLOAT", 0.5), "FLOAT")
    peak = chunks(out)[b"PEAK"]
    (v0, p0, v1, p1) = struct.unpack_from("<fIfI", peak, 8)
    assert (round(v0, 6), p0, round(v1, 6), p1) == (0.45, 100, 0.3, 700)


def test_non_wav_is_reencoded_with_the_same_format():
    x = np.random.default_rng(2).uniform(-0.5, 0.5, (1600, 1))
    buf = io.BytesIO()
    sf.write(buf, x, 16000, subtype="PCM_16", format="FLAC")
    data = buf.getvalue()
    assert locate_wav_data(data) is None
    samples, _, _ = read_native(data)
    new = apply_gain(samples, "PCM_16", 0.5)
    out = encode_like(data, new, "PCM_16")
    info = sf.info(io.BytesIO(out))
    assert (info.format, info.subtype, info.samplerate, info.channels, info.frames) == (
        "FLAC",
        "PCM_16",
        16000,
        1,
        1600,
    )
    assert np.array_equal(read_native(out)[0], new)
