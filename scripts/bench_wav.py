"""Benchmark dnia's RIFF reader/writer (``dnia/audio/wav.py``, ``encode.py``) against soundfile.

Usage::

    python scripts/bench_wav.py [--repeat 200] [--root DIR ...]

For every WAV of each root (default: the embedded sample, 10 clips of 16 kHz
16-bit PCM, and ``../shared/dnia/early`` where present), from the file's
bytes already in memory:

``read``
    dnia: :func:`dnia.audio.wav.pcm16_view` + :func:`pcm16_to_float32` (what
    :func:`dnia.audio.decode.decode_audio_value` does); soundfile:
    ``sf.read(BytesIO(bytes), dtype="float32")``.  The samples must be equal.
``write``
    dnia: :func:`dnia.audio.encode.encode_like` (the new samples spliced into
    the data chunk, every other byte kept); soundfile: ``sf.write`` into a
    BytesIO with the same subtype.  The decoded samples must be equal; the
    script also says whether each writer kept the file's other chunks (a
    ``LIST`` chunk is added to every clip first, as editors add one).

Prints the median time per clip of each and the ratio soundfile / dnia.
The machine is shared: timings are noisy; the ratios are what matter.
"""

from __future__ import annotations

import argparse
import io
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
import soundfile as sf  # noqa: E402

from dnia.audio.encode import encode_like  # noqa: E402
from dnia.audio.wav import iter_chunks, pcm16_to_float32, pcm16_view  # noqa: E402
from dnia.paths import sample_root  # noqa: E402


def _with_list_chunk(data: bytes) -> bytes:
    """``data`` with a small ``LIST`` chunk before its data chunk (the RIFF size fixed)."""
    pos = data.index(b"data")
    extra = b"LIST" + (6).to_bytes(4, "little") + b"INFOab"
    out = data[:pos] + extra + data[pos:]
    return out[:4] + (len(out) - 8).to_bytes(4, "little") + out[8:]


def _median_s(fn: Callable[[], object], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _dnia_read(data: bytes) -> np.ndarray:
    view, _ = pcm16_view(data)  # type: ignore[misc]
    return pcm16_to_float32(view[:, 0] if view.shape[1] == 1 else view)


def _sf_read(data: bytes) -> np.ndarray:
    return sf.read(io.BytesIO(data), dtype="float32")[0]


def _sf_write(samples: np.ndarray, rate: int) -> bytes:
    buf = io.BytesIO()
    sf.write(buf, samples, rate, subtype="PCM_16", format="WAV")
    return buf.getvalue()


def bench_clip(path: Path, repeat: int) -> dict[str, float | bool]:
    """The four timings of one clip, and whether each writer kept the LIST chunk."""
    data = _with_list_chunk(path.read_bytes())
    if pcm16_view(data) is None:
        raise SystemExit(f"bench_wav: {path}: not 16-bit PCM WAV (the fast path's format)")
    ours, theirs = _dnia_read(data), _sf_read(data)
    assert np.array_equal(ours, theirs), f"{path}: the readers differ"
    view, rate = pcm16_view(data)  # type: ignore[misc]
    new = (view.astype(np.int32) // 2).astype(np.int16)  # new samples: 6 dB down
    written_ours = encode_like(data, new, "PCM_16")
    written_sf = _sf_write(new, rate)
    assert np.array_equal(_dnia_read(written_ours), _dnia_read(written_sf))
    chunks = (
        {cid for cid, _, _ in iter_chunks(written_ours)},
        {cid for cid, _, _ in iter_chunks(written_sf)},
    )
    return {
        "read_dnia": _median_s(lambda: _dnia_read(data), repeat),
        "read_sf": _median_s(lambda: _sf_read(data), repeat),
        "write_dnia": _median_s(lambda: encode_like(data, new, "PCM_16"), repeat),
        "write_sf": _median_s(lambda: _sf_write(new, rate), repeat),
        "kept_dnia": b"LIST" in chunks[0],
        "kept_sf": b"LIST" in chunks[1],
    }


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=200)
    parser.add_argument("--root", type=Path, action="append")
    args = parser.parse_args(argv)
    roots = args.root or [sample_root(), REPO.parent / "shared" / "dnia" / "early"]
    for root in roots:
        clips = sorted((root / "audio").glob("*.wav"))
        if not clips:
            continue
        rows = [bench_clip(p, args.repeat) for p in clips]
        med = {k: statistics.median(float(r[k]) for r in rows) for k in rows[0] if "_" in k}
        print(f"{root} ({len(clips)} clips), median per clip:")
        for op in ("read", "write"):
            ours, theirs = med[f"{op}_dnia"], med[f"{op}_sf"]
            print(
                f"  {op:<5} dnia {1e6 * ours:8.1f} us   soundfile {1e6 * theirs:8.1f} us   "
                f"ratio soundfile/dnia {theirs / ours:5.1f}"
            )
        kept = sum(bool(r["kept_dnia"]) for r in rows), sum(bool(r["kept_sf"]) for r in rows)
        print(
            f"  LIST chunk kept by the writer: dnia {kept[0]}/{len(rows)}, soundfile {kept[1]}/{len(rows)}"
        )


if __name__ == "__main__":
    main()
