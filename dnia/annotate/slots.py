"""A clip's load against the votes-per-clip cap: its votes plus its open assignments.

An assignment is a clip served to a listener (``annotators.current_clip``,
from ``current_served_at``).  It is open while that listener has not judged
the clip (no vote or timeout row), their link is not revoked, and, with a
time limit, for the limit plus :data:`ASSIGNMENT_GRACE_S` after it was last
served; without a time limit it stays open until the listener is served
another clip.  An assignment that is no longer open frees its place, so
the clip may be served to someone else.

The store counts the load and changes assignments only inside the write
lock (:func:`dnia.annotate.engine.locked`), so listeners served at the same
moment, by one server or by several sharing a database, never get a clip
more often than the cap allows.
"""

from __future__ import annotations

import sqlalchemy as sa

from dnia.annotate.tables import ANNOTATORS, VOTES

#: Seconds an assignment stays open after the time limit ran out: the page's load and the
#: network between the server serving the clip and the browser's timer starting.
ASSIGNMENT_GRACE_S = 15.0


def open_for_s(time_limit_s: float | None) -> float | None:
    """Seconds an assignment stays open after it is served (None: until the next clip is served)."""
    return None if time_limit_s is None else time_limit_s + ASSIGNMENT_GRACE_S


def votes_per_clip(con: sa.Connection) -> dict[str, int]:
    """The votes that count against the cap, per clip (not timeouts, not those set aside)."""
    v = VOTES.c
    query = (
        sa.select(v.clip_id, sa.func.count().label("n"))
        .where(v.choice.is_not(None), v.discarded_at.is_(None))
        .group_by(v.clip_id)
    )
    return {r.clip_id: int(r.n) for r in con.execute(query)}


def open_assignments(
    con: sa.Connection, *, now: float, open_s: float | None, exclude: int | None = None
) -> dict[str, int]:
    """Open assignments per clip (module docstring), the listener ``exclude`` left out."""
    a, v = ANNOTATORS.c, VOTES.c
    judged = sa.exists().where(v.annotator_id == a.id, v.clip_id == a.current_clip)
    query = (
        sa.select(a.current_clip, sa.func.count().label("n"))
        .where(a.current_clip.is_not(None), a.revoked_at.is_(None), ~judged)
        .group_by(a.current_clip)
    )
    if exclude is not None:
        query = query.where(a.id != exclude)
    if open_s is not None:
        query = query.where(a.current_served_at >= now - open_s)
    return {r.current_clip: int(r.n) for r in con.execute(query)}


def load(
    con: sa.Connection, *, now: float, open_s: float | None, exclude: int | None = None
) -> dict[str, int]:
    """Votes plus open assignments per clip (the listener ``exclude``'s own not counted)."""
    out = votes_per_clip(con)
    for clip, n in open_assignments(con, now=now, open_s=open_s, exclude=exclude).items():
        out[clip] = out.get(clip, 0) + n
    return out


def holds(
    served_at: float | None, current: str | None, clip: str, *, now: float, open_s: float | None
) -> bool:
    """Whether a listener whose current clip is ``current`` holds an open assignment of ``clip``."""
    if current != clip:
        return False
    return open_s is None or (served_at is not None and served_at >= now - open_s)
