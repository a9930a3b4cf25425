"""``python -m dnia`` runs the CLI, and a type checker reads dnia's own annotations
(``dnia/py.typed``, PEP 561) instead of reporting ``import-untyped``; a user's mypy
sees what ``dnia.load_dataset`` returns: a ``DatasetDict`` without ``split``, a
``Dataset`` with it, their iterable kinds with ``streaming=True``, through overloads
on ``split`` and ``streaming`` (issue 12, item 4)."""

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
    assert "unknown command 'no-such-command'" in bad.stderr


def test_the_package_carries_a_py_typed_marker_the_wheel_ships() -> None:
    assert (PACKAGE / "py.typed").is_file()
    # The wheel is the whole dnia/ folder (hatch ships every file git does not ignore).
    wheel = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["hatch"]["build"]
    assert wheel["targets"]["wheel"]["packages"] == ["dnia"]
    ignored = subprocess.run(
        ["git", "check-ignore", "-q", "dnia/py.typed"], cwd=REPO, capture_output=True
    )
    assert ignored.returncode == 1  # 1: not ignored


def run_mypy(tmp_path: Path, script: str, config: str | None = None) -> str:
    """Run mypy on ``script`` as a user's file in ``tmp_path`` and return what it printed.

    It runs outside the repository, so mypy finds dnia as an installed package, as a
    user's does.
    """
    pytest.importorskip("mypy", reason="mypy is in the dev extra: pip install -e '.[dev]'")
    (tmp_path / "user.py").write_text(textwrap.dedent(script))
    options = []
    if config is not None:
        (tmp_path / "mypy.ini").write_text(config)
        options = ["--config-file", "mypy.ini"]
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            *options,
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
    return proc.stdout + proc.stderr + f"\n(mypy exit {proc.returncode})"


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
    out = run_mypy(tmp_path, USER_SCRIPT)
    assert "import-untyped" not in out, out
    assert "missing library stubs or py.typed marker" not in out, out
    # dnia's annotations are read: the one wrong assignment is caught, nothing else.
    errors = [line for line in out.splitlines() if ": error:" in line]
    assert len(errors) == 1, out
    assert errors[0].startswith("user.py:6: error: Incompatible types in assignment"), out
    assert '"str"' in errors[0] and "[assignment]" in errors[0], out
    assert out.endswith("(mypy exit 1)"), out


LOAD_DATASET_SCRIPT = """\
import dnia
from datasets import Dataset, DatasetDict

dd = dnia.load_dataset("dnia-sample")
reveal_type(dd)
ds = dnia.load_dataset("dnia-sample", "words", split="train")
reveal_type(ds)
reveal_type(dnia.load_dataset("dnia-sample", split="train", streaming=True))
reveal_type(dnia.load_dataset(name="frames", streaming=True))
rows: int = dd["train"].num_rows
wrong: DatasetDict = dnia.load_dataset("dnia-sample", split="test")
"""

#: datasets ships no py.typed: a user who wants its types follows it (and nothing it imports,
#: which keeps the check to seconds).
MYPY_INI = """\
[mypy]
follow_imports = skip

[mypy-dnia,dnia.*]
follow_imports = normal

[mypy-datasets,datasets.*]
follow_imports = normal
follow_untyped_imports = True
ignore_errors = True
"""


@pytest.mark.slow
def test_mypy_sees_the_overloads_of_load_dataset(tmp_path: Path) -> None:
    out = run_mypy(tmp_path, LOAD_DATASET_SCRIPT, MYPY_INI)
    revealed = [
        line.split("Revealed type is ")[1] for line in out.splitlines() if "Revealed" in line
    ]
    assert revealed == [
        '"datasets.dataset_dict.DatasetDict"',
        '"datasets.arrow_dataset.Dataset"',
        '"datasets.iterable_dataset.IterableDataset"',
        '"datasets.dataset_dict.IterableDatasetDict"',
    ], out
    errors = [line for line in out.splitlines() if ": error:" in line]
    assert len(errors) == 1, out
    assert errors[0].startswith("user.py:11: error: Incompatible types in assignment"), out
    assert '"Dataset"' in errors[0] and '"DatasetDict"' in errors[0], out
