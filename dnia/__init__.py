"""dnia: a toolkit for DNIA (Disfluent Navigational Instruction Audio).

DNIA holds 500 spoken navigation instructions, each tagged LU (language
uncertainty) or VU (vocal-tone uncertainty), with five next-step options A-E
and a human-chosen label ("Beyond Text", TMLR 2024).

The top level stays light: importing :mod:`dnia` does not import torch,
transformers or whisperx.  ``load_dataset`` and ``list_configs`` are resolved
lazily from :mod:`dnia.loader`, ``decide`` and ``Decider`` (the whole method
on one recording) from :mod:`dnia.decision`.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:  # resolved lazily at run time (__getattr__), typed for a type checker
    from dnia.decision import Decider, decide
    from dnia.loader import list_configs, load_dataset

__version__ = "0.1.0"

__all__ = ["Decider", "__version__", "decide", "list_configs", "load_dataset"]


def __getattr__(name: str) -> Any:
    if name in ("load_dataset", "list_configs"):
        from dnia import loader  # deferred: numpy and pyarrow, so `import dnia` stays light

        return getattr(loader, name)
    if name in ("decide", "Decider"):
        from dnia import decision  # deferred: numpy, and the models on first use

        return getattr(decision, name)
    raise AttributeError(f"module 'dnia' has no attribute {name!r}")
