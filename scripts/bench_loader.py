"""Benchmark ``dnia.load_dataset`` against a naive pandas + soundfile loop.

Builds a synthetic DNIA root (``--clips`` clips of ``--seconds`` s at
``--rate`` Hz, 16-bit mono WAV, the release's annotation columns) in a
temporary folder, then measures in one run:

* ``load_dataset`` cold (empty cache: the annotation is read, every clip is
  measured once for its sha256, duration and level, the Arrow files are
  written) and warm (the cache is memory-mapped), in this process and in a
  fresh one (where ``import datasets`` is counted separately);
* a full pass decoding every clip's audio to float32: through the loaded
  dataset with :func:`dnia.audio.decode`; through the loaded rows with
  ``soundfile.read(row["audio"]["path"])`` (what the loader itself costs);
  and the naive loop (``pandas.read_csv`` of the annotation,
  ``soundfile.read`` of each file).  Each is run ``--repeat`` times,
  alternating, and its best time kept.

The ratio naive / dnia of the full pass is printed last.  Goals (issue 5):
warm open under 0.5 s for 500 clips; the decode pass no slower than the
naive loop.  Timings on a shared machine are noisy.

Usage::

    python scripts/bench_loader.py             # 500 clips, 20 s, 48 kHz (~1 GB of WAV)
    python scripts/bench_loader.py --clips 50  # a quick run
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
import warnings
from pathlib import Path

import numpy as np
import soundfile as sf

FALLBACK = "Ask another person near you for direction"


def make_root(root: Path, clips: int, seconds: float, rate: int) -> None:
    """A DNIA-shaped root: annotation.csv and audio/<clip>.wav (speech-like tones)."""
    (root / "audio").mkdir(parents=True)
    rng = np.random.default_rng(0)
    t = np.arange(int(seconds * rate)) / rate
    base = sum(np.sin(2 * np.pi * 140.0 * k * t) / k for k in range(1, 5))
    envelope = 0.55 + 0.45 * np.sin(2 * np.pi * 3.0 * t) ** 2
    base = base * envelope
    base /= np.abs(base).max()
    rows = []
    n_lu = round(clips * 285 / 500)
    for i in range(clips):
        kind = "LU" if i < n_lu else "VU"
        cid = f"{kind}_{(i if kind == 'LU' else i - n_lu) + 1:03d}"
        x = np.roll(base, int(rng.integers(0, len(base)))) * 10 ** (-2.0 / 20)
        x = x + 0.002 * rng.standard_normal(len(x))
        sf.write(str(root / "audio" / f"{cid}.wav"), np.clip(x, -1, 1), rate, subtype="PCM_16")
        options = [
            f"Go straight and turn left at room {i}",
            "Go straight and ask other people for further instruction",
            f"Go straight and turn right at room {i}",
            "Go straight, at the corner ask another person for detailed guidance",
            FALLBACK,
        ]
        rows.append(
            [
                f"{cid}.wav",
                kind,
                f"go straight and maybe turn left at room {i}",
                "\n".join(f"{x}: {o}" for x, o in zip("ABCDE", options)),
                "ABCDE"[i % 5],
            ]
        )
    with (root / "annotation.csv").open("w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(["audio_name", "type", "transcription", "choices", "annotation"])
        w.writerows(rows)


def naive_pass(root: Path) -> tuple[float, int]:
    """pandas + soundfile: read the annotation, decode every file to float32."""
    import pandas as pd

    t0 = time.perf_counter()
    df = pd.read_csv(root / "annotation.csv")
    frames = 0
    for name in df["audio_name"]:
        samples, _ = sf.read(str(root / "audio" / name), dtype="float32")
        frames += len(samples)
    return time.perf_counter() - t0, frames


def dnia_pass(ds) -> tuple[float, int]:
    """Every row of the loaded dataset decoded with dnia.audio.decode."""
    from dnia.audio import decode

    t0 = time.perf_counter()
    frames = 0
    for row in ds:
        frames += decode(row)["array"].shape[-1]
    return time.perf_counter() - t0, frames


def rows_soundfile_pass(ds) -> tuple[float, int]:
    """The loaded rows with ``soundfile.read`` of each ``audio["path"]`` (the loader's own cost)."""
    t0 = time.perf_counter()
    frames = 0
    for row in ds:
        samples, _ = sf.read(row["audio"]["path"], dtype="float32")
        frames += len(samples)
    return time.perf_counter() - t0, frames


FRESH = """
import time, warnings, sys
warnings.simplefilter("ignore")
t0 = time.perf_counter(); import datasets; t1 = time.perf_counter()
from dnia import load_dataset
t2 = time.perf_counter(); ds = load_dataset(sys.argv[1]); t3 = time.perf_counter()
print(f"{t1 - t0:.4f} {t3 - t2:.4f} {ds['train'].num_rows}")
"""


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--clips", type=int, default=500)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--rate", type=int, default=48000)
    ap.add_argument("--jobs", type=int, default=1, help="processes for the cold measurement")
    ap.add_argument("--repeat", type=int, default=3, help="decode passes each; best is kept")
    ap.add_argument("--keep", type=Path, help="build the root here and keep it")
    args = ap.parse_args()
    if args.clips < 1 or args.seconds <= 0 or args.rate < 8000 or args.repeat < 1:
        ap.error("--clips >= 1, --seconds > 0, --rate >= 8000, --repeat >= 1")

    work = Path(tempfile.mkdtemp(prefix="dnia-bench-loader-"))
    root = args.keep or work / "root"
    os.environ["DNIA_CACHE_DIR"] = str(work / "cache")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    try:
        t0 = time.perf_counter()
        if not (root / "annotation.csv").is_file():
            make_root(root, args.clips, args.seconds, args.rate)
        gib = sum(p.stat().st_size for p in (root / "audio").iterdir()) / 2**30
        print(
            f"synthetic root: {args.clips} clips x {args.seconds:g} s at {args.rate} Hz, "
            f"{gib:.2f} GiB of WAV ({time.perf_counter() - t0:.1f} s to write)"
        )
        warnings.simplefilter("ignore")
        import datasets  # noqa: F401  (imported before timing: counted separately below)

        from dnia import load_dataset

        t0 = time.perf_counter()
        load_dataset(root, num_proc=args.jobs)
        cold = time.perf_counter() - t0
        t0 = time.perf_counter()
        ds = load_dataset(root)["train"]
        warm = time.perf_counter() - t0
        proc = subprocess.run(
            [sys.executable, "-c", FRESH, str(root)],
            capture_output=True,
            text=True,
            env=dict(os.environ),
            check=True,
        )
        imp, fresh_warm, _ = proc.stdout.split()

        # Page cache: both passes read the same files; run the naive loop once to
        # warm it, then alternate the two --repeat times and keep each one's best
        # (the machine is shared, so single timings are noisy).
        naive_pass(root)
        t_dnia = t_naive = t_rows = float("inf")
        for _ in range(args.repeat):
            secs, f_dnia = dnia_pass(ds)
            t_dnia = min(t_dnia, secs)
            secs, f_naive = naive_pass(root)
            t_naive = min(t_naive, secs)
            secs, f_rows = rows_soundfile_pass(ds)
            t_rows = min(t_rows, secs)
            assert f_dnia == f_naive == f_rows, (f_dnia, f_naive, f_rows)

        rows = [
            ("load_dataset cold (measure + write cache)", cold),
            ("load_dataset warm, this process", warm),
            ("load_dataset warm, fresh process (after imports)", float(fresh_warm)),
            ("  import datasets in that process", float(imp)),
            (f"full decode pass, best of {args.repeat}: dnia (rows + dnia.audio.decode)", t_dnia),
            (f"full decode pass, best of {args.repeat}: dnia rows + soundfile.read(path)", t_rows),
            (f"full decode pass, best of {args.repeat}: naive (pandas + soundfile.read)", t_naive),
        ]
        width = max(len(r[0]) for r in rows)
        for name, secs in rows:
            print(f"{name:<{width}}  {secs:8.3f} s")
        goal = "met" if max(warm, float(fresh_warm)) < 0.5 else "NOT met"
        print(f"warm-open goal (< 0.5 s): {goal}")
        print(f"decode pass ratio naive / dnia: {t_naive / t_dnia:.2f}x")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
