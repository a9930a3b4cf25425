"""``dnia export``: DNIA for other tools, one module per format.

=========  ===============================================================
``hf``     :mod:`dnia.export.hf`: Parquet per config and split + dataset card
``jsonl``  :mod:`dnia.export.jsonl`: the flat tables as JSON Lines (:mod:`dnia.export.flat`)
``lm-eval`` :mod:`dnia.export.lmeval`: an lm-evaluation-harness task folder
``lhotse`` :mod:`dnia.export.lhotse_manifests`: recordings + supervisions
``csv``    :mod:`dnia.export.csv_tables`: the same flat tables as CSV
=========  ===============================================================

Every format reads the tables :func:`dnia.loader.build_config` builds (the
ones ``load_dataset`` returns) and writes its folder atomically
(:mod:`dnia.export.common`), never over anything the root holds.
"""

from __future__ import annotations

import importlib
import os
from typing import Any

from dnia.errors import DniaError

#: Format name -> (module, function).
FORMATS: dict[str, tuple[str, str]] = {
    "hf": ("dnia.export.hf", "export_hf"),
    "jsonl": ("dnia.export.jsonl", "export_jsonl"),
    "lm-eval": ("dnia.export.lmeval", "export_lmeval"),
    "lhotse": ("dnia.export.lhotse_manifests", "export_lhotse"),
    "csv": ("dnia.export.csv_tables", "export_csv"),
}


def export(root: str | os.PathLike, fmt: str, out: str | os.PathLike, **options: Any) -> Any:
    """Export the DNIA root ``root`` as ``fmt`` into the folder ``out``.

    Returns the :class:`~dnia.export.common.ExportResult`; ``options`` go to
    the format's function (``force``, ``jobs``, ``votes_path`` for all).
    """
    if fmt not in FORMATS:
        raise DniaError(f"unknown export format {fmt!r}; expected one of {', '.join(FORMATS)}")
    module, func = FORMATS[fmt]
    from dnia.lock import lock_if_inside

    # An export into a new folder inside the root writes into the root: hold its lock.
    with lock_if_inside(out, [root], f"export --format {fmt}"):
        return getattr(importlib.import_module(module), func)(root, out, **options)
