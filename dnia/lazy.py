"""Public names of a package imported from their modules on first use (PEP 562).

A package whose modules load numpy or pyarrow lists its public names here, so
that ``import dnia.cues`` (which the prompts need for the cue kinds) or
``dnia precompute-cues --help`` loads none of them until a name is used::

    _NAMES = {"dnia.cues.clip": ("ClipCues", "clip_cues"), ...}
    _EXPORTS = LazyExports(__name__, _NAMES)
    __getattr__ = _EXPORTS.getattr
    __dir__ = _EXPORTS.dir

Type checkers see the same names through imports under ``TYPE_CHECKING``.

The tables of backends, formats and commands (``ALIGNER_TABLE``,
``FORMATS``, ``SCORERS``, ``COMMANDS``) name what they run as
``"module:attr"`` strings, resolved by :func:`load_target` only when used;
:func:`unknown_name` is their one message for a name no table has, with a
"did you mean" hint (as lm-eval's registry gives).
"""

from __future__ import annotations

import difflib
import importlib
import sys
from collections.abc import Iterable, Mapping, Sequence
from typing import Any


class LazyExports:
    """The module-level ``__getattr__`` and ``__dir__`` of a package with lazy names.

    Parameters
    ----------
    package:
        The package's ``__name__``.
    names:
        Its public names, by the module that defines them.
    """

    def __init__(self, package: str, names: Mapping[str, Sequence[str]]) -> None:
        self.package = package
        self.module_of: dict[str, str] = {n: module for module, ns in names.items() for n in ns}

    def getattr(self, name: str) -> Any:
        """The value of ``name``, imported from its module and kept in the package."""
        module = self.module_of.get(name)
        if module is None:
            raise AttributeError(f"module {self.package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module), name)
        setattr(sys.modules[self.package], name, value)
        return value

    def dir(self) -> list[str]:
        """The package's names, loaded or not."""
        return sorted(set(vars(sys.modules[self.package])) | set(self.module_of))


def load_target(target: str) -> Any:
    """The object ``"module:attr"`` names (``attr`` may be dotted: ``Class.factory``).

    Raises
    ------
    ValueError
        For a string without ``module:attr`` (a table's mistake, not a user's).
    """
    module, sep, attr = target.partition(":")
    if not (sep and module and attr):
        raise ValueError(f"{target!r}: expected 'module:attr'")
    obj: Any = importlib.import_module(module)
    for part in attr.split("."):
        obj = getattr(obj, part)
    return obj


def unknown_name(what: str, name: str, known: Iterable[str]) -> str:
    """One line for a ``name`` no table has: ``unknown aligner 'whisperz'; did you mean
    'whisperx'? expected one of whisperx, faster-whisper, ...``."""
    known = list(known)
    close = difflib.get_close_matches(name, known, n=1, cutoff=0.6)
    hint = f"; did you mean {close[0]!r}?" if close else ";"
    return f"unknown {what} {name!r}{hint} expected one of {', '.join(known)}"
