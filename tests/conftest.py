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


@pytest.fixture(autouse=True)
def _verify_verdicts_apart(
    tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch
):
    """Keep the hf: scorer's verify verdicts out of the user's cache folder: in a folder of
    the session's, unless the test points ``DNIA_CACHE_DIR`` somewhere itself."""
    from dnia import paths
    from dnia.eval.scorers.hf import verify_cache

    folder = tmp_path_factory.getbasetemp() / "verify-verdicts"

    def where() -> Path:
        return paths.cache_dir() if os.environ.get(paths.ENV_CACHE_DIR) else folder

    monkeypatch.setattr(verify_cache, "cache_dir", where)
    yield


@pytest.fixture
def private_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    """Point the dnia cache at a fresh folder so a test neither sees nor fills the user's.

    Autouse in the loader and export tests (their conftest.py asks for it).
    """
    cache = tmp_path_factory.mktemp("dnia-cache")
    monkeypatch.setenv("DNIA_CACHE_DIR", str(cache))
    monkeypatch.setenv("HF_DATASETS_CACHE", str(cache / "hf"))
    return cache


@pytest.fixture
def early_copy(early_release: Path, tmp_path: Path) -> Path:
    """A writable copy of the early release (6 rows, 3 real clips)."""
    from tests.loader.derived import copy_root  # deferred: dnia.store, only where it is asked for

    return copy_root(early_release, tmp_path / "early")
