"""Reading what a server sent instead of a file: HTML pages, Google Drive's confirmation flow, headers."""

from __future__ import annotations

import contextlib
import html
import re
from html.parser import HTMLParser
from typing import Any
from urllib.parse import parse_qsl, unquote, urlencode, urljoin, urlsplit, urlunsplit

from dnia.download.errors import DownloadError

# --- HTML pages ------------------------------------------------------------------------------


class _PageParser(HTMLParser):
    """Collects what a Drive page offers: forms with their inputs, links, title, error text."""

    def __init__(self) -> None:
        super().__init__(convert_charrefs=True)
        self.forms: list[dict[str, Any]] = []
        self.links: list[dict[str, str]] = []
        self.title = ""
        self.errors: list[str] = []
        self._form: dict[str, Any] | None = None
        self._capture: str | None = None

    def handle_starttag(self, tag: str, attrs: list[tuple[str, str | None]]) -> None:
        a = {k: v or "" for k, v in attrs}
        if tag == "form":
            self._form = {"id": a.get("id", ""), "action": a.get("action", ""), "inputs": {}}
            self.forms.append(self._form)
        elif tag == "input" and self._form is not None:
            if a.get("type", "text").lower() == "hidden" and a.get("name"):
                self._form["inputs"][a["name"]] = a.get("value", "")
        elif tag == "a" and a.get("href"):
            self.links.append(a)
        elif tag == "title":
            self._capture = "title"
        elif "uc-error-subcaption" in a.get("class", "").split():
            self._capture = "error"

    def handle_endtag(self, tag: str) -> None:
        if tag == "form":
            self._form = None
        if tag in ("title", "p", "div", "span"):
            self._capture = None

    def handle_data(self, data: str) -> None:
        text = " ".join(data.split())
        if not text:
            return
        if self._capture == "title":
            self.title = f"{self.title} {text}".strip()
        elif self._capture == "error":
            self.errors.append(text)


def _with_query(url: str, params: dict[str, str]) -> str:
    parts = urlsplit(url)
    query = dict(parse_qsl(parts.query, keep_blank_values=True))
    query.update(params)
    return urlunsplit(parts._replace(query=urlencode(query)))


def page_title(text: str) -> str:
    """The ``<title>`` of an HTML page, or ``""``."""
    p = _PageParser()
    with contextlib.suppress(Exception):
        p.feed(text)
    return p.title


def drive_confirmation_url(page_url: str, text: str, cookies: dict[str, str] | None = None) -> str:
    """The URL Google Drive's confirmation page leads to, built from the page itself.

    Handles, in order: an error caption (quota exceeded, access denied) ->
    :class:`DownloadError` with Drive's words; a form ``download-form`` ->
    its ``action`` with its hidden inputs as the query (the current flow,
    ``drive.usercontent.google.com/download?id=&export=&confirm=&uuid=``); a
    link with ``confirm=`` (the older flow); a ``download_warning_*`` cookie;
    a bare ``confirm=TOKEN`` or a ``"downloadUrl"`` in the page's scripts.

    Raises
    ------
    DownloadError
        When the page offers no way on (then it is not a confirmation page).
    """
    p = _PageParser()
    with contextlib.suppress(Exception):
        p.feed(text)
    if p.errors:
        raise DownloadError(
            f"Google Drive answered {page_url} with an error page: {' '.join(p.errors)}"
        )
    for form in p.forms:
        if form["id"] == "download-form" or {"id", "confirm"} <= set(form["inputs"]):
            action = urljoin(page_url, form["action"] or page_url)
            return _with_query(action, form["inputs"])
    for link in p.links:
        href = link["href"]
        if "confirm=" in href and (
            "export=download" in href or link.get("id") == "uc-download-link"
        ):
            return urljoin(page_url, href)
    for name, value in (cookies or {}).items():
        if name.startswith("download_warning"):
            return _with_query(page_url, {"confirm": value})
    m = re.search(r'"downloadUrl":"([^"]+)"', text)
    if m:
        raw = m.group(1).replace("\\u003d", "=").replace("\\u0026", "&").replace("\\/", "/")
        return urljoin(page_url, raw)
    m = re.search(r"[?&;]confirm=([0-9A-Za-z_-]+)", html.unescape(text))
    if m:
        return _with_query(page_url, {"confirm": m.group(1)})
    title = f" ('{p.title}')" if p.title else ""
    raise DownloadError(
        f"got an HTML page{title} from {page_url} where a file was expected, and it offers no "
        "download link; nothing was saved (is the file still shared with 'anyone with the link'?)"
    )


def _looks_like_html(content_type: str, head: bytes) -> bool:
    if content_type.split(";")[0].strip().lower() in ("text/html", "application/xhtml+xml"):
        return True
    start = head[:512].lstrip(b"\xef\xbb\xbf \t\r\n").lower()
    return start.startswith((b"<!doctype html", b"<html"))


def _filename(content_disposition: str) -> str | None:
    m = re.search(r"filename\*\s*=\s*[^']*''([^;]+)", content_disposition)
    if m:
        name = unquote(m.group(1).strip().strip('"'))
    else:
        m = re.search(r'filename\s*=\s*"([^"]*)"|filename\s*=\s*([^;]+)', content_disposition)
        if not m:
            return None
        name = (m.group(1) or m.group(2) or "").strip()
    name = name.replace("\\", "/").rsplit("/", 1)[-1]
    return name or None


_CONTENT_RANGE = re.compile(r"bytes\s+(\d+)-(\d+)/(\d+|\*)")


def _content_range(value: str) -> tuple[int, int, int | None] | None:
    m = _CONTENT_RANGE.fullmatch(value.strip())
    if not m:
        return None
    total = None if m.group(3) == "*" else int(m.group(3))
    return int(m.group(1)), int(m.group(2)), total
