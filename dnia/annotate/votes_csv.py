"""The votes CSV: one row per vote, the file the loader's ``votes_path`` and ``--votes`` read.

Columns: ``clip_id,annotator,choice`` (the listener's invite name and the
release letter A-E, whatever order it was shown in), then ``shown_order``
(the letters as shown, e.g. ``CADBE``), ``listened_s`` (seconds of audio
played), ``seconds_to_vote`` (seconds from the clip's page loading to the
vote), ``voted_at`` (ISO 8601, UTC), ``settings`` (the study's settings as
JSON), ``choices_sha256``, ``transcript_sha256`` and ``instructions_sha256``
(what the vote was cast on: :mod:`dnia.annotate.tables`; empty for a vote
stored before dnia kept them), ``heard`` (``true``/``false``; empty: not
checked) with ``heard_reason``, and ``discarded_at`` (ISO 8601; set where
``--discard-votes`` set the vote aside) with ``discarded_reason``.

Every vote is written, heard or not, set aside or not: the readers
(:func:`dnia.labels.tally_votes`) decide which count.  Timed-out
presentations are not votes and are left out (``dnia annotate stats`` counts
them).  Rows are sorted by clip, then listener.

A cell that starts with ``=``, ``+``, ``-``, ``@``, a tab or a carriage
return (what a spreadsheet runs as a formula, OWASP's CSV-injection list),
or with a single quote, gets a single quote before it
(:func:`dnia.labels.csv_cell`); the readers remove exactly that quote, so a
listener named ``=HYPERLINK(...)`` or ``-ann`` reads back as named.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping
from datetime import UTC, datetime
from typing import Any

from dnia.labels import csv_cell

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
    "choices_sha256",
    "transcript_sha256",
    "instructions_sha256",
    "heard",
    "heard_reason",
    "discarded_at",
    "discarded_reason",
)


def iso_utc(seconds: float | None) -> str:
    """Unix seconds as ISO 8601 in UTC with milliseconds (``2026-12-20T10:15:02.123Z``)."""
    if seconds is None:
        return ""
    stamp = datetime.fromtimestamp(seconds, tz=UTC)
    return stamp.strftime("%Y-%m-%dT%H:%M:%S.") + f"{stamp.microsecond // 1000:03d}Z"


def _number(x: float | None) -> str:
    return "" if x is None else f"{x:.3f}"


def _flag(x: bool | None) -> str:
    return "" if x is None else ("true" if x else "false")


def _cells(r: Mapping[str, Any]) -> list[str]:
    return [
        r["clip_id"],
        r["annotator"],
        r["choice"],
        r["shown_order"],
        _number(r["listened_s"]),
        _number(r["seconds_to_vote"]),
        iso_utc(r["voted_at"]),
        r["settings"],
        r.get("choices_sha256") or "",
        r.get("transcript_sha256") or "",
        r.get("instructions_sha256") or "",
        _flag(r.get("heard")),
        r.get("heard_reason") or "",
        iso_utc(r.get("discarded_at")),
        r.get("discarded_reason") or "",
    ]


def votes_csv_text(rows: Iterable[Mapping[str, Any]]) -> str:
    """The CSV text of the store's vote rows (:meth:`dnia.annotate.store.VoteStore.rows`)."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(COLUMNS)
    for r in rows:
        writer.writerow([csv_cell(str(c)) for c in _cells(r)])
    return buf.getvalue()
