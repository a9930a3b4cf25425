"""Where DNIA data and caches live on a user's machine.

* The data a loader reads: ``data_dir`` if given, else the environment
  variable ``DNIA_DATA_DIR``, else the folder ``dnia download`` fills
  (:func:`download_dir`: ``~/.local/share/dnia/DNIA`` on Linux, the platform's
  user data folder elsewhere, via platformdirs).
* Caches (converted models, evaluation results by default): ``DNIA_CACHE_DIR``,
  else the platform's user cache folder (``~/.cache/dnia`` on Linux).
* The embedded sample: :func:`sample_root`, inside the installed package.
"""

from __future__ import annotations

import os
from pathlib import Path

import platformdirs

ENV_DATA_DIR = "DNIA_DATA_DIR"
ENV_CACHE_DIR = "DNIA_CACHE_DIR"


def download_dir() -> Path:
    """The default root ``dnia download`` fills (it does not create it)."""
    return Path(platformdirs.user_data_dir("dnia", appauthor=False)) / "DNIA"


def cache_dir() -> Path:
    """The toolkit's cache folder (``DNIA_CACHE_DIR`` or the user cache folder)."""
    env = os.environ.get(ENV_CACHE_DIR)
    if env:
        return Path(env)
    return Path(platformdirs.user_cache_dir("dnia", appauthor=False))


def sample_root() -> Path:
    """The embedded sample root that ships inside the package (always present)."""
    return Path(__file__).resolve().parent / "sample"


def data_dir_candidates(data_dir: str | os.PathLike | None = None) -> list[tuple[str, Path]]:
    """Where a loader looks, in order, as ``(how it was chosen, path)`` pairs."""
    if data_dir is not None:
        return [("data_dir", Path(data_dir))]
    out = []
    env = os.environ.get(ENV_DATA_DIR)
    if env:
        out.append((ENV_DATA_DIR, Path(env)))
    out.append(("dnia download", download_dir()))
    return out
