"""The marker by which ``dnia ingest`` (or ``dnia download``'s record) shows dnia laid out a root."""

from __future__ import annotations

from pathlib import Path

from dnia.outputs import written_by
from dnia.root import DOWNLOAD_RECORD

#: The command name in the marker of a root ingest laid out.
MARKER_COMMAND = "ingest"


def laid_out_by_dnia(root: Path) -> bool:
    """Whether ``dnia ingest`` (its marker) or ``dnia download`` (its record) laid out ``root``."""
    return written_by(root, MARKER_COMMAND) or (root / DOWNLOAD_RECORD).is_file()
