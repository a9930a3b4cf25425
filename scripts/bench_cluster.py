"""``precompute-cues`` and ``transcribe`` on the process pool and on a Dask cluster, side by side.

    .venv/bin/python scripts/bench_cluster.py [--clips 200] [--workers 2]
        [--commands precompute-cues,transcribe]

The embedded sample's 10 clips with audio are repeated into a temporary
root of ``--clips`` clips (``LU_001_r0000.wav``, ...; one annotation row
each: the sample's clips, not new recordings), and each command runs on a
fresh copy of it three times, each a process of its own (process start,
model loads and, for the cluster, the ``LocalCluster``'s start included):
``-j 1``, ``-j N`` and ``--scheduler local:N`` (N = ``--workers``).
``transcribe`` uses tiny.en (``--model tiny.en``, the offline copy).  The
tables of the three runs of a command are checked equal
(``pyarrow.Table.equals``).

Printed: per command and run the wall seconds and seconds per clip; then,
per command, the cluster path's overhead per clip against ``-j N`` ((wall
of local:N - wall of -j N) / clips) and, last, the ratio of ``local:N`` to
``-j N`` wall time.
"""

from __future__ import annotations

import argparse
import os
import platform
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

#: Per command: the tables it writes and the flags every run of it gets.
COMMANDS: dict[str, tuple[tuple[str, ...], list[str]]] = {
    "precompute-cues": (TABLES, []),
    "transcribe": (("transcripts",), ["--model", "tiny.en"]),
}


def _run(command: str, root: Path, *args: str) -> float:
    """Wall seconds of ``dnia COMMAND ROOT ARGS`` in a process of its own."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    start = time.perf_counter()
    subprocess.run(
        [sys.executable, "-m", "dnia", command, str(root), "--no-progress", *args],
        check=True,
        env=env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
    return time.perf_counter() - start


def _equal(a: Path, b: Path, tables: tuple[str, ...]) -> bool:
    """Whether ``tables`` of roots ``a`` and ``b`` hold the same rows."""
    for name in tables:
        x, _ = read_table(a / "derived" / f"{name}.parquet", name)
        y, _ = read_table(b / "derived" / f"{name}.parquet", name)
        if not x.equals(y):
            return False
    return True


def _bench(command: str, n: int, w: int, tmp: Path) -> dict[str, float]:
    """Wall seconds of the three runs of ``command`` on ``n`` clips; prints a row each."""
    tables, flags = COMMANDS[command]
    runs = {
        "-j 1": ["-j", "1"],
        f"-j {w}": ["-j", str(w)],
        f"local:{w}": ["--scheduler", f"local:{w}"],
    }
    walls: dict[str, float] = {}
    roots: dict[str, Path] = {}
    for i, (label, run_flags) in enumerate(runs.items()):
        roots[label] = repeated_root(sample_root(), tmp / f"{command}-{i}", n)
        walls[label] = _run(command, roots[label], *flags, *run_flags)
        print(
            f"{command:>16} {label:>8}: {walls[label]:7.1f} s wall, "
            f"{walls[label] / n:.3f} s per clip",
            flush=True,
        )
    same = all(_equal(roots["-j 1"], r, tables) for r in roots.values())
    print(f"{command:>16}: tables equal across the three runs: {same}", flush=True)
    return walls


def main() -> None:
    """Run the configurations of each command and print their times."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--clips", type=int, default=200, help="clips in the root (default 200)")
    ap.add_argument("--workers", type=int, default=2, help="N of -j N and local:N (default 2)")
    ap.add_argument(
        "--commands",
        default=",".join(COMMANDS),
        help=f"comma-separated, of {', '.join(COMMANDS)} (default both)",
    )
    args = ap.parse_args()
    n, w = args.clips, args.workers
    commands = [c.strip() for c in args.commands.split(",") if c.strip()]
    unknown = [c for c in commands if c not in COMMANDS]
    if unknown:
        ap.error(f"--commands: unknown {', '.join(unknown)}")
    print(
        f"clips: {n} (the sample's 10 with audio, repeated); cpu cores: {os.cpu_count()}; "
        f"{platform.processor() or platform.machine()}; {time.strftime('%Y-%m-%d')}",
        flush=True,
    )
    with tempfile.TemporaryDirectory(prefix="dnia-bench-cluster-") as tmp:
        walls = {c: _bench(c, n, w, Path(tmp)) for c in commands}
    for command, wall in walls.items():
        pool, cluster = wall[f"-j {w}"], wall[f"local:{w}"]
        print(
            f"{command}: cluster overhead per clip against -j {w}: "
            f"{(cluster - pool) / n * 1000:+.0f} ms"
        )
    for command, wall in walls.items():
        pool, cluster = wall[f"-j {w}"], wall[f"local:{w}"]
        print(f"{command}: local:{w} / -j {w} wall time: {cluster / pool:.2f}")


if __name__ == "__main__":
    main()
