"""A root of many clips made of a few real ones repeated (for the cluster tests and bench),
and the environment a user's ``dask worker`` is started with."""

from __future__ import annotations

import csv
import shlex
import shutil
import subprocess
import sys
from collections.abc import Mapping
from pathlib import Path


def start_dask_worker(target: list[str], env: Mapping[str, str]) -> subprocess.Popen[bytes]:
    """``dask worker TARGET`` (a nanny process and its worker process, as a user's job script
    starts it), one thread, on 127.0.0.1; ``target`` is the scheduler's address or
    ``["--scheduler-file", PATH]``."""
    return subprocess.Popen(
        [sys.executable, "-m", "distributed.cli.dask_worker", *target,
         "--nthreads", "1", "--host", "127.0.0.1", "--no-dashboard"],
        env=dict(env), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )  # fmt: skip


def fix_env(fix: str) -> dict[str, str]:
    """The variables of :func:`dnia.cluster.nanny_fix`'s ``A=1 B='{...}'`` line, as a job
    script sets them."""
    return dict(word.split("=", 1) for word in shlex.split(fix))


def repeated_root(source: Path, dest: Path, n_clips: int) -> Path:
    """``dest``: ``n_clips`` clips, the clips of ``source`` that have audio, repeated.

    Each copy gets a new name (``LU_001.wav`` -> ``LU_001_r0002.wav``) and its
    own annotation row (the source row, renamed); nothing else of ``source``
    is copied (no derived tables).
    """
    with (source / "annotation.csv").open(newline="", encoding="utf-8") as fh:
        reader = csv.DictReader(fh)
        fields = list(reader.fieldnames or [])
        rows = [r for r in reader if (source / "audio" / r["audio_name"]).is_file()]
    (dest / "audio").mkdir(parents=True)
    out = []
    for i in range(n_clips):
        row = dict(rows[i % len(rows)])
        stem, suffix = row["audio_name"].rsplit(".", 1)
        name = f"{stem}_r{i:04d}.{suffix}"
        shutil.copyfile(source / "audio" / row["audio_name"], dest / "audio" / name)
        out.append({**row, "audio_name": name})
    with (dest / "annotation.csv").open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=fields)
        writer.writeheader()
        writer.writerows(out)
    return dest
