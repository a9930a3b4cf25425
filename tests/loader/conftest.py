"""Fixtures of the loader tests: a private dnia cache per test (``private_cache``, tests/conftest.py)."""

from __future__ import annotations

from pathlib import Path

import pytest


@pytest.fixture(autouse=True)
def _private_cache(private_cache: Path) -> Path:
    """Every test here runs with a private dnia cache."""
    return private_cache
