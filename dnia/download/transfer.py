"""One verified, resumable HTTP transfer (:func:`fetch`): streamed, hashed, renamed only when complete."""

from __future__ import annotations

import contextlib
import errno
import hashlib
import json
import os
import re
import shutil
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from dnia.download.names import (
    CHUNK_BYTES,
    DEFAULT_BACKOFF_S,
    DEFAULT_RETRIES,
    DEFAULT_TIMEOUT,
    MAX_DRIVE_HOPS,
    MAX_PAGE_BYTES,
    PARTIAL_SUFFIX,
    USER_AGENT,
    ChecksumError,
    DownloadError,
)
from dnia.download.pages import (
    _content_range,
    _filename,
    _looks_like_html,
    drive_confirmation_url,
    page_title,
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
