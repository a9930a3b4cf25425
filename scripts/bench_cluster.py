"""``precompute-cues`` on the process pool and on a Dask cluster, on one machine, side by side.

    .venv/bin/python scripts/bench_cluster.py [--clips 200] [--workers 2]

The embedded sample's 10 clips are repeated into a temporary root of
``--clips`` clips (``LU_001_r0000.wav``, ...; one annotation row each), and
``dnia precompute-cues`` runs on a fresh copy of it three times, each a
command of its own (process start, model loads and, for the cluster, the
``LocalCluster``'s start included): ``-j 1``, ``-j N`` and ``--scheduler
local:N`` (N = ``--workers``).  The tables of the three runs are checked
equal (``pyarrow.Table.equals``).

Printed: per run the wall seconds and seconds per clip; the cluster path's
overhead per clip against ``-j N`` ((wall of local:N - wall of -j N) /
clips); and last the ratio of ``local:N`` to ``-j N`` wall time.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from dnia.cues.pipeline import TABLES  # noqa: E402
from dnia.paths import sample_root  # noqa: E402
from dnia.store import read_table  # noqa: E402
from tests.cluster.roots import repeated_root  # noqa: E402


def _run(root: Path, *args: str) -> float:
    """Wall seconds of ``dnia precompute-cues ROOT ARGS`` in a process of its own."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "dnia", "precompute-cues", str(root), *args],
        check=True,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - start


def _equal(a: Path, b: Path) -> bool:
    """Whether the four cue tables of roots ``a`` and ``b`` hold the same rows."""
    for name in TABLES:
        x, _ = read_table(a / "derived" / f"{name}.parquet", name)
        y, _ = read_table(b / "derived" / f"{name}.parquet", name)
        if not x.equals(y):
            return False
    return True


def main() -> None:
    """Run the three configurations and print their times."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=200, help="clips in the root (default 200)")
    ap.add_argument("--workers", type=int, default=2, help="N of -j N and local:N (default 2)")
    args = ap.parse_args()
    n, w = args.clips, args.workers
    runs = {
        "-j 1": ["-j", "1"],
        f"-j {w}": ["-j", str(w)],
        f"local:{w}": ["--scheduler", f"local:{w}"],
    }
    with tempfile.TemporaryDirectory(prefix="dnia-bench-cluster-") as tmp:
        walls: dict[str, float] = {}
        roots: dict[str, Path] = {}
        for i, (label, flags) in enumerate(runs.items()):
            roots[label] = repeated_root(sample_root(), Path(tmp) / f"root{i}", n)
            walls[label] = _run(roots[label], *flags)
            print(f"{label:>10}: {walls[label]:7.1f} s wall, {walls[label] / n:.3f} s per clip")
        same = all(_equal(roots["-j 1"], r) for r in roots.values())
    print(f"clips: {n} (the sample's 10 repeated); cpu cores: {os.cpu_count()}")
    print(f"tables equal across the three runs: {same}")
    pool, cluster = walls[f"-j {w}"], walls[f"local:{w}"]
    print(f"cluster overhead per clip against -j {w}: {(cluster - pool) / n * 1000:+.0f} ms")
    print(f"local:{w} / -j {w} wall time: {cluster / pool:.2f}")


if __name__ == "__main__":
    main()
