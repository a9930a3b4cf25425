"""``dnia ingest --recordings``: every recording's length, from its header, before anything is written."""

from __future__ import annotations

import os
from pathlib import Path

from dnia.audio.clip_file import check_duration, header_frames
from dnia.ingest.plan import plan_layout
from dnia.ingest.source import Source


def check_durations(source: Path, follow_links: bool, max_s: float) -> None:
    """Refuse ``source`` when one of its recordings lasts longer than ``max_s`` seconds.

    Each audio entry's header is read where it lies (the folder, or inside
    the archive); nothing is decoded.  An entry whose header libsndfile
    cannot read is left to the commands that decode it later.

    Raises
    ------
    ClipRefused
        Naming the entry (``SOURCE/NAME``), its duration and the limit.
    """
    src = Source(source, follow_links=follow_links)
    try:
        for entry in plan_layout(src, Path(os.devnull)).audio:
            with src.open(entry) as fh:
                found = header_frames(fh)
            if found is not None:
                check_duration(f"{source}/{entry.name}", *found, max_s)
    finally:
        src.close()
