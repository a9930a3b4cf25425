"""Benchmark ``dnia validate`` (full decode) against a naive pandas + soundfile loop.

Usage::

    python scripts/bench_validate.py [--clips 500] [--seconds 20] [--jobs 2] [--dir DIR]

Builds a synthetic release in a temporary folder (``--clips`` clips of
``--seconds`` s, 48 kHz, PCM_16, speech-like, peaks spread around -2 dBFS, a
few clipped), then times, in one run:

* ``dnia validate ROOT --jobs N`` as a user runs it (a subprocess, console
  output discarded): annotation checks, sha256, full decode, peak, clipping,
  silence, NaN, duration and sample-rate checks;
* the naive loop: ``pandas.read_csv`` of the annotation and ``soundfile.read``
  of every file (float64, the default), then the same peak, clipping and
  NaN checks with numpy, in one process.

The goal (issue 2): the 500-clip release validated in under 10 s on two
cores, and no slower than the naive loop.  The ratio is printed last.
"""

from __future__ import annotations

import argparse
import csv
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import soundfile as sf

SR = 48000
FALLBACK = "Ask another person near you for direction"


def make_release(root: Path, clips: int, seconds: float) -> None:
    """A synthetic release: annotation.csv and audio/*.wav (PCM_16, 48 kHz)."""
    rng = np.random.default_rng(0)
    audio = root / "audio"
    audio.mkdir(parents=True, exist_ok=True)
    n = int(seconds * SR)
    t = np.arange(n) / SR
    base = sum(np.sin(2 * np.pi * 140 * k * t) / k for k in range(1, 5))
    base *= 0.5 + 0.5 * np.sin(2 * np.pi * 3 * t) ** 2
    base /= np.abs(base).max()
    rows = []
    for i in range(clips):
        kind = "LU" if i < clips * 0.57 else "VU"
        cid = f"{kind}_{i + 1:03d}"
        peak_db = float(rng.uniform(-3.0, -0.1)) if i % 50 else 0.5  # a few clip
        x = np.roll(base, int(rng.integers(0, n))) * 10 ** (peak_db / 20)
        x += 0.001 * rng.standard_normal(n)
        sf.write(audio / f"{cid}.wav", np.clip(x, -1, 1), SR, subtype="PCM_16")
        choices = (
            "\n".join(f"{letter}: option {letter} for {cid}" for letter in "ABCD")
            + f"\nE: {FALLBACK}"
        )
        rows.append(
            [f"{cid}.wav", kind, f"Go straight and turn left {i}.", choices, "ABCDE"[i % 5]]
        )
    with (root / "annotation.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["audio_name", "type", "transcription", "choices", "annotation"])
        w.writerows(rows)


def naive(root: Path) -> int:
    """The obvious loop: pandas + soundfile.read + numpy checks; returns the finding count."""
    import pandas as pd

    ann = pd.read_csv(root / "annotation.csv")
    findings = 0
    for name in ann["audio_name"]:
        x, sr = sf.read(root / "audio" / name)
        peak = float(np.max(np.abs(x)))
        peak_db = 20 * np.log10(peak) if peak > 0 else -np.inf
        findings += abs(peak_db + 2.0) > 0.1
        hot = np.abs(x) >= 32767 / 32768
        findings += int(np.count_nonzero(hot[1:] & hot[:-1]) > 0)
        findings += int(np.isnan(x).any())
        findings += int(sr != SR)
    return findings


def timed(fn, *args) -> tuple[float, object]:
    t0 = time.perf_counter()
    out = fn(*args)
    return time.perf_counter() - t0, out


def run_dnia(root: Path, jobs: int) -> int:
    proc = subprocess.run(
        [sys.executable, "-m", "dnia.cli", "validate", str(root), "--jobs", str(jobs)],
        capture_output=True,
        text=True,
    )
    if proc.returncode not in (0, 1):
        raise SystemExit(f"dnia validate failed ({proc.returncode}): {proc.stderr.strip()}")
    return proc.returncode


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument(
        "--dir", help="Build (or reuse) the synthetic release here instead of a temp folder."
    )
    args = ap.parse_args(argv)

    with tempfile.TemporaryDirectory() as tmp:
        root = Path(args.dir) if args.dir else Path(tmp) / "release"
        if not (root / "annotation.csv").is_file():
            t, _ = timed(make_release, root, args.clips, args.seconds)
            print(f"built {args.clips} clips x {args.seconds:g} s in {t:.1f} s at {root}")
        total_s = args.clips * args.seconds
        # Warm the page cache once so both sides read from memory.
        naive(root)
        t_dnia, _ = timed(run_dnia, root, args.jobs)
        t_naive, _ = timed(naive, root)
        print(f"{'':28}{'seconds':>10}{'x real time':>14}")
        print(
            f"{'dnia validate --jobs ' + str(args.jobs):28}{t_dnia:10.2f}{total_s / t_dnia:14.0f}"
        )
        print(f"{'naive pandas+soundfile loop':28}{t_naive:10.2f}{total_s / t_naive:14.0f}")
        print(
            f"goal: under 10 s for 500 x 20 s: {'met' if t_dnia * 500 * 20 / total_s < 10 else 'NOT met'}"
        )
        print(f"ratio naive / dnia: {t_naive / t_dnia:.2f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
