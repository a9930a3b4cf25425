"""Fixtures of the loader tests: a private dnia cache per test and a copy of the early release."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.loader.derived import copy_root


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    """Point the dnia cache at a fresh folder so tests neither see nor fill the user's."""
    cache = tmp_path_factory.mktemp("dnia-cache")
    monkeypatch.setenv("DNIA_CACHE_DIR", str(cache))
    monkeypatch.setenv("HF_DATASETS_CACHE", str(cache / "hf"))
    return cache


@pytest.fixture
def early_copy(early_release: Path, tmp_path: Path) -> Path:
    """A writable copy of the early release (6 rows, 3 real clips)."""
    return copy_root(early_release, tmp_path / "early")
