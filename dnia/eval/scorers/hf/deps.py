"""torch and transformers, imported when an ``hf:`` model is first used.

Both are optional (``pip install 'dnia[eval]'``) and slow to import (about
20 s together on a 2-core CPU), so every ``hf:`` module asks for them here,
at the point of use, and a missing one is a one-line :class:`DependencyError`.
"""

from __future__ import annotations

from typing import Any

from dnia.errors import DependencyError


def import_torch() -> Any:
    """The ``torch`` module, or a :class:`DependencyError` saying how to install it."""
    try:
        import torch  # deferred: torch
    except ImportError as exc:
        raise DependencyError(
            "the hf: backend needs torch and transformers: pip install 'dnia[eval]'"
        ) from exc
    return torch


def import_transformers() -> Any:
    """The ``transformers`` module, or a :class:`DependencyError` saying how to install it."""
    try:
        import transformers  # deferred: transformers
    except ImportError as exc:
        raise DependencyError(
            "the hf: backend needs transformers: pip install 'dnia[eval]'"
        ) from exc
    return transformers
