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
(:mod:`dnia.export.folder`), never over anything the root holds.

To add a format: write ``export_<name>(root, out, *, force, votes_path, keep_unheard, jobs,
...)`` in a new module of this package, returning an
:class:`~dnia.export.folder.ExportResult` and writing through
:func:`~dnia.export.folder.staged_folder`; then add one :class:`ExportFormat`
to :data:`FORMATS` ("module:function", the CLI options it takes, its help
lines).  ``dnia export --format`` and its help follow the table.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from dnia.errors import DniaError
from dnia.lazy import load_target, unknown_name
from dnia.lock import lock_if_inside


@dataclass(frozen=True)
class ExportFormat:
    """One export format: where its function is, what it takes, how ``dnia export -h`` tells it.

    Attributes
    ----------
    target:
        ``"module:function"``, imported only when the format is written.
    options:
        The ``dnia export`` options the function takes as keywords besides
        ``force``, ``votes_path``, ``keep_unheard`` and ``jobs`` (every format takes those):
        ``audio``, ``modes``, ``split``, ``rho``.
    help:
        Its lines in the help of ``dnia export`` (plain text).
    """

    target: str
    options: tuple[str, ...] = ()
    help: tuple[str, ...] = ()

    def function(self) -> Any:
        """The export function (imports its module)."""
        return load_target(self.target)


#: Format name -> its :class:`ExportFormat`, in the order ``dnia export -h`` lists them.
FORMATS: dict[str, ExportFormat] = {
    "hf": ExportFormat(
        "dnia.export.hf:export_hf",
        ("modes", "rho"),
        (
            "README.md dataset card (YAML configs:, figures from the data) and",
            "data/<config>/<split>-<i>-of-<n>.parquet (shards of ~500 MB at",
            "most) for clips (audio bytes embedded), words, segments, frames,",
            "cues (where ROOT has them) and prompts;",
            "datasets.load_dataset(OUT) loads it without dnia",
        ),
    ),
    "jsonl": ExportFormat(
        "dnia.export.jsonl:export_jsonl",
        ("audio", "rho"),
        (
            "clips.jsonl (one record per clip: transcription, choice_A..E,",
            "answer, label, p_A..E, votes_A..E, audio facts, cue_text, the",
            "audio as --audio says) and words, segments, frames, cues .jsonl",
            "where ROOT has them, with schema.json (each column's type, unit,",
            "description, pandas and polars dtype)",
        ),
    ),
    "lm-eval": ExportFormat(
        "dnia.export.lmeval:export_lmeval",
        ("modes", "split", "rho"),
        (
            "a task folder for lm-evaluation-harness (multiple_choice, the",
            "paper's prompts): lm-eval run --model hf",
            "--model_args pretrained=MODEL --tasks dnia_transcript --include_path OUT",
        ),
    ),
    "lhotse": ExportFormat(
        "dnia.export.lhotse_manifests:export_lhotse",
        ("rho",),
        (
            "dnia_recordings_<split>.jsonl.gz and dnia_supervisions_<split>.jsonl.gz",
            "with the word alignments, and audio/ (the clips, copied; recordings point",
            "there relatively: lhotse.load_manifest(...).with_path_prefix(OUT))",
        ),
    ),
    "csv": ExportFormat(
        "dnia.export.csv_tables:export_csv",
        ("audio", "rho"),
        ("the same tables and columns as jsonl, as CSV, with schema.json",),
    ),
}


def export(root: str | os.PathLike, fmt: str, out: str | os.PathLike, **options: Any) -> Any:
    """Export the DNIA root ``root`` as ``fmt`` into the folder ``out``.

    Returns the :class:`~dnia.export.folder.ExportResult`; ``options`` go to
    the format's function (``force``, ``jobs``, ``votes_path``, ``keep_unheard`` for all).
    """
    if fmt not in FORMATS:
        raise DniaError(unknown_name("export format", fmt, FORMATS))
    # An export into a new folder inside the root writes into the root: hold its lock.
    with lock_if_inside(out, [root], f"export --format {fmt}"):
        return FORMATS[fmt].function()(root, out, **options)
