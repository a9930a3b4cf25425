"""A user's mypy sees what ``dnia.load_dataset`` returns (issue 12, item 4): a
``DatasetDict`` without ``split``, a ``Dataset`` with it, their iterable kinds with
``streaming=True``, through overloads on ``split`` and ``streaming``."""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

USER_SCRIPT = """\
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
    pytest.importorskip("mypy", reason="mypy is in the dev extra: pip install -e '.[dev]'")
    (tmp_path / "user.py").write_text(textwrap.dedent(USER_SCRIPT))
    (tmp_path / "mypy.ini").write_text(MYPY_INI)
    proc = subprocess.run(
        [
            sys.executable,
            "-m",
            "mypy",
            "--config-file",
            "mypy.ini",
            "--no-incremental",
            "--cache-dir",
            str(tmp_path / "mypy-cache"),
            "--show-error-codes",
            "--no-color-output",
            "--no-error-summary",
            "user.py",
        ],
        cwd=tmp_path,  # outside the repository: dnia is found as an installed package
        capture_output=True,
        text=True,
        timeout=600,
    )
    out = proc.stdout + proc.stderr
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
