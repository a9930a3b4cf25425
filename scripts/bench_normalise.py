"""Benchmark ``dnia normalise --out`` against the obvious alternatives, in one run.

Builds a synthetic release in a temporary folder (default 500 clips of 20 s,
48 kHz, mono PCM_16, peaks from -12 to 0 dBFS: about 1 GB) and times, over
the same files:

* ``dnia normalise ROOT --out OUT`` (the CLI in a subprocess, start-up
  included; every write fsynced, every result decoded and measured again,
  a manifest and an audit written), with ``--jobs 1`` and with ``--jobs 0``;
* a naive loop: ``soundfile.read`` (float64), scale to -2 dBFS,
  ``soundfile.write`` with the same subtype, one process, no fsync;
* ``sox IN OUT gain -n -2`` per file, where ``sox`` is installed;
* raw bandwidth: read every file's bytes and write them to another folder,
  without and with fsync.

Prints the times side by side and the ratios last.  The goal: dnia at least
as fast as the naive loop, and within 2x of raw read+write.

    .venv/bin/python scripts/bench_normalise.py --clips 40
"""

from __future__ import annotations

import argparse
import csv
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import soundfile as sf

SR = 48000


def synth(seconds: float, seed: int) -> np.ndarray:
    """A voiced, syllable-modulated harmonic signal with a peak of 1.0 (float64, mono)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * SR)) / SR
    f0 = rng.uniform(100, 220)
    phase = 2 * np.pi * np.cumsum(f0 * (1 + 0.03 * np.sin(2 * np.pi * 0.7 * t))) / SR
    x = sum(np.sin(k * phase) / k for k in range(1, 6))
    x = x * (0.55 + 0.45 * np.sin(2 * np.pi * 3.0 * t + rng.uniform(0, np.pi)) ** 2)
    x = x + 0.002 * rng.standard_normal(t.size)
    return x / np.max(np.abs(x))


def build_release(root: Path, clips: int, seconds: float) -> None:
    """``clips`` rows in ``annotation.csv`` and WAV files with peaks from -12 to 0 dBFS."""
    (root / "audio").mkdir(parents=True)
    bases = [synth(seconds, seed) for seed in range(8)]
    options = [f"{c}: option {c}" for c in "ABCD"] + [
        "E: Ask another person near you for direction"
    ]
    with open(root / "annotation.csv", "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["audio_name", "type", "transcription", "choices", "annotation"])
        for i in range(clips):
            kind = "LU" if i % 2 == 0 else "VU"
            name = f"{kind}_{i:03d}.wav"
            peak_db = -12.0 + 12.0 * (i % 25) / 24
            x = bases[i % len(bases)] * 10 ** (peak_db / 20) * (32767 / 32768)
            sf.write(str(root / "audio" / name), x, SR, subtype="PCM_16")
            w.writerow(
                [name, kind, "go straight and turn left", "\n".join(options), "ABCDE"[i % 5]]
            )


def naive(src: Path, dst: Path, target_db: float = -2.0) -> None:
    dst.mkdir(parents=True)
    for p in sorted(src.glob("*.wav")):
        x, sr = sf.read(str(p))
        peak = np.max(np.abs(x))
        sf.write(str(dst / p.name), x * (10 ** (target_db / 20) / peak), sr, subtype="PCM_16")


def sox(src: Path, dst: Path) -> None:
    dst.mkdir(parents=True)
    for p in sorted(src.glob("*.wav")):
        subprocess.run(["sox", str(p), str(dst / p.name), "gain", "-n", "-2"], check=True)


def raw(src: Path, dst: Path, *, fsync: bool) -> None:
    dst.mkdir(parents=True)
    for p in sorted(src.glob("*.wav")):
        data = p.read_bytes()
        with open(dst / p.name, "wb") as fh:
            fh.write(data)
            if fsync:
                fh.flush()
                os.fsync(fh.fileno())


def dnia(src_root: Path, out: Path, jobs: int) -> None:
    cmd = [sys.executable, "-m", "dnia.cli", "normalise", str(src_root), "--out", str(out)]
    subprocess.run([*cmd, "--jobs", str(jobs)], check=True, stdout=subprocess.DEVNULL)


def timed(fn, *args, **kwargs) -> float:
    t = time.perf_counter()
    fn(*args, **kwargs)
    return time.perf_counter() - t


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", type=int, default=500, help="clips in the synthetic release")
    ap.add_argument("--seconds", type=float, default=20.0, help="length of each clip")
    ap.add_argument("--dir", help="work folder (default: a temporary folder, removed after)")
    args = ap.parse_args()
    if args.clips < 1 or args.seconds <= 0:
        ap.error("--clips must be >= 1 and --seconds > 0")

    work = Path(args.dir or tempfile.mkdtemp(prefix="dnia-bench-"))
    try:
        root = work / "release"
        print(f"building {args.clips} clips of {args.seconds:g} s, {SR} Hz PCM_16 in {work} ...")
        build_release(root, args.clips, args.seconds)
        audio = root / "audio"
        mb = sum(p.stat().st_size for p in audio.iterdir()) / 1e6
        raw(audio, work / "warm", fsync=False)  # warm the page cache
        shutil.rmtree(work / "warm")

        rows: list[tuple[str, float]] = []
        rows.append(("raw read+write", timed(raw, audio, work / "raw", fsync=False)))
        rows.append(("raw read+write+fsync", timed(raw, audio, work / "rawf", fsync=True)))
        rows.append(("naive soundfile loop", timed(naive, audio, work / "naive")))
        if shutil.which("sox"):
            rows.append(("sox gain -n -2 per file", timed(sox, audio, work / "sox")))
        else:
            print("sox not installed: skipping the sox comparison")
        rows.append(("dnia normalise --jobs 1", timed(dnia, root, work / "dnia1", 1)))
        cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
        rows.append(
            (f"dnia normalise --jobs 0 ({cores} cores)", timed(dnia, root, work / "dnia0", 0))
        )

        print(f"\n{args.clips} clips, {mb:.0f} MB")
        print(f"{'method':<36} {'seconds':>8} {'clips/s':>8} {'MB/s':>8}")
        for name, s in rows:
            print(f"{name:<36} {s:>8.2f} {args.clips / s:>8.1f} {mb / s:>8.1f}")
        t = dict(rows)
        best = min(t["dnia normalise --jobs 1"], rows[-1][1])
        print("\nratios (time / time; below 1 means dnia is faster):")
        print(
            f"  dnia --jobs 1 / naive loop         {t['dnia normalise --jobs 1'] / t['naive soundfile loop']:.2f}"
        )
        if "sox gain -n -2 per file" in t:
            print(f"  dnia best / sox                    {best / t['sox gain -n -2 per file']:.2f}")
        print(f"  dnia best / raw read+write+fsync   {best / t['raw read+write+fsync']:.2f}")
        print(f"  dnia best / raw read+write         {best / t['raw read+write']:.2f}")
    finally:
        if not args.dir:
            shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
