"""The organiser's routes, behind the admin token ``dnia annotate serve`` prints.

==================================  ===============================================
``GET /admin/TOKEN``                progress per listener and the agreement figures
``GET /admin/TOKEN/votes.csv``      the votes CSV (:mod:`dnia.annotate.votes_csv`)
``GET /admin/TOKEN/stats.json``     the figures of ``dnia annotate stats --json``
==================================  ===============================================

A wrong token gets 404, the same as a page that does not exist.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

from starlette.concurrency import run_in_threadpool
from starlette.requests import Request
from starlette.responses import Response

from dnia.annotate.store import VoteStore
from dnia.annotate.study import Study
from dnia.annotate.votes_csv import iso_utc, votes_csv_text
from dnia.annotate.web import Refused, answer, page, secured
from dnia.sources import ClipRecord


def study_stats(
    records: Mapping[str, ClipRecord], store: VoteStore, *, with_reliability: bool = True
) -> Any:
    """The agreement figures of the votes in ``store`` (:func:`dnia.annotate.stats.agreement_stats`).

    ``records`` (the annotation's rows by clip id) give each clip's LU/VU tag
    and release label.
    """
    from dnia.annotate.stats import agreement_stats  # deferred: numpy, krippendorff, statsmodels

    return agreement_stats(
        store.votes(),
        uncertainty={c: r.uncertainty for c, r in records.items()},
        release={c: (r.answer or None) for c, r in records.items()},
        timeouts=store.timeouts(),
        with_reliability=with_reliability,
    )


@dataclass
class Admin:
    """The admin routes of one study."""

    study: Study
    store: VoteStore

    async def check(self, request: Request) -> str:
        token = request.path_params["token"]
        if not await run_in_threadpool(self.store.is_admin, token):
            raise Refused(404, "no such page")
        return f"/admin/{token}"

    async def home(self, request: Request) -> Response:
        base = await self.check(request)
        people = await run_in_threadpool(self.store.annotators)
        stats = await run_in_threadpool(study_stats, self.study.records, self.store)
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
        stats = await run_in_threadpool(study_stats, self.study.records, self.store)
        return answer(stats.to_dict())
