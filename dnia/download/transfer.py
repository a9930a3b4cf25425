"""One verified, resumable HTTP transfer (:func:`fetch`): streamed, hashed, renamed only when complete."""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import re
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from dnia.download.body import check_space, drop_reason, hash_prefix, receive_body
from dnia.download.errors import ChecksumError, DownloadError
from dnia.download.pages import (
    _content_range,
    _filename,
    _looks_like_html,
    drive_confirmation_url,
    page_title,
)
from dnia.download.settings import (
    CHUNK_BYTES,
    DEFAULT_BACKOFF_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT,
    MAX_DRIVE_HOPS,
    MAX_PAGE_BYTES,
    PARTIAL_SUFFIX,
    USER_AGENT,
)
from dnia.fsutil import atomic_write_text, fsync_dir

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
    import requests  # deferred: requests, which 'dnia download --help' does not load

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
    if retries < 0:
        raise ValueError(f"retries must be >= 0, not {retries}")
    dest = Path(dest)
    ensure_writable(dest.parent)
    own_session = session is None
    session = session or make_session()
    transfer = _Transfer(
        url,
        dest,
        what=what or dest.name,
        drive=drive,
        session=session,
        timeout=timeout,
        retries=retries,
        backoff=backoff,
        show_progress=show_progress,
    )
    try:
        hasher, size = transfer.receive()
    finally:
        if own_session:
            session.close()
    return transfer.finish(hasher, size, sha256)


class _Transfer:
    """One :func:`fetch`: its settings and what carries over from one request to the next.

    Each request either ends the transfer (the body received in full) or asks
    for another one (a retry after a drop, a confirmation page, a partial
    that had to be discarded); :meth:`receive` loops until one ends it.
    """

    def __init__(
        self,
        url: str,
        dest: Path,
        *,
        what: str,
        drive: bool,
        session: Any,
        timeout: float | tuple[float, float],
        retries: int,
        backoff: float,
        show_progress: bool | None,
    ) -> None:
        import requests  # deferred: requests, which 'dnia download --help' does not load
        import urllib3  # deferred: with requests

        #: The ``requests`` module, imported when a transfer starts.
        self.requests: Any = requests
        self.url = url
        self.dest = dest
        self.what = what
        self.drive = drive
        self.session = session
        self.timeout = timeout
        self.retries = retries
        self.backoff = backoff
        self.show_progress = show_progress
        self.partial = dest.with_name(dest.name + PARTIAL_SUFFIX)
        self.meta_path = dest.with_name(dest.name + PARTIAL_SUFFIX + ".json")
        self.retryable: tuple[type[BaseException], ...] = (
            requests.ConnectionError,
            requests.Timeout,
            requests.exceptions.ChunkedEncodingError,
            urllib3.exceptions.HTTPError,
        )
        #: The URL asked next (a confirmation page leads to another).
        self.current = url
        self.failures = 0
        self.hops = 0
        self.resumed: list[int] = []
        self.filename: str | None = None
        # What the partial file is a prefix of (size and validators of the first answer),
        # kept beside it so a later run resumes only the same remote file.
        self.meta: dict[str, Any] = _read_meta(self.meta_path) if self.partial.exists() else {}
        self.known_total: int | None = self.meta.get("total")

    # --- state ---------------------------------------------------------------------------

    def discard(self) -> None:
        """Remove the partial file and what it was a prefix of: the next request starts over."""
        self.partial.unlink(missing_ok=True)
        self.meta_path.unlink(missing_ok=True)
        self.meta.clear()
        self.known_total = None

    def wait_or_give_up(self, reason: str) -> None:
        """Count one failure and sleep before the retry, or raise once ``retries`` are spent."""
        self.failures += 1
        if self.failures > self.retries:
            kept = self.partial.stat().st_size if self.partial.exists() else 0
            keep = f"; {kept} bytes kept in {self.partial}, run again to resume" if kept else ""
            raise DownloadError(
                f"downloading {self.what} from {self.url} failed after {self.failures} tries: "
                f"{reason}{keep}"
            )
        time.sleep(min(30.0, self.backoff * 2 ** (self.failures - 1)))

    # --- the requests --------------------------------------------------------------------

    def receive(self) -> tuple[Any, int]:
        """Request until the whole body is in the partial file; its hasher and size in bytes."""
        while True:
            offset = self.partial.stat().st_size if self.partial.is_file() else 0
            resp = self._get(offset)
            if resp is None:
                continue
            with contextlib.closing(resp):
                done = self._answer(resp, offset)
            if done is not None:
                return done

    def _get(self, offset: int) -> Any:
        """The answer to a request for the bytes from ``offset`` on, or ``None`` to retry."""
        headers = {"Accept-Encoding": "identity"}
        if offset:
            headers["Range"] = f"bytes={offset}-"
            validator = self.meta.get("etag") or self.meta.get("last_modified")
            if validator:
                # A server whose file changed answers 200 with all of it.
                headers["If-Range"] = validator
        try:
            return self.session.get(
                self.current,
                headers=headers,
                stream=True,
                timeout=self.timeout,
                allow_redirects=True,
            )
        except self.requests.exceptions.InvalidURL as exc:
            raise DownloadError(f"{self.current}: not a valid URL ({exc})") from None
        except self.requests.exceptions.MissingSchema:
            raise DownloadError(
                f"{self.current}: not a URL (expected http:// or https://)"
            ) from None
        except self.retryable as exc:
            host = urlsplit(self.current).netloc or self.current
            self.wait_or_give_up(f"cannot reach {host} ({drop_reason(exc)}); check the network")
            return None

    def _answer(self, resp: Any, offset: int) -> tuple[Any, int] | None:
        """Handle one answer: the hasher and size when the file is complete, else ``None``."""
        code = resp.status_code
        if code == 416 and offset:
            return self._unsatisfiable(resp, offset)
        if code >= 500 or code == 429:
            self.wait_or_give_up(f"HTTP {code} {resp.reason or ''}".strip() + f" from {resp.url}")
            return None
        if code >= 400:
            raise DownloadError(
                f"HTTP {code} {resp.reason or ''}".strip()
                + f" from {resp.url}; expected {self.what}"
            )
        stream = resp.raw.stream(CHUNK_BYTES, decode_content=False)
        try:
            head = next(stream, b"")
        except self.retryable as exc:
            self.wait_or_give_up(drop_reason(exc))
            return None
        if _looks_like_html(resp.headers.get("Content-Type", ""), head):
            self._follow_page(resp, head, stream)
            return None
        self.hops = 0  # the file itself: count confirmation pages afresh after a drop
        start = self._resume(resp, offset) if code == 206 else self._start_afresh(resp)
        if start is None:
            return None
        hasher, have, mode, total = start
        self.known_total = total if total is not None else self.known_total
        self.filename = _filename(resp.headers.get("Content-Disposition", "")) or self.filename
        if total is not None:
            check_space(self.partial.parent, total - have, self.what)
        got = receive_body(
            self.partial,
            mode,
            head,
            stream,
            hasher,
            have,
            total,
            self.what,
            self.show_progress,
            self.retryable,
        )
        if isinstance(got, str):  # the connection dropped; resume
            if self.partial.is_file() and self.partial.stat().st_size > offset:
                self.failures = 0
            self.wait_or_give_up(got)
            return None
        return hasher, got

    def _unsatisfiable(self, resp: Any, offset: int) -> tuple[Any, int] | None:
        """HTTP 416 to ``Range: bytes=offset-``: complete already, or a partial to discard."""
        m = re.fullmatch(r"bytes\s+\*/(\d+)", resp.headers.get("Content-Range", ""))
        if m and int(m.group(1)) == offset and self.known_total in (None, offset):
            # An earlier run received every byte but stopped before the rename.
            hasher, size = hash_prefix(self.partial)
            self.known_total = offset
            return hasher, size
        self.discard()  # longer than the file: not a prefix of it
        self.wait_or_give_up("the server refused to resume (HTTP 416)")
        return None

    def _follow_page(self, resp: Any, head: bytes, stream: Any) -> None:
        """An HTML page where the file was expected: Drive's confirmation page, or an error."""
        text = _read_page(head, stream)
        if not self.drive:
            title = page_title(text)
            title = f" ('{title}')" if title else ""
            raise DownloadError(
                f"got an HTML page{title} from {resp.url} where {self.what} was expected; "
                "nothing was saved"
            )
        self.hops += 1
        if self.hops > MAX_DRIVE_HOPS:
            raise DownloadError(
                f"Google Drive kept answering {self.url} with HTML pages ({self.hops} in a row, "
                f"'{page_title(text)}') instead of {self.what}; nothing was saved"
            )
        self.current = drive_confirmation_url(
            resp.url, text, self.requests.utils.dict_from_cookiejar(self.session.cookies)
        )

    def _resume(self, resp: Any, offset: int) -> tuple[Any, int, str, int] | None:
        """A 206 answer: the hasher and size so far, mode and total, or ``None`` to start over."""
        cr = _content_range(resp.headers.get("Content-Range", ""))
        if cr is None or cr[0] != offset:
            # Not the bytes we asked for: discard the partial and start over.
            self.discard()
            self.wait_or_give_up(
                f"the server answered Range bytes={offset}- with Content-Range "
                f"{resp.headers.get('Content-Range')!r}"
            )
            return None
        total = cr[2]
        if self.known_total is not None and total != self.known_total:
            # The partial belongs to another version of the file: start over.
            self.discard()
            self.wait_or_give_up(
                f"{self.what} changed on the server ({self.known_total} then {total} bytes)"
            )
            return None
        hasher, have = hash_prefix(self.partial)
        self.resumed.append(offset)
        return hasher, have, "ab", total

    def _start_afresh(self, resp: Any) -> tuple[Any, int, str, int | None]:
        """A 200 answer: a new hasher, no bytes yet, mode and total; its size and validators kept."""
        length = resp.headers.get("Content-Length")
        total = int(length) if length and length.isdigit() else None
        # A fresh start: remember what this file is, for a later resume.
        self.meta.clear()
        self.meta.update(
            url=self.url,
            total=total,
            etag=_strong_etag(resp.headers.get("ETag")),
            last_modified=resp.headers.get("Last-Modified"),
        )
        atomic_write_text(self.meta_path, json.dumps(self.meta) + "\n")
        return hashlib.sha256(), 0, "wb", total

    # --- the end -------------------------------------------------------------------------

    def finish(self, hasher: Any, size: int, sha256: str | None) -> Fetched:
        """Check the size and sha256 of the complete partial file and rename it onto ``dest``."""
        if self.known_total is not None and size != self.known_total:
            self.discard()
            raise DownloadError(
                f"{self.what}: received {size} bytes of {self.known_total} from {self.url}; "
                "run again"
            )
        digest = hasher.hexdigest()
        if sha256 is not None and digest != sha256.lower():
            self.discard()
            raise ChecksumError(
                f"{self.what} from {self.url}: sha256 {digest} but expected {sha256}; "
                "the bad file was removed"
            )
        os.replace(self.partial, self.dest)
        self.meta_path.unlink(missing_ok=True)
        fsync_dir(self.dest.parent)
        return Fetched(self.dest, digest, size, self.current, self.filename, tuple(self.resumed))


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
