"""What every route of the web app shares: templates, security headers, request checks.

Security rules kept here:

* every response carries a Content-Security-Policy that allows only the
  app's own scripts, styles and media (no inline script runs; the page's
  data travels in a ``<script type="application/json">`` block), no
  referrer (the links hold secrets), no framing, no caching;
* a POST must be JSON (``Content-Type: application/json``), carry the
  page's anti-forgery token in ``X-DNIA-Form`` (:func:`dnia.annotate.tokens.form_token`),
  and, where the browser says where it comes from (``Origin``,
  ``Sec-Fetch-Site``), come from this site;
* a malformed request is answered 4xx with a one-line JSON or HTML reason,
  never 500: a body that is not JSON, nested too deeply for the parser, cut
  short, or over :data:`MAX_BODY` bytes; a clip whose audio file has gone or
  changed kind while the server runs (:mod:`dnia.annotate.clip_audio`); 503
  where the database is unavailable.  What the study's own state caused (a
  clip's audio, the database) is also logged, one warning line on stderr
  (:data:`LOG`), never a traceback.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from jinja2 import Environment, FileSystemLoader, select_autoescape
from starlette.requests import ClientDisconnect, Request
from starlette.responses import HTMLResponse, JSONResponse, Response

from dnia.annotate.store import StoreError
from dnia.annotate.tokens import form_token, same

HERE = Path(__file__).resolve().parent
TEMPLATES = Environment(
    loader=FileSystemLoader(str(HERE / "templates")),
    autoescape=select_autoescape(default=True, default_for_string=True),
)

#: Headers every response carries.
SECURITY_HEADERS: dict[str, str] = {
    "Content-Security-Policy": (
        "default-src 'none'; script-src 'self'; style-src 'self'; media-src 'self'; "
        "connect-src 'self'; img-src 'self'; form-action 'self'; base-uri 'none'; "
        "frame-ancestors 'none'"
    ),
    "Referrer-Policy": "no-referrer",
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "DENY",
    "Cache-Control": "no-store",
}

#: The largest POST body read, in bytes.
MAX_BODY = 4096
#: The deepest nesting of arrays and objects a POST body may have (a vote is one flat object).
MAX_DEPTH = 8

#: Where the server says what the study's own state made it refuse (``dnia annotate serve``
#: prints it on stderr, one line each, at warning level).
LOG = logging.getLogger("dnia.annotate")


class Refused(Exception):
    """A request the app answers with a one-line reason and a 4xx status.

    (503 where the database or the figures' worker failed.)  ``logged``: the
    study's own state caused it (a clip's audio file), so :data:`LOG` says so too.
    """

    def __init__(self, status: int, reason: str, *, logged: bool = False) -> None:
        super().__init__(reason)
        self.status = status
        self.reason = reason
        self.logged = logged


def page(template: str, status: int = 200, **context: Any) -> HTMLResponse:
    """The template ``template`` rendered (autoescaped), with the security headers."""
    html = TEMPLATES.get_template(template).render(**context)
    return HTMLResponse(html, status_code=status, headers=SECURITY_HEADERS)


def message(status: int, heading: str, text: str) -> HTMLResponse:
    """A plain page that says what went wrong."""
    return page("message.html", status=status, heading=heading, text=text)


def answer(data: Mapping[str, Any], status: int = 200) -> JSONResponse:
    """A JSON answer with the security headers."""
    return JSONResponse(dict(data), status_code=status, headers=SECURITY_HEADERS)


def secured(response: Response) -> Response:
    """``response`` with the security headers added."""
    for key, value in SECURITY_HEADERS.items():
        response.headers.setdefault(key, value)
    return response


def check_same_site(request: Request) -> None:
    """Refuse a request a browser says comes from another site."""
    site = request.headers.get("sec-fetch-site")
    if site is not None and site not in ("same-origin", "none"):
        raise Refused(403, f"cross-site request refused (Sec-Fetch-Site: {site})")
    origin = request.headers.get("origin")
    if origin is not None:
        own = f"{request.url.scheme}://{request.headers.get('host', '')}"
        if origin != own:
            raise Refused(403, f"cross-site request refused (Origin {origin} is not {own})")


async def json_body(request: Request, secret: str, token_hash: str) -> dict[str, Any]:
    """The checked JSON object of a listener's POST (module docstring)."""
    check_same_site(request)
    kind = request.headers.get("content-type", "").split(";")[0].strip().lower()
    if kind != "application/json":
        raise Refused(415, "expected a JSON body (Content-Type: application/json)")
    sent = request.headers.get("x-dnia-form", "")
    if not sent or not same(sent, form_token(secret, token_hash)):
        raise Refused(403, "missing or wrong form token (reload the page)")
    raw = b""
    try:
        async for chunk in request.stream():
            raw += chunk
            if len(raw) > MAX_BODY:
                raise Refused(413, f"body over {MAX_BODY} bytes")
    except ClientDisconnect:
        raise Refused(400, "the request body was cut short") from None
    if json_depth(raw) > MAX_DEPTH:
        raise Refused(400, f"the body nests arrays or objects deeper than {MAX_DEPTH} levels")
    try:
        body = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError):
        raise Refused(400, "the body is not valid JSON") from None
    except RecursionError:  # belt and braces: the depth check above comes first
        raise Refused(400, "the body is nested too deeply to be a vote") from None
    if not isinstance(body, dict):
        raise Refused(400, "the body must be a JSON object")
    return body


def json_depth(raw: bytes) -> int:
    """The deepest nesting of ``[`` and ``{`` in the JSON text ``raw``, strings skipped.

    Counted before parsing, so a body of thousands of ``[`` under :data:`MAX_BODY`
    never reaches the parser's recursion (whatever the thread's stack).
    """
    depth = deepest = 0
    in_string = escaped = False
    for byte in raw:
        if in_string:
            if escaped:
                escaped = False
            elif byte == 0x5C:  # backslash
                escaped = True
            elif byte == 0x22:  # closing quote
                in_string = False
        elif byte == 0x22:
            in_string = True
        elif byte in (0x5B, 0x7B):  # [ {
            depth += 1
            deepest = max(deepest, depth)
        elif byte in (0x5D, 0x7D):  # ] }
            depth -= 1
    return deepest


def seconds_field(body: Mapping[str, Any], key: str) -> float | None:
    """An optional non-negative number of seconds from a POST body."""
    value = body.get(key)
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not value >= 0:
        raise Refused(422, f"{key} must be a non-negative number of seconds, got {value!r}")
    if value > 1e7:
        raise Refused(422, f"{key} is not a plausible number of seconds: {value!r}")
    return float(value)


def string_field(body: Mapping[str, Any], key: str) -> str:
    """A required string field of a POST body."""
    value = body.get(key)
    if not isinstance(value, str) or not value:
        raise Refused(422, f"{key} must be a non-empty string")
    return value


def refusals(handler: Callable[..., Any], *, html: bool) -> Callable[..., Any]:
    """Wrap an async route so :class:`Refused` and store errors become 4xx / 503 answers."""

    async def wrapped(request: Request) -> Response:
        try:
            return await handler(request)
        except Refused as exc:
            if exc.logged or exc.status >= 500:
                LOG.warning(
                    "%s %s: answered %d: %s",
                    request.method,
                    _shown(request),
                    exc.status,
                    exc.reason,
                )
            if html:
                return message(exc.status, "Not available", exc.reason)
            return answer({"error": exc.reason}, exc.status)
        except StoreError as exc:
            LOG.warning("%s %s: answered 503: %s", request.method, _shown(request), exc)
            if html:
                return message(503, "The study's database is not available", str(exc))
            return answer({"error": f"the study's database is not available: {exc}"}, 503)

    return wrapped


def _shown(request: Request) -> str:
    """The request's path for a log line, the secret token in it masked."""
    parts = request.url.path.split("/")
    if len(parts) > 2 and parts[1] in ("a", "admin"):
        parts[2] = "TOKEN"
    return "/".join(parts)[:200]


class SecurityHeaders:
    """ASGI middleware: :data:`SECURITY_HEADERS` on every response (static files and errors too)."""

    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: Any, receive: Any, send: Any) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return

        async def send_with_headers(event: Any) -> None:
            if event["type"] == "http.response.start":
                present = {k.lower() for k, _ in event.get("headers", [])}
                extra = [
                    (k.lower().encode(), v.encode())
                    for k, v in SECURITY_HEADERS.items()
                    if k.lower().encode() not in present
                ]
                event = {**event, "headers": [*event.get("headers", []), *extra]}
            await send(event)

        await self.app(scope, receive, send_with_headers)
