"""The ``hf:`` scorer's verify verdict, kept on disk per model and software.

``verify`` (:class:`dnia.eval.scorers.hf.scorer.HfScorer`) scores the first
items of a scorer's first call by the fast path and by a plain full forward
pass and compares them.  The verdict depends on the model and the code that
runs it, not on the prompts' content, so it is kept in
``dnia.paths.cache_dir() / "verify"`` as one small JSON file per key:

* the weights' revision (:func:`dnia.eval.scorers.hf.models.resolve`: the
  GGUF's sha256, a Hub snapshot's commit, a folder's fingerprint),
* the dtype, the device type and the attention kernel asked for,
* the versions of dnia, torch and transformers,
* the tolerance the verdict was reached with.

A second process scoring with the same model on the same software reads the
verdict and runs no verify pass; any change of a key runs it again.  A file
that cannot be read, is not JSON, or does not hold exactly the key asked for
and a true/false verdict is ignored (the verify pass runs and the file is
written anew), never trusted.  A scorer without a revision (a model object
handed over as it is) is never cached: nothing identifies its weights.
Writing is atomic; a cache folder that cannot be written costs only the
saving (a warning, the verdict kept in memory).
"""

from __future__ import annotations

import hashlib
import json
import logging
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import dnia
from dnia.eval.scorers.hf.deps import import_torch
from dnia.fsutil import atomic_write_text
from dnia.paths import cache_dir

log = logging.getLogger("dnia.eval.scorers.hf.scorer")

#: The folder under ``dnia.paths.cache_dir()`` that holds the verdicts.
VERIFY_SUBDIR = "verify"


def _version(package: str) -> str:
    try:
        return version(package)
    except PackageNotFoundError:
        return "absent"


def verdict_key(
    *, revision: str, dtype: str, device: str, attn_implementation: str | None, tolerance: float
) -> dict[str, Any] | None:
    """What a verdict holds for (module docstring); ``None`` where ``revision`` is empty."""
    if not revision:
        return None
    return {
        "revision": revision,
        "dtype": dtype,
        "device": device,
        "attn_implementation": attn_implementation or "",
        "tolerance": tolerance,
        "dnia": dnia.__version__,
        "torch": str(import_torch().__version__),
        "transformers": _version("transformers"),
    }


def verdict_path(key: dict[str, Any]) -> Path:
    """The file of ``key``'s verdict: its canonical JSON's sha256, under the cache folder."""
    digest = hashlib.sha256(json.dumps(key, sort_keys=True).encode()).hexdigest()
    return cache_dir() / VERIFY_SUBDIR / f"{digest[:32]}.json"


def read_verdict(key: dict[str, Any] | None) -> bool | None:
    """The kept verdict of ``key`` (True: the fast path agreed), or ``None`` where there is
    none to trust (no key, no file, a file unreadable, not JSON or not for this key)."""
    if key is None:
        return None
    path = verdict_path(key)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        return None
    except (OSError, UnicodeDecodeError, ValueError) as exc:
        log.info("ignoring the unreadable verify verdict %s: %s", path, exc)
        return None
    if not isinstance(data, dict) or data.get("key") != key or type(data.get("fast")) is not bool:
        log.info("ignoring the verify verdict %s: not one for this model and software", path)
        return None
    return data["fast"]


def write_verdict(key: dict[str, Any] | None, fast: bool, max_diff: float) -> None:
    """Keep ``key``'s verdict (``max_diff``: the largest |d log-prob| seen); nothing without a key."""
    if key is None:
        return
    path = verdict_path(key)
    text = json.dumps({"key": key, "fast": bool(fast), "max_diff": max_diff}, indent=1) + "\n"
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write_text(path, text)
    except OSError as exc:
        log.warning(
            "cannot keep the verify verdict in %s (%s); verifying again next time", path, exc
        )
