"""Setting aside the votes of clips whose choices or shown text changed (``--discard-votes``).

The votes stay in the store with the time and the reason, and no longer count
(:func:`dnia.labels.tally_votes`).  Commands below the study take this
function as their :data:`dnia.voted_clips.SetAside`.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from dnia.vote_files import default_db_path


def set_aside_votes(root: Path, clips: Sequence[str], reason: str) -> int:
    """Set aside the votes on ``clips`` in ``ROOT/votes/votes.sqlite``; the number set aside.

    A root without that database has nothing to set aside (0): a votes CSV
    cannot be changed, and its votes on the old texts are left out by the
    loader because their hash no longer matches.
    """
    if not default_db_path(root).is_file():
        return 0
    from dnia.annotate.store import VoteStore  # deferred: sqlalchemy

    store = VoteStore.for_root(root)
    try:
        return store.discard(list(clips), reason)
    finally:
        store.close()
