"""Download the DNIA release over HTTP: verified, resumable, never half-written.

The release is two files (``../shared/dnia/README.md`` of the project):

* the annotation CSV, pinned to one commit of the GitHub repository
  ``beyond-text/DNIA-dataset`` (:data:`ANNOTATION_COMMIT`, file
  :data:`ANNOTATION_PATH`) and checked against :data:`ANNOTATION_SHA256`;
* one audio archive on Google Drive (file id :data:`AUDIO_DRIVE_ID`) whose
  sha256 nobody has published: the first download records it in the root's
  ``download.json`` (:data:`RECORD_NAME`) and every later download is
  checked against that record.

:func:`fetch` is the transfer itself: it streams with a progress bar (on a
terminal), hashes while streaming, keeps the bytes received so far in
``<dest>.partial`` and resumes from there with an HTTP ``Range`` request
(checking the ``206`` answer's ``Content-Range``; a server that ignores the
range and answers ``200`` restarts the file cleanly), retries dropped
connections and 5xx answers, and renames the partial file onto ``dest`` only
once it is complete and its checksum matches.  ``<dest>.partial.json``
remembers the size and validators (``ETag``, ``Last-Modified``) of the file
the partial belongs to: a later run sends them as ``If-Range`` and starts
over, rather than splice two versions, when the size differs.  An HTML page where a file was
expected is an error and is never saved.  With ``drive=True`` it follows
Google Drive's large-file flow: ``/uc?export=download&id=...`` answers with a
"virus scan warning" page, either a link carrying a ``confirm`` token (older
pages, with a ``download_warning_*`` cookie) or a form ``download-form``
whose hidden inputs (``id``, ``export``, ``confirm``, ``uuid``) go to
``drive.usercontent.google.com/download``; the next request is built from
that page, as gdown does.

:func:`download_release` puts the pieces together for ``dnia download``.
Base URLs default to the real hosts and can be pointed elsewhere (a mirror,
or a test server on 127.0.0.1) with ``github_base``/``drive_base`` or the
environment variables :data:`ENV_GITHUB_BASE` and :data:`ENV_DRIVE_BASE`.
"""

from __future__ import annotations

import contextlib
import errno
import hashlib
import html
import json
import os
import re
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from datetime import UTC, datetime
from html.parser import HTMLParser
from pathlib import Path
from typing import Any
from urllib.parse import parse_qsl, unquote, urlencode, urljoin, urlsplit, urlunsplit

from dnia import __version__
from dnia.errors import EXIT_FINDINGS, DniaError
from dnia.fsutil import atomic_write_text, fsync_dir, sha256_file
from dnia.paths import ENV_DATA_DIR, download_dir

# --- what the release is --------------------------------------------------------------------

ANNOTATION_REPO = "beyond-text/DNIA-dataset"
ANNOTATION_COMMIT = "75869bc301b7341fe61b20843c7d08dff461aa8a"
ANNOTATION_PATH = "DNIA/annotation.csv"
ANNOTATION_SHA256 = "1fc5901b2666dbc05df1a0e44fdc3d20e44a3f46da6f0e8536965100026aeefc"

AUDIO_DRIVE_ID = "1s34hZIs_Pl6VYbfGHF0QAknF96dTO_zy"
#: The audio archive's sha256 where it is known; ``None`` means the first
#: download records it (in ``download.json``) and later downloads are checked
#: against that record.
AUDIO_ARCHIVE_SHA256: str | None = None

GITHUB_RAW_BASE = "https://raw.githubusercontent.com"
DRIVE_BASE = "https://drive.google.com"
ENV_GITHUB_BASE = "DNIA_GITHUB_BASE"
ENV_DRIVE_BASE = "DNIA_DRIVE_BASE"

# --- where things go in the target root ------------------------------------------------------

#: Folder inside the target root holding what is being downloaded.
STAGING_DIR = ".partial"
#: Suffix of a file being received; the bytes so far, resumed by the next run.
PARTIAL_SUFFIX = ".partial"
#: The sidecar in the root recording what was downloaded, from where, and its sha256.
RECORD_NAME = "download.json"
ARCHIVE_NAME = "audio-archive"

# --- transfer settings -----------------------------------------------------------------------

#: (connect, read) timeouts in seconds of every request.
DEFAULT_TIMEOUT = (15.0, 60.0)
DEFAULT_RETRIES = 4
DEFAULT_BACKOFF_S = 1.0
CHUNK_BYTES = 128 * 1024
#: The most confirmation pages followed before giving up on Google Drive.
MAX_DRIVE_HOPS = 4
#: The most bytes of an HTML page read to look for a confirmation or an error.
MAX_PAGE_BYTES = 2 * 1024 * 1024
USER_AGENT = f"dnia/{__version__} (+https://github.com/{ANNOTATION_REPO})"


class DownloadError(DniaError):
    """A transfer failed: no network, an HTTP error, an HTML page, a full disk (exit 2)."""


class ChecksumError(DownloadError):
    """A downloaded file's sha256 is not the expected one; the file was removed (exit 1)."""

    exit_code = EXIT_FINDINGS


def annotation_url(github_base: str | None = None) -> str:
    """The raw URL of the pinned annotation (``{base}/{repo}/{commit}/{path}``)."""
    base = (github_base or os.environ.get(ENV_GITHUB_BASE) or GITHUB_RAW_BASE).rstrip("/")
    return f"{base}/{ANNOTATION_REPO}/{ANNOTATION_COMMIT}/{ANNOTATION_PATH}"


def audio_url(drive_base: str | None = None, file_id: str = AUDIO_DRIVE_ID) -> str:
    """Google Drive's download URL of the audio archive (``{base}/uc?export=download&id=...``)."""
    base = (drive_base or os.environ.get(ENV_DRIVE_BASE) or DRIVE_BASE).rstrip("/")
    return f"{base}/uc?export=download&id={file_id}"


def default_target() -> Path:
    """Where ``dnia download`` puts the root: ``DNIA_DATA_DIR`` if set, else :func:`download_dir`."""
    env = os.environ.get(ENV_DATA_DIR)
    return Path(env) if env else download_dir()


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


# --- the transfer ----------------------------------------------------------------------------


@dataclass(frozen=True)
class Fetched:
    """What :func:`fetch` delivered.

    Attributes
    ----------
    path:
        The complete, verified file.
    sha256:
        Its hex sha256.
    bytes:
        Its size in bytes.
    url:
        The URL the bytes finally came from (after redirects and confirmation pages).
    filename:
        The name the server gave it (``Content-Disposition``), if any.
    resumed_from:
        Byte offsets at which the transfer resumed with ``Range`` (empty if none).
    """

    path: Path
    sha256: str
    bytes: int
    url: str
    filename: str | None = None
    resumed_from: tuple[int, ...] = ()


def make_session() -> Any:
    """A ``requests`` session with the toolkit's User-Agent (proxies from the environment)."""
    import requests

    s = requests.Session()
    s.headers["User-Agent"] = USER_AGENT
    return s


def ensure_writable(folder: Path) -> None:
    """Create ``folder`` if needed and check a file can be created in it.

    Raises
    ------
    DownloadError
        Naming the folder, when it cannot be created or written.
    """
    hint = "choose another folder with --to or DNIA_DATA_DIR"
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise DownloadError(f"{folder}: exists and is not a folder; {hint}") from None
    except OSError as exc:
        raise DownloadError(
            f"{folder}: cannot create the folder ({exc.strerror or exc}); {hint}"
        ) from None
    if not folder.is_dir():
        raise DownloadError(f"{folder}: exists and is not a folder; {hint}")
    try:
        fd, probe = tempfile.mkstemp(prefix=".dnia-write-test-", dir=folder)
    except OSError as exc:
        raise DownloadError(f"{folder}: not writable ({exc.strerror or exc}); {hint}") from None
    os.close(fd)
    os.unlink(probe)


def _reason(exc: BaseException) -> str:
    text = repr(exc)
    for needle, reason in (
        ("Name or service not known", "DNS lookup failed"),
        ("Temporary failure in name resolution", "DNS lookup failed"),
        ("nodename nor servname", "DNS lookup failed"),
        ("getaddrinfo failed", "DNS lookup failed"),
        ("NameResolution", "DNS lookup failed"),
        ("Connection refused", "connection refused"),
        ("Network is unreachable", "network unreachable"),
        ("No route to host", "no route to host"),
        ("timed out", "timed out"),
        ("Timeout", "timed out"),
        ("CERTIFICATE_VERIFY_FAILED", "TLS certificate verification failed"),
        ("IncompleteRead", "connection dropped mid-transfer"),
        ("Connection broken", "connection dropped mid-transfer"),
        ("Connection reset", "connection reset"),
    ):
        if needle in text:
            return reason
    return type(exc).__name__


def _mb(n: int) -> str:
    return f"{n / 1e6:.1f} MB"


def _hash_prefix(path: Path) -> tuple[Any, int]:
    h = hashlib.sha256()
    n = 0
    with path.open("rb") as fh:
        while block := fh.read(1 << 20):
            h.update(block)
            n += len(block)
    return h, n


def fetch(
    url: str,
    dest: str | Path,
    *,
    sha256: str | None = None,
    what: str | None = None,
    drive: bool = False,
    session: Any = None,
    timeout: float | tuple[float, float] = DEFAULT_TIMEOUT,
    retries: int = DEFAULT_RETRIES,
    backoff: float = DEFAULT_BACKOFF_S,
    show_progress: bool | None = None,
) -> Fetched:
    """Download ``url`` to ``dest``, resuming from ``dest + '.partial'`` where one exists.

    Parameters
    ----------
    url:
        What to download (for ``drive=True``, Drive's ``/uc?export=download&id=`` URL).
    dest:
        The final path; it appears only when the file is complete and verified.
    sha256:
        The expected hex sha256, or ``None`` when unknown.  On a mismatch the
        bad file is removed and :class:`ChecksumError` is raised.
    what:
        How messages name the file (default ``dest``'s name).
    drive:
        Follow Google Drive's confirmation pages instead of refusing HTML.
    session:
        A ``requests.Session`` (default :func:`make_session`).
    timeout:
        Seconds: one number, or (connect, read).
    retries:
        How many times a dropped connection, a timeout or a 5xx/429 answer is
        retried in a row (each retry resumes with ``Range``); progress resets
        the count.
    backoff:
        Seconds before the first retry; doubled each time (at most 30 s).
    show_progress:
        A tqdm bar on stderr; default only when stderr is a terminal.

    Raises
    ------
    DownloadError
        One line naming the URL or file: no network, an HTTP error, an HTML
        page, an unusable ``Range`` answer, a full disk, an unwritable folder.
    ChecksumError
        The complete file's sha256 differs from ``sha256`` (the file is removed).
    """
    import requests
    import urllib3

    if retries < 0:
        raise ValueError(f"retries must be >= 0, not {retries}")
    dest = Path(dest)
    what = what or dest.name
    partial = dest.with_name(dest.name + PARTIAL_SUFFIX)
    meta_path = dest.with_name(dest.name + PARTIAL_SUFFIX + ".json")
    ensure_writable(dest.parent)
    own_session = session is None
    session = session or make_session()
    if show_progress is None:
        show_progress = sys.stderr.isatty()
    retryable = (
        requests.ConnectionError,
        requests.Timeout,
        requests.exceptions.ChunkedEncodingError,
        urllib3.exceptions.HTTPError,
    )

    current = url
    failures = 0
    hops = 0
    resumed: list[int] = []
    filename: str | None = None
    # What the partial file is a prefix of (size and validators of the first answer),
    # kept beside it so a later run resumes only the same remote file.
    meta = _read_meta(meta_path) if partial.exists() else {}
    known_total: int | None = meta.get("total")

    def discard() -> None:
        nonlocal known_total
        partial.unlink(missing_ok=True)
        meta_path.unlink(missing_ok=True)
        meta.clear()
        known_total = None

    def wait_or_give_up(reason: str) -> None:
        nonlocal failures
        failures += 1
        if failures > retries:
            kept = partial.stat().st_size if partial.exists() else 0
            keep = f"; {kept} bytes kept in {partial}, run again to resume" if kept else ""
            raise DownloadError(
                f"downloading {what} from {url} failed after {failures} tries: {reason}{keep}"
            )
        time.sleep(min(30.0, backoff * 2 ** (failures - 1)))

    try:
        while True:
            offset = partial.stat().st_size if partial.is_file() else 0
            headers = {"Accept-Encoding": "identity"}
            if offset:
                headers["Range"] = f"bytes={offset}-"
                validator = meta.get("etag") or meta.get("last_modified")
                if validator:
                    # A server whose file changed answers 200 with all of it.
                    headers["If-Range"] = validator
            try:
                resp = session.get(
                    current, headers=headers, stream=True, timeout=timeout, allow_redirects=True
                )
            except requests.exceptions.InvalidURL as exc:
                raise DownloadError(f"{current}: not a valid URL ({exc})") from None
            except requests.exceptions.MissingSchema:
                raise DownloadError(
                    f"{current}: not a URL (expected http:// or https://)"
                ) from None
            except retryable as exc:
                host = urlsplit(current).netloc or current
                wait_or_give_up(f"cannot reach {host} ({_reason(exc)}); check the network")
                continue
            with contextlib.closing(resp):
                code = resp.status_code
                if code == 416 and offset:
                    m = re.fullmatch(r"bytes\s+\*/(\d+)", resp.headers.get("Content-Range", ""))
                    if m and int(m.group(1)) == offset and known_total in (None, offset):
                        # An earlier run received every byte but stopped before the rename.
                        hasher, size = _hash_prefix(partial)
                        known_total = offset
                        break
                    discard()  # longer than the file: not a prefix of it
                    wait_or_give_up("the server refused to resume (HTTP 416)")
                    continue
                if code >= 500 or code == 429:
                    wait_or_give_up(
                        f"HTTP {code} {resp.reason or ''}".strip() + f" from {resp.url}"
                    )
                    continue
                if code >= 400:
                    raise DownloadError(
                        f"HTTP {code} {resp.reason or ''}".strip()
                        + f" from {resp.url}; expected {what}"
                    )
                stream = resp.raw.stream(CHUNK_BYTES, decode_content=False)
                try:
                    head = next(stream, b"")
                except retryable as exc:
                    wait_or_give_up(_reason(exc))
                    continue
                if _looks_like_html(resp.headers.get("Content-Type", ""), head):
                    text = _read_page(head, stream)
                    if not drive:
                        title = page_title(text)
                        title = f" ('{title}')" if title else ""
                        raise DownloadError(
                            f"got an HTML page{title} from {resp.url} where {what} was expected; "
                            "nothing was saved"
                        )
                    hops += 1
                    if hops > MAX_DRIVE_HOPS:
                        raise DownloadError(
                            f"Google Drive kept answering {url} with HTML pages ({hops} in a row, "
                            f"'{page_title(text)}') instead of {what}; nothing was saved"
                        )
                    current = drive_confirmation_url(
                        resp.url, text, requests.utils.dict_from_cookiejar(session.cookies)
                    )
                    continue
                hops = 0  # the file itself: count confirmation pages afresh after a drop
                if code == 206:
                    cr = _content_range(resp.headers.get("Content-Range", ""))
                    if cr is None or cr[0] != offset:
                        # Not the bytes we asked for: discard the partial and start over.
                        discard()
                        wait_or_give_up(
                            f"the server answered Range bytes={offset}- with Content-Range "
                            f"{resp.headers.get('Content-Range')!r}"
                        )
                        continue
                    total = cr[2]
                    if known_total is not None and total != known_total:
                        # The partial belongs to another version of the file: start over.
                        discard()
                        wait_or_give_up(
                            f"{what} changed on the server ({known_total} then {total} bytes)"
                        )
                        continue
                    hasher, have = _hash_prefix(partial)
                    resumed.append(offset)
                    mode = "ab"
                else:
                    length = resp.headers.get("Content-Length")
                    total = int(length) if length and length.isdigit() else None
                    hasher, have = hashlib.sha256(), 0
                    mode = "wb"
                    # A fresh start: remember what this file is, for a later resume.
                    meta.clear()
                    meta.update(
                        url=url,
                        total=total,
                        etag=_strong_etag(resp.headers.get("ETag")),
                        last_modified=resp.headers.get("Last-Modified"),
                    )
                    atomic_write_text(meta_path, json.dumps(meta) + "\n")
                known_total = total if total is not None else known_total
                filename = _filename(resp.headers.get("Content-Disposition", "")) or filename
                if total is not None:
                    _check_space(partial.parent, total - have, what)
                got = _receive(
                    partial, mode, head, stream, hasher, have, total, what, show_progress, retryable
                )
                if isinstance(got, str):  # the connection dropped; resume
                    if partial.is_file() and partial.stat().st_size > offset:
                        failures = 0
                    wait_or_give_up(got)
                    continue
                size = got
                break
    finally:
        if own_session:
            session.close()

    if known_total is not None and size != known_total:
        discard()
        raise DownloadError(f"{what}: received {size} bytes of {known_total} from {url}; run again")
    digest = hasher.hexdigest()
    if sha256 is not None and digest != sha256.lower():
        discard()
        raise ChecksumError(
            f"{what} from {url}: sha256 {digest} but expected {sha256}; the bad file was removed"
        )
    os.replace(partial, dest)
    meta_path.unlink(missing_ok=True)
    fsync_dir(dest.parent)
    return Fetched(dest, digest, size, current, filename, tuple(resumed))


def _read_meta(path: Path) -> dict[str, Any]:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    if not isinstance(data, dict):
        return {}
    if not isinstance(data.get("total"), int):
        data["total"] = None
    return data


def _strong_etag(value: str | None) -> str | None:
    """An ETag usable in ``If-Range`` (weak ones, ``W/"..."``, are not)."""
    return value if value and not value.startswith("W/") else None


def _read_page(head: bytes, stream: Any) -> str:
    data = bytearray(head)
    with contextlib.suppress(Exception):
        for block in stream:
            data += block
            if len(data) >= MAX_PAGE_BYTES:
                break
    return bytes(data).decode("utf-8", errors="replace")


def _check_space(folder: Path, needed: int, what: str) -> None:
    try:
        free = shutil.disk_usage(folder).free
    except OSError:
        return
    if needed > free:
        raise DownloadError(
            f"not enough free space in {folder} for {what}: {_mb(needed)} more needed, "
            f"{_mb(free)} free"
        )


def _receive(
    partial: Path,
    mode: str,
    head: bytes,
    stream: Any,
    hasher: Any,
    have: int,
    total: int | None,
    what: str,
    show_progress: bool,
    retryable: tuple[type[BaseException], ...],
) -> int | str:
    """Write the body to ``partial``; the final size, or the reason the connection dropped."""
    from tqdm import tqdm

    bar = tqdm(
        total=total,
        initial=have,
        unit="B",
        unit_scale=True,
        unit_divisor=1024,
        desc=what,
        disable=not show_progress,
        leave=False,
    )
    try:
        with partial.open(mode) as fh:
            try:
                block = head
                while True:
                    if block:
                        fh.write(block)
                        hasher.update(block)
                        have += len(block)
                        bar.update(len(block))
                    try:
                        block = next(stream)
                    except StopIteration:
                        break
            except retryable as exc:
                fh.flush()
                return f"{_reason(exc)} after {have} bytes"
            finally:
                with contextlib.suppress(OSError):
                    fh.flush()
                    os.fsync(fh.fileno())
    except OSError as exc:
        if exc.errno == errno.ENOSPC:
            raise DownloadError(
                f"no space left on the device writing {partial} ({have} bytes of {what} kept; "
                "free some space and run again to resume)"
            ) from None
        if exc.errno in (errno.EACCES, errno.EPERM, errno.EROFS):
            raise DownloadError(f"{partial}: not writable ({exc.strerror})") from None
        raise
    finally:
        bar.close()
    return have


# --- the release -----------------------------------------------------------------------------


def read_record(root: Path) -> dict[str, Any]:
    """``ROOT/download.json`` as a dict (empty where absent).

    Raises
    ------
    DownloadError
        When the file exists but is not a JSON object.
    """
    path = root / RECORD_NAME
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise DownloadError(
            f"{path}: unreadable ({exc}); expected the JSON record of an earlier 'dnia download' "
            "(delete it to start afresh)"
        ) from None
    if not isinstance(data, dict):
        raise DownloadError(f"{path}: expected a JSON object")
    return data


def write_record(root: Path, record: dict[str, Any]) -> None:
    """Write ``ROOT/download.json`` atomically."""
    record = {"format": 1, "toolkit_version": __version__, **record}
    atomic_write_text(root / RECORD_NAME, json.dumps(record, indent=2, sort_keys=True) + "\n")


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")


@dataclass
class DownloadResult:
    """What :func:`download_release` did.

    Attributes
    ----------
    root:
        The root laid out (``annotation.csv``, ``audio/``, ``download.json``).
    annotation:
        ``"downloaded"`` or ``"kept"`` (already present with the pinned sha256).
    archive:
        ``"downloaded"``, ``"reused"`` (a complete verified archive was there),
        ``"skipped"`` (``annotation_only``) or ``"present"`` (already ingested).
    archive_sha256:
        The archive's sha256 (``None`` where no archive was handled).
    recorded:
        True when this run recorded the archive's sha256 for the first time.
    clips:
        Audio files laid out in ``audio/`` by this run.
    """

    root: Path
    annotation: str = "kept"
    archive: str = "skipped"
    archive_sha256: str | None = None
    recorded: bool = False
    clips: int = 0
    notes: list[str] = field(default_factory=list)


def download_release(
    target: str | Path | None = None,
    *,
    annotation_only: bool = False,
    force: bool = False,
    keep_archive: bool = False,
    github_base: str | None = None,
    drive_base: str | None = None,
    timeout: float | tuple[float, float] = DEFAULT_TIMEOUT,
    retries: int = DEFAULT_RETRIES,
    backoff: float = DEFAULT_BACKOFF_S,
    show_progress: bool | None = None,
    log: Callable[[str], None] | None = None,
) -> DownloadResult:
    """Download the release into the root ``target`` and lay it out (DESIGN.md section 3).

    Steps: the pinned annotation (verified against :data:`ANNOTATION_SHA256`),
    then the audio archive from Google Drive (verified against
    :data:`AUDIO_ARCHIVE_SHA256` or the sha256 recorded in ``download.json``
    by the first download, which this run records if there is none), then
    :func:`dnia.ingest.ingest` of the archive with that annotation.  The
    archive is removed after a successful ingest unless ``keep_archive``.
    Partial files wait in ``target/.partial/`` and the next run resumes them.

    Parameters
    ----------
    target:
        The root; default :func:`default_target` (``DNIA_DATA_DIR`` or the
        per-user data folder).
    annotation_only:
        Fetch and install ``annotation.csv`` only.
    force:
        Download again even what is present and verified (a partial is
        discarded); the recorded archive sha256 is still checked.
    keep_archive:
        Keep the verified archive in ``target/.partial/``.
    github_base, drive_base:
        Base URLs instead of the real hosts (or :data:`ENV_GITHUB_BASE`, :data:`ENV_DRIVE_BASE`).
    timeout, retries, backoff, show_progress:
        As :func:`fetch`.
    log:
        Called with one line per step (default: nothing).
    """
    from dnia import ingest as ingest_mod

    say = log or (lambda _line: None)
    root = Path(target) if target is not None else default_target()
    created = not root.exists()
    ensure_writable(root)
    staging = root / STAGING_DIR
    ensure_writable(staging)
    record = read_record(root)
    result = DownloadResult(root=root)
    session = make_session()
    opts = dict(
        session=session,
        timeout=timeout,
        retries=retries,
        backoff=backoff,
        show_progress=show_progress,
    )
    installed = root / ingest_mod.ANNOTATION
    audio_dir = root / ingest_mod.AUDIO_DIR
    have_release_annotation = installed.is_file() and sha256_file(installed) == ANNOTATION_SHA256
    if not force:
        # Never replace what the user put there without being asked.
        if installed.is_file() and not have_release_annotation:
            raise DownloadError(
                f"{installed}: not the release's annotation (its sha256 differs from the pinned "
                "one); pass --force to replace it, or choose another folder with --to"
            )
        laid_out = record.get("audio_archive", {}).get("ingested_at")
        if not annotation_only and not laid_out and audio_dir.is_dir() and any(audio_dir.iterdir()):
            raise DownloadError(
                f"{audio_dir}: holds audio that 'dnia download' did not lay out; pass --force to "
                "replace it, or choose another folder with --to"
            )
    try:
        a_url = annotation_url(github_base)
        if not force and have_release_annotation:
            say(f"annotation  {installed} already present, sha256 verified")
        else:
            staged = staging / ingest_mod.ANNOTATION
            if force:
                staged.with_name(staged.name + PARTIAL_SUFFIX).unlink(missing_ok=True)
            say(f"annotation  {a_url}")
            got = fetch(a_url, staged, sha256=ANNOTATION_SHA256, what="annotation.csv", **opts)
            # Verified: install it now (an atomic rename: the staging folder is inside the
            # root), so a failure later leaves a root with the release's annotation.
            os.replace(staged, installed)
            fsync_dir(root)
            result.annotation = "downloaded"
            say(f"            {got.bytes} bytes, sha256 {got.sha256} (pinned) OK")
        previous = record.get("annotation", {})
        record["annotation"] = {
            "url": a_url,
            "repository": ANNOTATION_REPO,
            "commit": ANNOTATION_COMMIT,
            "path": ANNOTATION_PATH,
            "sha256": ANNOTATION_SHA256,
            "bytes": installed.stat().st_size,
            "downloaded_at": _now()
            if result.annotation == "downloaded"
            else previous.get("downloaded_at"),
        }
        write_record(root, record)
        if annotation_only:
            return result

        arec = dict(record.get("audio_archive", {}))
        known = AUDIO_ARCHIVE_SHA256 or arec.get("sha256")
        if (
            not force
            and arec.get("ingested_at")
            and known
            and arec.get("sha256") == known
            and audio_dir.is_dir()
            and any(audio_dir.iterdir())
        ):
            result.archive = "present"
            result.archive_sha256 = known
            say(f"audio       {audio_dir} already laid out from archive sha256 {known}")
            write_record(root, record)
            return result

        archive = staging / ARCHIVE_NAME
        v_url = audio_url(drive_base)
        if force:
            archive.unlink(missing_ok=True)
            archive.with_name(archive.name + PARTIAL_SUFFIX).unlink(missing_ok=True)
        if archive.is_file() and known and sha256_file(archive) == known:
            result.archive = "reused"
            digest = known
            say(f"audio       {archive} already downloaded, sha256 verified")
        else:
            archive.unlink(missing_ok=True)
            say(f"audio       {v_url}")
            try:
                got = fetch(
                    v_url, archive, sha256=known, what="the audio archive", drive=True, **opts
                )
            except ChecksumError as exc:
                if AUDIO_ARCHIVE_SHA256 is None and known:
                    raise ChecksumError(
                        f"{exc}; {known} was recorded in {root / RECORD_NAME} by the first "
                        "download: either this transfer is corrupt (run again) or the archive "
                        f"on Google Drive changed (delete {root / RECORD_NAME} to accept it)"
                    ) from None
                raise
            digest = got.sha256
            result.archive = "downloaded"
            where = "pinned" if AUDIO_ARCHIVE_SHA256 else ("recorded" if known else "new")
            resumed = f", resumed at byte {', '.join(map(str, got.resumed_from))}"
            say(
                f"            {got.bytes} bytes, sha256 {digest} ({where})"
                + (resumed if got.resumed_from else "")
            )
            arec.update(
                url=v_url,
                drive_file_id=AUDIO_DRIVE_ID,
                filename=got.filename,
                bytes=got.bytes,
                downloaded_at=_now(),
            )
            if not known:
                arec.update(sha256=digest, first_downloaded_at=arec["downloaded_at"])
                result.recorded = True
                say(
                    f"            sha256 recorded in {root / RECORD_NAME} (it is not published; "
                    "later downloads must match it)"
                )
            arec.pop("ingested_at", None)
            record["audio_archive"] = arec
            write_record(root, record)
        result.archive_sha256 = digest

        say(f"ingest      {archive} -> {root}")
        laid = ingest_mod.ingest(
            archive, root, annotation=installed, force=True, show_progress=show_progress
        )
        result.clips = laid.audio_files
        result.notes.extend(laid.notes)
        say(f"            {laid.audio_files} audio files in {audio_dir}")
        arec = dict(record.get("audio_archive", {}))
        arec["ingested_at"] = _now()
        record["audio_archive"] = arec
        write_record(root, record)
        if not keep_archive:
            archive.unlink(missing_ok=True)
        return result
    finally:
        session.close()
        _tidy(staging)
        if created:
            _tidy(root)  # a root this run created and left empty (it failed) goes too


def _tidy(folder: Path) -> None:
    """Remove ``folder`` if it is empty (the staging folder once nothing waits in it)."""
    with contextlib.suppress(OSError):
        folder.rmdir()
