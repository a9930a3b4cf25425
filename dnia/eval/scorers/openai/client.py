"""The HTTP side of the ``openai:`` backend: a retrying JSON client, endpoint choice, threads.

The base URL comes from ``base_url=`` (``--base-url``), else the environment
variable ``OPENAI_BASE_URL``, else ``https://api.openai.com/v1``.  The API key
comes from the environment variable ``OPENAI_API_KEY`` only; it is sent in
the ``Authorization`` header and never written to any result, identity, log
record or error message (a server's error text that quotes it is redacted).

Failures
--------
Requests run on ``concurrency`` threads (:func:`run_ordered`).  429, 5xx, a
dropped connection, a timeout and a truncated body are retried up to
``max_retries`` times with exponential backoff (``backoff * 2**attempt``
seconds, capped at ``max_backoff``) and jitter (a random 50-100 % of that); a
``Retry-After`` header (seconds or an HTTP date) is honoured instead, plus up
to 10 % jitter.  Any other 4xx stops the run at once with the server's
message; 404 and 405 raise :class:`NotFound` (the ``auto`` endpoint then
uses chat).
"""

from __future__ import annotations

import email.utils
import logging
import math
import os
import random
import threading
import time
from collections.abc import Callable
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from typing import Any
from urllib.parse import urlsplit, urlunsplit

import requests

from dnia.errors import DniaError

# The backend's logger, as before the client had a module of its own.
log = logging.getLogger("dnia.eval.scorers.openai.scorer")

ENV_BASE_URL = "OPENAI_BASE_URL"
ENV_API_KEY = "OPENAI_API_KEY"
DEFAULT_BASE_URL = "https://api.openai.com/v1"
ENDPOINTS: tuple[str, ...] = ("auto", "completions", "chat")

#: The longest ``Retry-After`` the client waits (seconds); a longer one stops the run.
MAX_RETRY_AFTER_S = 600.0


class NotFound(Exception):
    """The endpoint answered 404 or 405 (the ``auto`` endpoint then tries chat)."""


class Refused(DniaError):
    """A 4xx other than 404, 405 and 429: the server refused the request (``message``: its reason)."""

    def __init__(self, text: str, status: int, message: str) -> None:
        super().__init__(text)
        self.status = status
        self.message = message


class Retryable(Exception):
    def __init__(self, reason: str, delay: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.delay = delay


def check_positive_int(name: str, value: Any, minimum: int = 1) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise DniaError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def check_positive_float(name: str, value: Any, allow_zero: bool = False) -> float:
    try:
        x = float(value)
    except (TypeError, ValueError):
        raise DniaError(f"{name} must be a number of seconds, got {value!r}") from None
    if not math.isfinite(x) or x < 0 or (x == 0 and not allow_zero):
        raise DniaError(f"{name} must be a positive number of seconds, got {value!r}")
    return x


def public_url(url: str) -> str:
    """``url`` without user info, query or fragment (what identities and messages show)."""
    parts = urlsplit(url)
    host = parts.hostname or ""
    if parts.port:
        host = f"{host}:{parts.port}"
    return urlunsplit((parts.scheme, host, parts.path, "", ""))


def parse_retry_after(value: str | None, now: float | None = None) -> float | None:
    """Seconds to wait from a ``Retry-After`` header (delta-seconds or an HTTP date), or None."""
    if not value:
        return None
    value = value.strip()
    try:
        seconds = float(value)
    except ValueError:
        try:
            when = email.utils.parsedate_to_datetime(value)
        except (TypeError, ValueError):
            return None
        if when is None:
            return None
        seconds = when.timestamp() - (time.time() if now is None else now)
    if not math.isfinite(seconds):
        return None
    return max(0.0, seconds)


class OpenAIClient:
    """A small retrying JSON client for an OpenAI-compatible server (module docstring).

    Parameters
    ----------
    model:
        The model name (for messages).
    base_url:
        The API root (``http://127.0.0.1:8000/v1``); ``None`` for the environment or OpenAI.
    timeout:
        Seconds to wait for a response.
    max_retries:
        Retries after the first attempt on retryable failures.
    backoff, max_backoff:
        The first backoff delay and the cap (seconds).
    spec:
        How messages name the model (default ``openai:MODEL``).
    """

    def __init__(
        self,
        model: str,
        *,
        spec: str | None = None,
        base_url: str | None = None,
        timeout: float = 60.0,
        max_retries: int = 6,
        backoff: float = 0.5,
        max_backoff: float = 30.0,
    ) -> None:
        self.model = model
        self.spec = spec or f"openai:{model}"
        url = base_url or os.environ.get(ENV_BASE_URL) or DEFAULT_BASE_URL
        parts = urlsplit(url.strip())
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise DniaError(
                f"{self.spec}: base URL {public_url(url)!r} is not an http(s) URL "
                f"(expected e.g. http://127.0.0.1:8000/v1)"
            )
        self.base_url = url.strip().rstrip("/")
        self.public_base_url = public_url(self.base_url)
        self.timeout = check_positive_float("timeout", timeout)
        self.max_retries = check_positive_int("max_retries", max_retries, 0)
        self.backoff = check_positive_float("backoff", backoff, allow_zero=True)
        self.max_backoff = check_positive_float("max_backoff", max_backoff, allow_zero=True)
        self._key = os.environ.get(ENV_API_KEY) or None
        if self._key is None and urlsplit(self.base_url).hostname == "api.openai.com":
            raise DniaError(
                f"{self.spec}: set the environment variable {ENV_API_KEY} "
                f"(the key is read from the environment only)"
            )
        self._local = threading.local()
        self.stop = threading.Event()

    def __repr__(self) -> str:  # never show the key
        return f"OpenAIClient(model={self.model!r}, base_url={self.public_base_url!r})"

    def redact(self, text: str) -> str:
        """``text`` with the API key (if any) replaced by ``***``."""
        if self._key and self._key in text:
            text = text.replace(self._key, "***")
        return text

    @property
    def api_root(self) -> str:
        """The server root: the base URL without a trailing ``/v1``."""
        base = self.base_url
        return base[: -len("/v1")] if base.endswith("/v1") else base

    def _session(self):
        session = getattr(self._local, "session", None)
        if session is None:
            session = requests.Session()
            session.headers["Content-Type"] = "application/json"
            if self._key:
                session.headers["Authorization"] = f"Bearer {self._key}"
            self._local.session = session
        return session

    def _delay(self, attempt: int) -> float:
        base = min(self.max_backoff, self.backoff * (2**attempt))
        return base * random.uniform(0.5, 1.0)

    def post(self, url: str, body: dict[str, Any], *, what: str) -> dict[str, Any]:
        """POST ``body`` as JSON to ``url`` with retries; the decoded JSON object.

        Raises
        ------
        NotFound
            On 404 or 405.
        DniaError
            On any other 4xx, a non-JSON answer, or when the retries are spent.
        """
        last = ""
        for attempt in range(self.max_retries + 1):
            if self.stop.is_set():
                raise DniaError(f"{self.spec}: stopped ({what})")
            try:
                return self._post_once(url, body, what=what)
            except Retryable as exc:
                last = exc.reason
                if attempt == self.max_retries:
                    break
                delay = exc.delay if exc.delay is not None else self._delay(attempt)
                log.info(
                    "%s: %s: %s; retry %d of %d in %.2f s",
                    self.spec,
                    what,
                    exc.reason,
                    attempt + 1,
                    self.max_retries,
                    delay,
                )
                if self.stop.wait(delay):
                    raise DniaError(f"{self.spec}: stopped ({what})") from None
            except requests.RequestException as exc:  # not a connection problem: a bad request
                raise DniaError(
                    f"{self.spec}: request to {public_url(url)} failed: "
                    f"{self.redact(type(exc).__name__)}"
                ) from None
        raise DniaError(
            f"{self.spec}: {what} at {public_url(url)} gave up after "
            f"{self.max_retries + 1} attempts; last: {last}"
        )

    def _post_once(self, url: str, body: dict[str, Any], *, what: str) -> dict[str, Any]:
        try:
            response = self._session().post(url, json=body, timeout=self.timeout)
        except (
            requests.ConnectionError,
            requests.Timeout,
            requests.exceptions.ChunkedEncodingError,
            requests.exceptions.ContentDecodingError,
        ) as exc:
            raise Retryable(f"connection problem ({type(exc).__name__})") from None
        status = response.status_code
        if status == 200:
            try:
                data = response.json()
            except ValueError:
                raise Retryable("the response body is not complete JSON") from None
            if not isinstance(data, dict):
                raise DniaError(
                    f"{self.spec}: {public_url(url)} answered JSON that is not an object"
                )
            return data
        if status == 429 or 500 <= status < 600:
            delay = parse_retry_after(response.headers.get("Retry-After"))
            if delay is not None:
                if delay > MAX_RETRY_AFTER_S:
                    raise DniaError(
                        f"{self.spec}: {public_url(url)} answered {status} and asks to "
                        f"wait {delay:.0f} s (Retry-After), longer than {MAX_RETRY_AFTER_S:.0f} s"
                    )
                delay *= random.uniform(1.0, 1.1)
            raise Retryable(f"HTTP {status}", delay)
        if status in (404, 405):
            raise NotFound(f"HTTP {status}: {self.redact(_error_text(response))}")
        message = self.redact(_error_text(response))
        raise Refused(
            f"{self.spec}: {public_url(url)} answered HTTP {status} to the {what} "
            f"request: {message}",
            status,
            message,
        )


def _error_text(response: Any) -> str:
    """The server's error message (OpenAI's ``{"error": {"message": ...}}`` or the body start)."""
    try:
        data = response.json()
    except ValueError:
        data = None
    if isinstance(data, dict):
        err = data.get("error")
        if isinstance(err, dict) and err.get("message"):
            return " ".join(str(err["message"]).split())[:300]
        if isinstance(err, str):
            return " ".join(err.split())[:300]
        if data.get("message"):
            return " ".join(str(data["message"]).split())[:300]
    text = " ".join((response.text or "").split())
    return text[:300] or "(no body)"


def run_ordered(fn: Callable[[int], Any], n: int, concurrency: int, stop: threading.Event):
    """``[fn(0), ..., fn(n-1)]`` on up to ``concurrency`` threads; the first error stops the rest."""
    if n == 0:
        return []
    if concurrency == 1 or n == 1:
        return [fn(i) for i in range(n)]
    out: list[Any] = [None] * n
    pool = ThreadPoolExecutor(max_workers=min(concurrency, n), thread_name_prefix="dnia-openai")
    try:
        futures = [pool.submit(fn, i) for i in range(n)]
        done, _ = wait(futures, return_when=FIRST_EXCEPTION)
        failed = [f for f in futures if f in done and f.exception() is not None]
        if failed:
            stop.set()
            raise failed[0].exception()  # the earliest item's error, whatever finished first
        for i, future in enumerate(futures):
            out[i] = future.result()
    except BaseException:
        stop.set()  # a failure or an interrupt: in-flight requests stop retrying
        raise
    finally:
        pool.shutdown(wait=True, cancel_futures=True)
        stop.clear()
    return out


class Endpoint:
    """Shared endpoint selection (``auto`` probes completions once, then sticks)."""

    def __init__(self, client: OpenAIClient, endpoint: str) -> None:
        if endpoint not in ENDPOINTS:
            raise DniaError(f"endpoint must be one of {', '.join(ENDPOINTS)}, got {endpoint!r}")
        self.client = client
        self.requested = endpoint
        self._chosen: str | None = None if endpoint == "auto" else endpoint
        self._lock = threading.Lock()

    def chosen(self) -> str:
        """``completions`` or ``chat``; ``auto`` sends one 1-token completions probe."""
        with self._lock:
            if self._chosen is None:
                try:
                    self.client.post(
                        self.client.base_url + "/completions",
                        {
                            "model": self.client.model,
                            "prompt": "Answer:",
                            "max_tokens": 1,
                            "temperature": 0,
                        },
                        what="completions probe",
                    )
                    self._chosen = "completions"
                except NotFound as exc:
                    log.info(
                        "openai:%s: no completions endpoint (%s); using chat",
                        self.client.model,
                        exc,
                    )
                    self._chosen = "chat"
            return self._chosen
