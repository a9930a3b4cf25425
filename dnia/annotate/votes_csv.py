"""The votes CSV: one row per vote, the file the loader's ``votes_path`` and ``--votes`` read.

Columns: ``clip_id,annotator,choice`` (the listener's invite name and the
release letter A-E, whatever order it was shown in), then ``shown_order``
(the letters as shown, e.g. ``CADBE``), ``listened_s`` (seconds of audio
played), ``seconds_to_vote`` (seconds from the clip's page loading to the
vote), ``voted_at`` (ISO 8601, UTC) and ``settings`` (the study's settings as
JSON).  Timed-out presentations are not votes and are left out (``dnia
annotate stats`` counts them).  Rows are sorted by clip, then listener.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from typing import Any

#: The columns, in order.
COLUMNS: tuple[str, ...] = (
    "clip_id",
    "annotator",
    "choice",
    "shown_order",
    "listened_s",
    "seconds_to_vote",
    "voted_at",
    "settings",
)


def iso_utc(seconds: float | None) -> str:
    """Unix seconds as ISO 8601 in UTC with milliseconds (``2026-12-20T10:15:02.123Z``)."""
    if seconds is None:
        return ""
    stamp = datetime.fromtimestamp(seconds, tz=UTC)
    return stamp.strftime("%Y-%m-%dT%H:%M:%S.") + f"{stamp.microsecond // 1000:03d}Z"


def _number(x: float | None) -> str:
    return "" if x is None else f"{x:.3f}"


def votes_csv_text(rows: Iterable[Mapping[str, Any]]) -> str:
    """The CSV text of the store's vote rows (:meth:`dnia.annotate.store.VoteStore.rows`)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow(
            [
                r["clip_id"],
                r["annotator"],
                r["choice"],
                r["shown_order"],
                _number(r["listened_s"]),
                _number(r["seconds_to_vote"]),
                iso_utc(r["voted_at"]),
                r["settings"],
            ]
        )
    return buf.getvalue()
