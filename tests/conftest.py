"""Shared fixtures.  Real release files come from ``../shared/dnia`` and tests
that need them skip with a reason where that folder is absent (a user's clone)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

from tests.synth import SHARED_DNIA

# Keep BLAS and torch from oversubscribing the two cores CI has.
os.environ.setdefault("OMP_NUM_THREADS", "2")
os.environ.setdefault("TOKENIZERS_PARALLELISM", "false")
# Nothing in the tests may reach the network: the hubs are not reachable here.
os.environ.setdefault("HF_HUB_OFFLINE", "1")
os.environ.setdefault("HF_DATASETS_OFFLINE", "1")
os.environ.setdefault("TRANSFORMERS_OFFLINE", "1")


@pytest.fixture(scope="session")
def shared_dnia() -> Path:
    """``../shared/dnia`` (the real release files), or skip."""
    if not (SHARED_DNIA / "annotation.csv").is_file():
        pytest.skip(f"real DNIA release files not found at {SHARED_DNIA} (a fresh clone has none)")
    return SHARED_DNIA


@pytest.fixture(scope="session")
def early_release(shared_dnia: Path) -> Path:
    """``../shared/dnia/early``: 6 annotation rows, 3 real clips."""
    root = shared_dnia / "early"
    if not (root / "audio").is_dir():
        pytest.skip(f"early release clips not found at {root}/audio")
    return root


@pytest.fixture(autouse=True)
def _isolated_user_dirs(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    """Point the user data folder at a temporary one so no test sees the developer's data."""
    home = tmp_path_factory.mktemp("xdg")
    monkeypatch.setenv("XDG_DATA_HOME", str(home / "data"))
    monkeypatch.delenv("DNIA_DATA_DIR", raising=False)
    yield
