"""Benchmark the cue stage against openSMILE eGeMAPS and librosa.pyin, in one run.

Usage::

    python scripts/bench_cues.py [--repeat 3] [--root DIR ...] [--no-pyin]

What is timed, per clip, on one core (``OMP_NUM_THREADS=1``, one process):

``dnia cue stage``
    Everything ``dnia precompute-cues`` does after alignment: decode the WAV,
    per-second loudness (mean frame RMS), Praat pitch and its per-second
    means, Algorithm 1, sub-instruction times and is_long, the cue text.
    The word alignments are given (computed once beforehand, not timed:
    the sample's shipped words table, faster-whisper for the other roots
    where it is installed, else evenly spread word times).
``openSMILE eGeMAPSv02``
    The standard affective-feature extractor: decode, eGeMAPS low-level
    descriptors (loudness, F0 among them, 10 ms hop) with the ``opensmile``
    package, then per-second means of loudness and voiced F0 (the obvious
    way to get Algorithm 1's series from it).
``librosa.pyin``
    Decode, ``librosa.pyin`` (75-600 Hz, the file's rate, ``sr=`` given)
    and per-second means of voiced F0: the pitch half alone.

x real time = audio seconds / wall seconds (best of ``--repeat`` runs).
The roots default to ``../shared/dnia/early`` (3 real 48 kHz clips, where
present) and the embedded sample (10 clips, 16 kHz).  The machine is shared:
timings are noisy.  The ratios (ours against each) come last.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("NUMBA_NUM_THREADS", "1")
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import numpy as np
import soundfile as sf

REPO = Path(__file__).resolve().parent.parent


def _clips(root: Path) -> list[tuple[str, Path, str]]:
    from dnia.root import open_root

    r = open_root(root)
    return [
        (rec.clip_id, r.audio_path(rec), rec.transcription)
        for rec in r.records()
        if r.audio_path(rec).is_file()
    ]


def _alignments(root: Path, clips) -> tuple[dict[str, list[dict]], str]:
    """Word times per clip (not timed): a stored words table, faster-whisper, or even spread."""
    from dnia.store import read_table

    words_path = root / "derived" / "words.parquet"
    if words_path.is_file():
        table, prov = read_table(words_path, "words")
        rows: dict[str, list[dict]] = {}
        for w in table.to_pylist():
            rows.setdefault(w["clip_id"], []).append(w)
        if all(cid in rows for cid, _, _ in clips):
            return rows, f"words table ({prov.get('backend')})"
    try:
        from dnia.align import get_aligner

        aligner = get_aligner("faster-whisper")
        out = {}
        for cid, path, text in clips:
            x, sr = sf.read(path, dtype="float32")
            out[cid] = [{"start": w.start, "end": w.end} for w in aligner.align(x, sr, text).words]
        return out, "faster-whisper tiny.en"
    except Exception as exc:  # no aligner here: spread the words evenly
        out = {}
        for cid, path, text in clips:
            d = sf.info(str(path)).duration
            e = np.linspace(0.3, d - 0.3, len(text.split()) + 1)
            out[cid] = [{"start": e[i], "end": e[i + 1]} for i in range(len(e) - 1)]
        return out, f"evenly spread words ({type(exc).__name__})"


def ours(path: Path, text: str, words: list[dict]):
    from dnia.cues.clip import audio_clip_cues

    x, sr = sf.read(path, dtype="float32")
    return audio_clip_cues("x", x, sr, text, words).series


def _per_second(times: np.ndarray, values: np.ndarray, n: int) -> np.ndarray:
    sec = np.floor(times).astype(np.int64)
    ok = np.isfinite(values) & (sec >= 0) & (sec < n)
    sums = np.bincount(sec[ok], weights=values[ok], minlength=n)
    cnt = np.bincount(sec[ok], minlength=n)
    out = np.full(n, np.nan)
    out[cnt > 0] = sums[cnt > 0] / cnt[cnt > 0]
    return out


_SMILE = None


def opensmile_series(path: Path):
    import opensmile

    global _SMILE
    if _SMILE is None:
        _SMILE = opensmile.Smile(
            feature_set=opensmile.FeatureSet.eGeMAPSv02,
            feature_level=opensmile.FeatureLevel.LowLevelDescriptors,
        )
    x, sr = sf.read(path, dtype="float32")
    df = _SMILE.process_signal(x, sr)
    start = df.index.get_level_values("start").total_seconds().to_numpy()
    n = int(len(x) // sr)
    loud = _per_second(start, df["Loudness_sma3"].to_numpy(), n)
    semitone = df["F0semitoneFrom27.5Hz_sma3nz"].to_numpy()
    f0 = np.where(semitone > 0, 27.5 * 2 ** (semitone / 12), np.nan)
    return loud, _per_second(start, f0, n)


def pyin_series(path: Path):
    import librosa

    x, sr = sf.read(path, dtype="float32")
    f0, _, _ = librosa.pyin(
        x, fmin=75.0, fmax=600.0, sr=sr, frame_length=2048 if sr <= 16000 else 4096
    )
    hop = (2048 if sr <= 16000 else 4096) // 4
    times = librosa.frames_to_time(np.arange(f0.size), sr=sr, hop_length=hop)
    return _per_second(times, f0, int(len(x) // sr))


def _time(fn, items, repeat: int) -> tuple[float, float]:
    """Best wall and best CPU seconds (this process) of ``repeat`` passes over ``items``."""
    wall = cpu = float("inf")
    for _ in range(repeat):
        t0, c0 = time.perf_counter(), time.process_time()
        for it in items:
            fn(*it)
        wall = min(wall, time.perf_counter() - t0)
        cpu = min(cpu, time.process_time() - c0)
    return wall, cpu


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument(
        "--root", action="append", type=Path, help="DNIA roots (default: early + sample)"
    )
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--no-pyin", action="store_true", help="skip librosa.pyin (slow)")
    args = ap.parse_args(argv)
    roots = args.root or [
        p
        for p in (REPO.parent / "shared" / "dnia" / "early", REPO / "dnia" / "sample")
        if (p / "annotation.csv").is_file()
    ]
    items_ours, items_path, audio_s = [], [], 0.0
    for root in roots:
        clips = _clips(root)
        words, how = _alignments(root, clips)
        dur = sum(sf.info(str(p)).duration for _, p, _ in clips)
        rates = sorted({sf.info(str(p)).samplerate for _, p, _ in clips})
        print(f"{root}: {len(clips)} clips, {dur:.1f} s of audio at {rates} Hz; alignments: {how}")
        audio_s += dur
        items_ours += [(p, text, words[cid]) for cid, p, text in clips]
        items_path += [(p,) for _, p, _ in clips]
    if not items_ours:
        print("no clips with audio found", file=sys.stderr)
        return 2

    # Warm up imports and models once, untimed.
    ours(*items_ours[0])
    opensmile_series(*items_path[0])
    results = [("dnia cue stage (Praat pitch)", _time(ours, items_ours, args.repeat))]
    results.append(("openSMILE eGeMAPSv02 LLD", _time(opensmile_series, items_path, args.repeat)))
    if not args.no_pyin:
        import librosa  # noqa: F401  (import cost untimed)

        results.append(("librosa.pyin per-second F0", _time(pyin_series, items_path, 1)))

    # Agreement of the per-second pitch (voiced seconds both methods have).
    diffs = {"openSMILE": [], "pyin": []}
    for (p, text, w), (path,) in zip(items_ours, items_path):
        s = ours(p, text, w)
        _, f0_os = opensmile_series(path)
        diffs["openSMILE"] += list(np.abs(s.pitch_hz - f0_os)[np.isfinite(s.pitch_hz - f0_os)])
        if not args.no_pyin:
            f0_py = pyin_series(path)
            diffs["pyin"] += list(np.abs(s.pitch_hz - f0_py)[np.isfinite(s.pitch_hz - f0_py)])

    print(
        f"\n{audio_s:.1f} s of audio, best of {args.repeat} (pyin: 1 run), one process, one thread"
    )
    print(
        "x real time per core = audio s / CPU s (CPU time is what a shared machine does not blur)"
    )
    print(f"{'method':<32}{'wall s':>10}{'CPU s':>10}{'x RT (wall)':>13}{'x RT/core':>11}")
    for name, (wall, cpu) in results:
        print(f"{name:<32}{wall:>10.3f}{cpu:>10.3f}{audio_s / wall:>13.0f}{audio_s / cpu:>11.0f}")
    for k, v in diffs.items():
        if v:
            print(
                f"per-second pitch vs {k}: median |diff| {np.median(v):.1f} Hz over {len(v)} voiced seconds"
            )
    ours_cpu = results[0][1][1]
    goal = "meets" if audio_s / ours_cpu >= 150 else "MISSES"
    print(f"goal >= 150x real time per core: {goal} ({audio_s / ours_cpu:.0f}x)")
    for name, (_, cpu) in results[1:]:
        print(f"ratio (CPU time) {name} / dnia cue stage: {cpu / ours_cpu:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
