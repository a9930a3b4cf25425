"""The organiser's routes, behind the admin token ``dnia annotate serve`` prints.

==================================  ===============================================
``GET /admin/TOKEN``                progress per listener and the agreement figures
``GET /admin/TOKEN/votes.csv``      the votes CSV (:mod:`dnia.annotate.votes_csv`)
``GET /admin/TOKEN/stats.json``     the figures of ``dnia annotate stats --json``
==================================  ===============================================

A wrong token gets 404, the same as a page that does not exist.

The figures (Dawid-Skene takes seconds on thousands of votes) are computed
in a separate worker process, so a reload of the admin page never holds up
a listener's vote, and again only when the votes have changed.
"""

from __future__ import annotations

import asyncio
import functools
import multiprocessing
from collections.abc import Mapping
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import Response

from dnia.annotate.store import VoteStore
from dnia.annotate.study import Study
from dnia.annotate.votes_csv import iso_utc, votes_csv_text
from dnia.annotate.web import Refused, answer, page, secured
from dnia.labels import VoteTally, current_hashes, tally_votes
from dnia.sources import ClipRecord


def study_stats(
    records: Mapping[str, ClipRecord], store: VoteStore, *, with_reliability: bool = True
) -> Any:
    """The agreement figures of the votes in ``store`` (:func:`dnia.annotate.stats.agreement_stats`).

    ``records`` (the annotation's rows by clip id) give each clip's LU/VU tag
    and release label, and their current choices, which the votes are checked
    against (:func:`counted_votes`).
    """
    tally = counted_votes(records, store)
    return figures_of(
        tally.votes,
        store.timeouts(),
        *clip_facts(records),
        with_reliability=with_reliability,
        notes=tally.notes(store.shown),
    )


def counted_votes(records: Mapping[str, ClipRecord], store: VoteStore) -> VoteTally:
    """The store's votes that count (:func:`dnia.labels.tally_votes`) against ``records``."""
    choices, transcripts = current_hashes(records.values())
    return tally_votes(store.records(), choices=choices, transcripts=transcripts)


def clip_facts(
    records: Mapping[str, ClipRecord],
) -> tuple[dict[str, str | None], dict[str, str | None]]:
    """Each clip's LU/VU tag and release label letter (None: unlabelled)."""
    return (
        {c: r.uncertainty for c, r in records.items()},
        {c: (r.answer or None) for c, r in records.items()},
    )


def figures_of(
    votes: Any,
    timeouts: Mapping[str, int],
    uncertainty: Mapping[str, str | None],
    release: Mapping[str, str | None],
    *,
    with_reliability: bool = True,
    notes: Any = (),
) -> Any:
    """:func:`dnia.annotate.stats.agreement_stats` of plain data (what the worker process runs)."""
    from dnia.annotate.stats import agreement_stats  # deferred: numpy, krippendorff, statsmodels

    return agreement_stats(
        votes,
        uncertainty=uncertainty,
        release=release,
        timeouts=timeouts,
        with_reliability=with_reliability,
        notes=notes,
    )


@dataclass
class Admin:
    """The admin routes of one study."""

    study: Study
    store: VoteStore
    _pool: ProcessPoolExecutor | None = None
    _last: tuple[Any, Any] | None = None
    _lock: asyncio.Lock = field(default_factory=asyncio.Lock)

    async def figures(self) -> Any:
        """The agreement figures now: from the worker process, or remembered if no vote changed."""
        tally, timeouts = await run_in_threadpool(
            lambda: (counted_votes(self.study.records, self.store), self.store.timeouts())
        )
        votes, notes = tally.votes, tuple(tally.notes(self.store.shown))
        key = (votes, tuple(sorted(timeouts.items())), notes)
        async with self._lock:
            if self._last is not None and self._last[0] == key:
                return self._last[1]
            if self._pool is None:
                # spawn, not fork: the server has threads, and a forked child could inherit a held lock
                self._pool = ProcessPoolExecutor(1, mp_context=multiprocessing.get_context("spawn"))
            uncertainty, release = clip_facts(self.study.records)
            loop = asyncio.get_running_loop()
            try:
                run = functools.partial(
                    figures_of, list(votes), timeouts, uncertainty, release, notes=list(notes)
                )
                stats = await loop.run_in_executor(self._pool, run)
            except Exception as exc:  # the worker died or the fit failed: say so, start afresh
                self.close()
                raise Refused(503, f"the figures could not be computed ({exc})") from None
            self._last = (key, stats)
            return stats

    def close(self, *, wait: bool = False) -> None:
        """Stop the worker process (``wait``: until it has exited, as the server stops, so no
        semaphore or process outlives the server)."""
        if self._pool is not None:
            self._pool.shutdown(wait=wait, cancel_futures=True)
            self._pool = None

    async def check(self, request: Request) -> str:
        token = request.path_params["token"]
        if not await run_in_threadpool(self.store.is_admin, token):
            raise Refused(404, "no such page")
        return f"/admin/{token}"

    async def home(self, request: Request) -> Response:
        base = await self.check(request)
        people = await run_in_threadpool(self.store.annotators)
        stats = await self.figures()
        for p in people:
            p["last"] = iso_utc(p["last_vote_at"])
        return page(
            "admin.html",
            n_clips=len(self.study.records),
            settings=self.study.settings,
            annotators=people,
            stats_lines=stats.lines(),
            csv_url=f"{base}/votes.csv",
            stats_url=f"{base}/stats.json",
        )

    async def votes_csv(self, request: Request) -> Response:
        await self.check(request)
        text = await run_in_threadpool(lambda: votes_csv_text(self.store.rows()))
        response = Response(
            text,
            media_type="text/csv; charset=utf-8",
            headers={"Content-Disposition": 'attachment; filename="votes.csv"'},
        )
        return secured(response)

    async def stats_json(self, request: Request) -> Response:
        await self.check(request)
        stats = await self.figures()
        return answer(stats.to_dict())
