"""The tables an export writes: the loader's built configs of a root, and helpers over them.

Every format builds the configs it exports with :func:`load_built` (what
:func:`dnia.load_dataset` caches, reusing the loader's remembered audio
facts), so an export holds exactly the tables ``load_dataset`` returns.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia.loader import build_config
from dnia.loader.cache import _root_cache
from dnia.paths import cache_dir
from dnia.root import Root
from dnia.vocabulary import UNCERTAINTY_TYPES


def derived_available(root: Path) -> list[str]:
    """The derived configs (words, segments, frames, cues) whose table exists in ``root``."""
    r = Root(Path(root))
    return [n for n in ("words", "segments", "frames", "cues") if r.derived(n).is_file()]


def cache_for(root: Path) -> Path:
    """The loader's per-root cache folder (its remembered audio facts are reused)."""
    return _root_cache(cache_dir() / "datasets", Path(root).resolve())


def load_built(
    root: Path,
    names: Sequence[str],
    *,
    embed_audio: bool = False,
    votes_path: str | os.PathLike | None = None,
    keep_unheard: bool = False,
    rho: str = "votes",
    prompt_modes: Sequence[str] | None = None,
    jobs: int | None = 1,
) -> dict[str, Any]:
    """Build each config of ``names`` (see :func:`dnia.loader.build_config`), by name.

    Votes cast before the clip could have been heard are left out unless
    ``keep_unheard``; each built config's messages say how many votes were
    left out, and why (unheard, cast on other options, set aside).
    """
    cache = cache_for(root)
    out = {}
    for name in names:
        out[name] = build_config(
            root,
            name,
            embed_audio=embed_audio and name == "clips",
            votes_path=votes_path,
            keep_unheard=keep_unheard,
            rho=rho,
            prompt_modes=prompt_modes,
            jobs=jobs,
            cache=cache,
        )
    return out


def concat_splits(built: Any) -> pa.Table:
    """All splits of a built config as one table, in split order."""
    tables = list(built.splits.values())
    return pa.concat_tables(tables) if len(tables) > 1 else tables[0]


def uncertainty_names(values: Sequence[int | None]) -> list[str | None]:
    """Class indices of the ``uncertainty`` column back to ``"LU"`` / ``"VU"``."""
    return [None if v is None else UNCERTAINTY_TYPES[v] for v in values]


def by_clip(table: pa.Table, column: str) -> Mapping[str, Any]:
    """``clip_id -> value`` of one column of a one-row-per-clip table."""
    return dict(zip(table.column("clip_id").to_pylist(), table.column(column).to_pylist()))
