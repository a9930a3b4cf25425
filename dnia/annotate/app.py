"""The listening study's web app: a Starlette application over a :class:`VoteStore`.

Routes: :mod:`dnia.annotate.listener` (``/a/TOKEN/...``) and
:mod:`dnia.annotate.admin` (``/admin/TOKEN/...``); ``/static/`` serves the
page's script and style sheet; ``/`` says only what the site is.  Plain
server-rendered HTML (Jinja2) and one small script: no build step, nothing
fetched from elsewhere, so it works offline.
"""

from __future__ import annotations

import contextlib
from collections.abc import AsyncIterator

from starlette.applications import Starlette
from starlette.exceptions import HTTPException
from starlette.middleware import Middleware
from starlette.requests import Request
from starlette.responses import Response
from starlette.routing import Mount, Route
from starlette.staticfiles import StaticFiles

from dnia.annotate.admin import Admin
from dnia.annotate.clip_audio import AudioFolder
from dnia.annotate.listener import Listener
from dnia.annotate.store import VoteStore
from dnia.annotate.study import Study
from dnia.annotate.web import HERE, SecurityHeaders, message, refusals


def create_app(study: Study, store: VoteStore) -> Starlette:
    """The web app of ``study`` with its votes in ``store``.

    The admin page takes any of the study's servers' admin tokens
    (:meth:`VoteStore.rotate_admin_token`, one per server).
    """
    files = AudioFolder(study.audio_dir)
    listener = Listener(study, store, store.secret(), files)
    admin = Admin(study, store)

    def html(fn):
        return refusals(fn, html=True)

    def api(fn):
        return refusals(fn, html=False)

    routes = [
        Route("/", _front),
        Route("/a/{token}", html(listener.home)),
        Route("/a/{token}/instructions", html(listener.instructions)),
        Route("/a/{token}/next", html(listener.next)),
        Route("/a/{token}/c/{clip_id}", html(listener.clip)),
        Route("/a/{token}/audio/{clip_id}", html(listener.audio)),
        Route("/a/{token}/done", html(listener.done)),
        Route("/a/{token}/vote", api(listener.vote), methods=["POST"]),
        Route("/a/{token}/timeout", api(listener.timeout), methods=["POST"]),
        Route("/admin/{token}", html(admin.home)),
        Route("/admin/{token}/votes.csv", html(admin.votes_csv)),
        Route("/admin/{token}/stats.json", api(admin.stats_json)),
        Mount("/static", StaticFiles(directory=str(HERE / "static")), name="static"),
    ]

    @contextlib.asynccontextmanager
    async def lifespan(_app: Starlette) -> AsyncIterator[None]:
        try:
            yield
        finally:
            admin.close(wait=True)
            files.close()

    app = Starlette(
        routes=routes,
        exception_handlers={HTTPException: _http_error},
        middleware=[Middleware(SecurityHeaders)],
        lifespan=lifespan,
    )
    app.state.study = study
    app.state.store = store
    return app


async def _front(request: Request) -> Response:
    return message(
        200, "DNIA listening study", "Open the personal link you were sent to take part."
    )


async def _http_error(request: Request, exc: Exception) -> Response:
    """404, 405 and the like as a short page with the security headers."""
    status = getattr(exc, "status_code", 400)
    detail = getattr(exc, "detail", "") or "not available"
    response = message(status, "Not available", str(detail))
    for key, value in (getattr(exc, "headers", None) or {}).items():
        response.headers[key] = value
    return response
