"""torch and transformers, imported when an ``hf:`` model is first used.

Both are optional (``pip install 'dnia[eval]'``) and slow to import (about
20 s together on a 2-core CPU), so every ``hf:`` module asks for them here,
at the point of use, and a missing one is a one-line :class:`DependencyError`.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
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


@contextmanager
def quiet_transformers(what: str = "converting the model (once)") -> Iterator[None]:
    """transformers without its notices, and its GGUF conversion's bar as dnia's progress.

    A new user's first run (an empty model cache) otherwise meets the Llama
    tokenizer's "default legacy behaviour" notice and a tqdm bar that, off a
    terminal, is one line of carriage returns; warnings at ERROR and above
    still show.  The conversion's progress goes through
    :func:`dnia.progress.progress_bar` (a bar on a terminal, lines elsewhere).
    """
    transformers = import_transformers()
    logging = transformers.utils.logging
    level = logging.get_verbosity()
    import transformers.modeling_gguf_pytorch_utils as gguf_utils  # deferred: transformers

    from dnia.progress import progress_bar  # deferred: tqdm

    def bar(iterable: Any, desc: str | None = None, **_: Any) -> Any:
        total = len(iterable) if hasattr(iterable, "__len__") else None
        return progress_bar(iterable, total=total, desc=what, unit="tensor")

    old_bar = gguf_utils.tqdm
    logging.set_verbosity_error()
    gguf_utils.tqdm = bar
    try:
        yield
    finally:
        gguf_utils.tqdm = old_bar
        logging.set_verbosity(level)
