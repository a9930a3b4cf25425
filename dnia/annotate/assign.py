"""Which clip a listener hears next, and in which order its options are shown.

Each listener has a random ``seed`` (kept with them in the store).  From it:

* their own order of the clips: the sha256 of ``seed`` and the clip id;
* with a cap of K votes per clip, the clips with the fewest votes come
  first, ties in the listener's own order, and a clip with K votes is no
  longer served;
* the option order of each clip: A-D shuffled by ``seed`` and the clip id
  (so a reload or a revisit shows the same order), E ("ask another person")
  always last.
"""

from __future__ import annotations

import functools
import hashlib
import random
from collections.abc import Collection, Mapping, Sequence

from dnia.vocabulary import LETTERS


@functools.lru_cache(maxsize=1 << 17)
def _rank(seed: str, clip_id: str) -> str:
    """A listener's place for a clip in their own order (remembered: it never changes)."""
    return hashlib.sha256(f"{seed}\x1f{clip_id}".encode()).hexdigest()


def next_clip(
    clip_ids: Sequence[str],
    *,
    seed: str,
    judged: Collection[str],
    counts: Mapping[str, int],
    votes_per_clip: int | None,
) -> str | None:
    """The clip to serve next, or None when this listener has nothing left.

    Parameters
    ----------
    clip_ids:
        The clips of the study (those with audio).
    seed:
        The listener's random seed.
    judged:
        Clips this listener has voted on or let time out.
    counts:
        Votes per clip, all listeners together.
    votes_per_clip:
        K: a clip with K votes is served no more; None for no cap.
    """
    best: tuple[int, str] | None = None
    best_clip = None
    for clip in clip_ids:
        n = counts.get(clip, 0)
        if clip in judged or (votes_per_clip is not None and n >= votes_per_clip):
            continue
        key = (n, _rank(seed, clip))
        if best is None or key < best:
            best, best_clip = key, clip
    return best_clip


def option_order(seed: str, clip_id: str, *, shuffle: bool = True) -> str:
    """The letters in the order shown, e.g. ``"CADBE"``: A-D shuffled, E last."""
    head = list(LETTERS[:4])
    if shuffle:
        random.Random(_rank(seed, "options\x1f" + clip_id)).shuffle(head)
    return "".join(head) + LETTERS[4]
