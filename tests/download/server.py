"""A real HTTP server on 127.0.0.1 for the download tests: files with Range support,
dropped connections, error pages and Google Drive's confirmation flows.

Nothing here imitates ``requests``: the toolkit talks to this server over TCP
exactly as it talks to raw.githubusercontent.com and drive.google.com.
"""

from __future__ import annotations

import contextlib
import re
import socket
import threading
from collections.abc import Callable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from urllib.parse import parse_qs, urlsplit

from dnia.download import ANNOTATION_COMMIT, ANNOTATION_PATH, ANNOTATION_REPO

ANNOTATION_ROUTE = f"/{ANNOTATION_REPO}/{ANNOTATION_COMMIT}/{ANNOTATION_PATH}"


@dataclass
class Served:
    """A file the server hands out.

    ``drops``: how many of the next transfers are cut after ``drop_after``
    bytes of the body (the declared Content-Length stays the full length).
    ``ranges``: honour ``Range`` (else answer 200 with the whole file).
    ``range_shift``: answer a Range request with a Content-Range starting
    this many bytes off (a broken server).
    """

    data: bytes
    content_type: str = "application/octet-stream"
    ranges: bool = True
    drops: int = 0
    drop_after: int = 0
    range_shift: int = 0
    disposition: str | None = None
    declared_length: int | None = None
    etag: str | None = None


@dataclass
class Seen:
    path: str
    query: dict[str, str]
    headers: dict[str, str]
    status: int = 0


@dataclass
class Server:
    """Routes by path; every request is recorded in ``seen``."""

    routes: dict[str, Callable[[BaseHTTPRequestHandler, Seen], None]] = field(default_factory=dict)
    seen: list[Seen] = field(default_factory=list)
    base: str = ""

    def url(self, path: str = "") -> str:
        return self.base + path

    def ranges_asked(self, path: str) -> list[str]:
        return [s.headers.get("Range", "") for s in self.seen if s.path == path]


def _send(h: BaseHTTPRequestHandler, seen: Seen, status: int, body: bytes, headers: dict) -> None:
    seen.status = status
    h.send_response(status)
    for k, v in headers.items():
        h.send_header(k, v)
    if "Content-Length" not in headers:
        h.send_header("Content-Length", str(len(body)))
    h.end_headers()
    h.wfile.write(body)


def send_html(
    h: BaseHTTPRequestHandler, seen: Seen, body: str, status: int = 200, headers=None
) -> None:
    _send(
        h,
        seen,
        status,
        body.encode(),
        {"Content-Type": "text/html; charset=utf-8", **(headers or {})},
    )


def send_status(h: BaseHTTPRequestHandler, seen: Seen, status: int) -> None:
    page = f"<!DOCTYPE html><html><head><title>Error {status}</title></head><body>{status}</body></html>"
    send_html(h, seen, page, status)


def redirect(h: BaseHTTPRequestHandler, seen: Seen, location: str) -> None:
    _send(h, seen, 303, b"", {"Location": location})


def send_file(h: BaseHTTPRequestHandler, seen: Seen, f: Served) -> None:
    data = f.data
    headers = {"Content-Type": f.content_type, "Accept-Ranges": "bytes"}
    if f.disposition:
        headers["Content-Disposition"] = f.disposition
    if f.etag:
        headers["ETag"] = f.etag
    status, start = 200, 0
    m = re.fullmatch(r"bytes=(\d+)-", seen.headers.get("Range", ""))
    if_range = seen.headers.get("If-Range")
    if m and f.ranges and (if_range is None or if_range == f.etag):
        start = int(m.group(1))
        if start >= len(data):
            _send(h, seen, 416, b"", {"Content-Range": f"bytes */{len(data)}"})
            return
        status = 206
        shown = start + f.range_shift
        headers["Content-Range"] = f"bytes {shown}-{len(data) - 1}/{len(data)}"
    body = data[start:]
    headers["Content-Length"] = str(f.declared_length or len(body))
    if f.drops > 0:
        f.drops -= 1
        seen.status = status
        h.send_response(status)
        for k, v in headers.items():
            h.send_header(k, v)
        h.end_headers()
        h.wfile.write(body[: f.drop_after])
        h.wfile.flush()
        h.close_connection = True
        with contextlib.suppress(OSError):
            h.connection.shutdown(socket.SHUT_RDWR)
        return
    _send(h, seen, status, body, headers)


def serve(server: Server, path: str, served: Served) -> str:
    """Route ``path`` to the file ``served``; its URL."""
    server.routes[path] = lambda h, seen: send_file(h, seen, served)
    return server.url(path)


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"
    server_state: Server

    def do_GET(self) -> None:
        parts = urlsplit(self.path)
        query = {k: v[-1] for k, v in parse_qs(parts.query, keep_blank_values=True).items()}
        seen = Seen(parts.path, query, dict(self.headers.items()))
        state = self.server.state  # type: ignore[attr-defined]
        state.seen.append(seen)
        route = state.routes.get(parts.path)
        try:
            if route is None:
                send_status(self, seen, 404)
            else:
                route(self, seen)
        except (BrokenPipeError, ConnectionResetError):
            self.close_connection = True

    def log_message(self, format: str, *args) -> None:  # quiet
        pass


class _Quiet(ThreadingHTTPServer):
    def handle_error(self, request, client_address) -> None:
        pass  # a client hanging up mid-answer is what several tests do on purpose


def start() -> tuple[Server, ThreadingHTTPServer]:
    state = Server()
    httpd = _Quiet(("127.0.0.1", 0), _Handler)
    httpd.daemon_threads = True
    httpd.state = state  # type: ignore[attr-defined]
    state.base = f"http://127.0.0.1:{httpd.server_address[1]}"
    threading.Thread(target=httpd.serve_forever, args=(0.05,), daemon=True).start()
    return state, httpd


# --- Google Drive's flows -----------------------------------------------------------------

TOKEN = "Xy3_q-Z"
UUID = "4f1c2b7e-0d6a-4c55-9d8e-6b1f0a2c9e31"

_WARNING_HEAD = (
    "<!DOCTYPE html><html><head><title>Google Drive - Virus scan warning</title>"
    '<meta http-equiv="content-type" content="text/html; charset=utf-8"/></head><body>'
    '<div class="uc-main"><div id="uc-text"><p class="uc-warning-caption">Google Drive can\'t '
    'scan this file for viruses.</p><p class="uc-warning-subcaption"><span class="uc-name-size">'
    '<a href="/open?id={id}">DNIA_audio.zip</a> (1.2G)</span> is too large for Google to scan '
    "for viruses. Would you still like to download this file?</p>"
)


def drive_token_flow(server: Server, file_id: str, f: Served) -> None:
    """The older flow: /uc answers a page whose link carries ``confirm=TOKEN``
    (and sets a ``download_warning_*`` cookie); the file comes with the token."""

    def uc(h, seen):
        if seen.query.get("id") != file_id:
            return send_status(h, seen, 404)
        if seen.query.get("confirm") == TOKEN:
            return send_file(h, seen, f)
        page = _WARNING_HEAD.format(id=file_id) + (
            '<a id="uc-download-link" class="goog-inline-block jfk-button jfk-button-action" '
            f'href="/uc?export=download&amp;confirm={TOKEN}&amp;id={file_id}">Download anyway</a>'
            "</div></div></body></html>"
        )
        cookie = f"download_warning_13058876669334088843_{file_id}={TOKEN}; Path=/; HttpOnly"
        send_html(h, seen, page, headers={"Set-Cookie": cookie})

    server.routes["/uc"] = uc


def drive_form_flow(server: Server, file_id: str, f: Served) -> None:
    """The current flow: /uc redirects to /download (drive.usercontent.google.com),
    which answers the virus-scan page with a form ``download-form`` whose hidden
    inputs are id, export, confirm and uuid; the file comes when they are sent."""

    def uc(h, seen):
        redirect(h, seen, server.url(f"/download?id={seen.query.get('id', '')}&export=download"))

    def download(h, seen):
        q = seen.query
        if q.get("id") != file_id:
            return send_status(h, seen, 404)
        if q.get("confirm") == "t" and q.get("uuid") == UUID and q.get("export") == "download":
            return send_file(h, seen, f)
        page = _WARNING_HEAD.format(id=file_id) + (
            f'<form id="download-form" action="{server.url("/download")}" method="get">'
            '<input type="submit" id="uc-download-link" class="goog-inline-block jfk-button '
            'jfk-button-action" value="Download anyway"/>'
            f'<input type="hidden" name="id" value="{file_id}">'
            '<input type="hidden" name="export" value="download">'
            '<input type="hidden" name="confirm" value="t">'
            f'<input type="hidden" name="uuid" value="{UUID}">'
            "</form></div></div></body></html>"
        )
        send_html(h, seen, page)

    server.routes["/uc"] = uc
    server.routes["/download"] = download


def drive_quota_page(server: Server) -> None:
    """Drive's refusal page (quota exceeded)."""

    def uc(h, seen):
        page = (
            "<!DOCTYPE html><html><head><title>Google Drive - Quota exceeded</title></head><body>"
            '<div class="uc-main"><div id="uc-text"><p class="uc-error-caption">Sorry, you can\'t '
            'view or download this file at this time.</p><p class="uc-error-subcaption">Too many '
            "users have viewed or downloaded this file recently. Please try accessing the file "
            "again later.</p></div></div></body></html>"
        )
        send_html(h, seen, page)

    server.routes["/uc"] = uc
