"""``python -m dnia`` runs the CLI, and a type checker reads dnia's own annotations
(``dnia/py.typed``, PEP 561) instead of reporting ``import-untyped`` (issue 12, item 4)."""

from __future__ import annotations

import subprocess
import sys
import textwrap
import tomllib
from pathlib import Path

import pytest

import dnia
from tests.synth import REPO

PACKAGE = Path(dnia.__file__).resolve().parent


def test_python_dash_m_dnia_is_the_cli(tmp_path: Path) -> None:
    ok = subprocess.run(
        [sys.executable, "-m", "dnia", "--version"], cwd=tmp_path, capture_output=True, text=True
    )
    assert ok.returncode == 0, ok.stderr
    assert dnia.__version__ in ok.stdout
    helped = subprocess.run(
        [sys.executable, "-m", "dnia", "--help"], cwd=tmp_path, capture_output=True, text=True
    )
    assert helped.returncode == 0, helped.stderr
    assert helped.stdout.startswith("Usage: python -m dnia ")
    assert "precompute-cues" in helped.stdout
    bad = subprocess.run(
        [sys.executable, "-m", "dnia", "no-such-command"],
        cwd=tmp_path,
        capture_output=True,
        text=True,
    )
    assert bad.returncode == 2
    assert "No such command 'no-such-command'" in bad.stderr


def test_the_package_carries_a_py_typed_marker_the_wheel_ships() -> None:
    assert (PACKAGE / "py.typed").is_file()
    # The wheel is the whole dnia/ folder (hatch ships every file git does not ignore).
    wheel = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["hatch"]["build"]
    assert wheel["targets"]["wheel"]["packages"] == ["dnia"]
    ignored = subprocess.run(
        ["git", "check-ignore", "-q", "dnia/py.typed"], cwd=REPO, capture_output=True
    )
    assert ignored.returncode == 1  # 1: not ignored


USER_SCRIPT = """\
import dnia
import dnia.audio
from dnia.errors import DniaError

version: str = dnia.__version__
wrong: int = dnia.__version__
configs = dnia.list_configs()
ds = dnia.load_dataset("dnia-sample", split="train")
row = dnia.audio.decode(ds[0])
try:
    pass
except DniaError as exc:
    code: int = exc.exit_code
"""


@pytest.mark.slow
def test_mypy_checks_a_user_script_against_dnias_annotations(tmp_path: Path) -> None:
    pytest.importorskip("mypy", reason="mypy is in the dev extra: pip install -e '.[dev]'")
    script = tmp_path / "user.py"
    script.write_text(textwrap.dedent(USER_SCRIPT))
    # Run outside the repository, so mypy finds dnia as an installed package, as a user's does.
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            "--no-incremental",
            "--cache-dir",
            str(tmp_path / "mypy-cache"),
            "--show-error-codes",
            "--no-color-output",
            "--no-error-summary",
            "user.py",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=600,
    )
    out = proc.stdout + proc.stderr
    assert "import-untyped" not in out, out
    assert "missing library stubs or py.typed marker" not in out, out
    # dnia's annotations are read: the one wrong assignment is caught, nothing else.
    errors = [line for line in out.splitlines() if ": error:" in line]
    assert len(errors) == 1, out
    assert errors[0].startswith("user.py:6: error: Incompatible types in assignment"), out
    assert '"str"' in errors[0] and "[assignment]" in errors[0], out
    assert proc.returncode == 1, out
