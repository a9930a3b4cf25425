"""``dnia export --format hf``: a folder ready for the Hugging Face Hub.

Layout::

    OUT/README.md                                  dataset card (cards/dataset_card.md)
    OUT/data/<config>/<split>-<i>-of-<n>.parquet

Parquet files per config and split (shards of at most about 500 MB, as
``push_to_hub`` writes them), the audio bytes embedded in the
``clips`` files (``Audio(decode=False)``), the ``datasets`` features (class
labels ``uncertainty`` LU/VU and ``label`` A-E, audio) in each file's schema
metadata, each column's description and unit (:mod:`dnia.schema`) in its
field metadata (``datasets`` drops those when it loads; the card lists
them), and a card whose YAML
``configs:`` block lists the files, so ``datasets.load_dataset(OUT)`` and
``datasets.load_dataset(OUT, "words")`` work without dnia installed.  No
loading script is written (datasets 4+ refuses them), and never a file
named ``dnia.py``.
"""

from __future__ import annotations

import math
import os
from dataclasses import replace
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from dnia.export import card
from dnia.export.built import derived_available, load_built
from dnia.export.folder import ExportResult, check_out, staged_folder
from dnia.loader import prompts_available
from dnia.root import open_root

#: Rows per Parquet row group for tables holding audio (the Hub's viewer reads row groups).
AUDIO_ROW_GROUP = 100


#: Largest Parquet shard written (bytes of Arrow data), as ``push_to_hub``'s default.
MAX_SHARD_BYTES = 500 * 2**20


def data_file(config: str, split: str, index: int = 0, count: int = 1) -> str:
    """Relative path of one shard of one config's split in the export."""
    return f"data/{config}/{split}-{index:05d}-of-{count:05d}.parquet"


def data_pattern(config: str, split: str) -> str:
    """The ``data_files`` pattern of a split in the card (every shard)."""
    return f"data/{config}/{split}-*.parquet"


def shards(table: pa.Table, max_bytes: int | None = None) -> list[pa.Table]:
    """``table`` cut into consecutive row ranges of at most about ``max_bytes`` each.

    ``max_bytes`` defaults to :data:`MAX_SHARD_BYTES`.
    """
    n = max(1, math.ceil(table.nbytes / (max_bytes or MAX_SHARD_BYTES)))
    n = min(n, max(1, table.num_rows))
    step = math.ceil(table.num_rows / n) if table.num_rows else 0
    return [table.slice(i * step, step) for i in range(n)] if step else [table]


def without_empty_splits(built: dict[str, Any]) -> tuple[dict[str, Any], list[str]]:
    """``built`` without its 0-row splits, and configs left with none; notes saying what went.

    ``datasets`` cannot load a Parquet file without rows (``ArrowInvalid:
    BatchSize must be greater than 0``), which a root of new recordings gives
    (no clip is ready for a prompt yet), so such a split is not exported.
    The ``clips`` config is always kept.
    """
    kept: dict[str, Any] = {}
    notes: list[str] = []
    for name, b in built.items():
        splits = {s: t for s, t in b.splits.items() if t.num_rows or name == "clips"}
        empty = [s for s in b.splits if s not in splits]
        if not splits:
            notes.append(f"config {name} left out: it has no rows")
            continue
        if empty:
            notes.append(f"config {name}: split {', '.join(empty)} left out: no rows")
        kept[name] = replace(b, splits=splits)
    return kept, notes


def export_hf(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    force: bool = False,
    votes_path: str | os.PathLike | None = None,
    keep_unheard: bool = False,
    rho: str = "votes",
    modes: list[str] | None = None,
    jobs: int | None = 1,
) -> ExportResult:
    """Write the ``hf`` export of DNIA root ``root`` to ``out``.

    Exports ``clips`` always, ``words``/``segments``/``frames``/``cues`` where
    the root has them, and ``prompts`` (the prompt modes that need no model
    output); a split without rows is left out with a note
    (:func:`without_empty_splits`).

    Parameters
    ----------
    modes:
        Prompt modes of the ``prompts`` config; default those that need no
        model output (``dnia export --modes``).
    votes_path, keep_unheard, rho:
        The votes (a CSV; default the root's own ``votes/``) and the rule
        that makes rho* of them (:mod:`dnia.annotate.evidence`).

    Raises
    ------
    DniaError
        A missing root, a broken annotation, stale derived tables, or an
        ``out`` that may not be written (see :func:`~dnia.export.folder.check_out`).
    """

    rootp = Path(open_root(root).path).resolve()
    outp = check_out(out, rootp, force=force, reads=[votes_path])
    names = ["clips", *derived_available(rootp)]
    if prompts_available():
        names.append("prompts")
    built = load_built(
        rootp,
        names,
        embed_audio=True,
        votes_path=votes_path,
        keep_unheard=keep_unheard,
        rho=rho,
        prompt_modes=modes,
        jobs=jobs,
    )
    built, empty_notes = without_empty_splits(built)
    result = ExportResult(out=outp, format="hf")
    result.notes += empty_notes
    data_files: dict[str, dict[str, str]] = {}
    with staged_folder(outp) as tmp:
        for name, b in built.items():
            data_files[name] = {}
            for split, table in b.splits.items():
                parts = shards(table)
                group = AUDIO_ROW_GROUP if "audio" in table.column_names else None
                for i, part in enumerate(parts):
                    rel = data_file(name, split, i, len(parts))
                    path = tmp / rel
                    path.parent.mkdir(parents=True, exist_ok=True)
                    pq.write_table(part, path, row_group_size=group)
                    result.files.append(rel)
                data_files[name][split] = data_pattern(name, split)
                result.counts[f"{name}/{split}"] = table.num_rows
            result.notes += [text for _, text in b.messages]
        text = card.render(built, data_files, load_path=outp.name)
        (tmp / "README.md").write_text(text, encoding="utf-8")
        result.files.append("README.md")
    return result
