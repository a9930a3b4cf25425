"""From the repository root, where the package folder ``./dnia`` shadows the name for
``datasets``, ``dnia.load_dataset("dnia")`` still reads the release (issue 12, item 3)."""

from __future__ import annotations

from pathlib import Path

import pytest

from dnia import load_dataset
from dnia.paths import sample_root
from tests.loader.derived import copy_root
from tests.synth import REPO


@pytest.fixture
def sample_copy(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """A copy of the sample, named by ``DNIA_DATA_DIR``, with the repository root as cwd."""
    root = copy_root(sample_root(), tmp_path / "release")
    monkeypatch.setenv("DNIA_DATA_DIR", str(root))
    monkeypatch.chdir(REPO)
    assert (Path.cwd() / "dnia" / "__init__.py").is_file()  # the shadowing folder is there
    return root


def test_dnia_load_dataset_from_the_repository_root_reads_dnia_data_dir(sample_copy: Path) -> None:
    ds = load_dataset("dnia")
    train = ds["train"]
    assert train.num_rows == 10
    assert {Path(p["path"]).parent for p in train["audio"]} == {(sample_copy / "audio").resolve()}
    words = load_dataset("dnia", "words", split="train")
    assert words.num_rows > 0


def test_plain_datasets_load_dataset_there_reads_the_package_folder(sample_copy: Path) -> None:
    """What the README warns about: ``datasets`` takes ``./dnia`` for a data folder."""
    import datasets
    from datasets.exceptions import DataFilesNotFoundError

    with pytest.raises(DataFilesNotFoundError, match=r"No \(supported\) data files found in dnia"):
        datasets.load_dataset("dnia")
