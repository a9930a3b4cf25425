"""Helpers for the safety tests: a copy of the sample root, its bytes, the CLI in a subprocess."""

from __future__ import annotations

import csv
import io
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from dnia.paths import sample_root


def copy_sample(dest: Path, *, clips: int | None = None) -> Path:
    """A copy of the embedded sample root at ``dest`` (the first ``clips`` rows only, if given)."""
    shutil.copytree(sample_root(), dest)
    if clips is not None:
        # Rows hold quoted newlines: cut by parsed records, not by lines.
        text = (dest / "annotation.csv").read_text(encoding="utf-8")
        records = list(csv.reader(io.StringIO(text)))
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows(records[: clips + 1])
        (dest / "annotation.csv").write_text(buf.getvalue(), encoding="utf-8")
    return dest


def tree(folder: Path) -> dict[str, bytes | str]:
    """Every entry under ``folder``: file bytes, or ``"<dir>"``/``"-> target"`` for others."""
    out: dict[str, bytes | str] = {}
    for p in sorted(folder.rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = f"-> {os.readlink(p)}"
        elif p.is_dir():
            out[rel] = "<dir>"
        else:
            out[rel] = p.read_bytes()
    return out


def dnia(
    *args: str, cwd: Path | None = None, timeout: float = 300, **kw
) -> subprocess.CompletedProcess:
    """Run ``python -m dnia.cli ARGS`` and capture its output."""
    return subprocess.run(
        [sys.executable, "-m", "dnia.cli", *args],
        capture_output=True,
        text=True,
        cwd=cwd,
        timeout=timeout,
        **kw,
    )


def one_line_error(proc: subprocess.CompletedProcess, *needles: str, code: int = 2) -> str:
    """Assert exit ``code``, one ``dnia: error:`` line on stderr holding ``needles``, no traceback."""
    assert proc.returncode == code, (proc.returncode, proc.stdout, proc.stderr)
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dnia: error: "), proc.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


@pytest.fixture
def root(tmp_path: Path) -> Path:
    """A copy of the sample root (10 clips with derived tables)."""
    return copy_sample(tmp_path / "ROOT")
