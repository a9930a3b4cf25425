"""The ``openai:`` backend: any server speaking the OpenAI completions or chat protocol.

OpenAI itself, vLLM, llama.cpp's server and others.  The base URL comes from
``base_url=`` (``--base-url``), else the environment variable
``OPENAI_BASE_URL``, else ``https://api.openai.com/v1``.  The API key comes
from the environment variable ``OPENAI_API_KEY`` only; it is sent in the
``Authorization`` header and never written to any result, identity, log
record or error message (a server's error text that quotes it is redacted).

Scoring (:class:`OpenAIScorer`)
-------------------------------
The completions endpoint (``POST {base}/completions``) with ``max_tokens: 1``,
``temperature: 0``, ``logprobs: top_logprobs`` (5 by default, OpenAI's
maximum) and, as the paper did, a ``logit_bias`` of 100 on the five letter
tokens.  The five log-probabilities are read from the first position's
``top_logprobs``: the token ``" A"`` (or ``"A"`` where the server gives no
spaced form) for each letter; in chat ``"A"`` first, then ``" A"``.  An equal bias on all five letters does not
change rho (their normalised distribution), but the log-probabilities the
server reports are those of the biased distribution (they sum to about 1).

Where the letter token ids come from, in order: ``letter_token_ids=`` (five
ints); the paper's Table "Logit Bias Settings" (ids 362, 426, 356, 423, 469:
``" A"`` .. ``" E"`` in the ``cl100k_base`` encoding) for the models of
:data:`PAPER_LETTER_IDS`; the server's ``/tokenize`` endpoint beside the API
root (vLLM and llama.cpp have one: ``{base without /v1}/tokenize``), taken
only when each letter is a single token; otherwise no bias (and then every
letter must still be among the ``top_logprobs`` the server returns, else the
scorer stops: raise ``top_logprobs`` where the server allows more than 5).
``logit_bias=False`` turns the bias off.

The chat endpoint (``POST {base}/chat/completions``, the prompt as one user
message, ``logprobs: true, top_logprobs``) is used with ``endpoint="chat"``,
or with ``endpoint="auto"`` (the default) when the completions endpoint
answers 404 or 405 (probed once).  In chat the letters are the first tokens
of the reply, so the bias goes on ``"A"`` .. ``"E"`` (no space).

Failures
--------
Requests run on ``concurrency`` threads (default 4).  429, 5xx, a dropped
connection, a timeout and a truncated body are retried up to ``max_retries``
times with exponential backoff (``backoff * 2**attempt`` seconds, capped at
``max_backoff``) and jitter (a random 50-100 % of that); a ``Retry-After``
header (seconds or an HTTP date) is honoured instead, plus up to 10 % jitter.
Any other 4xx stops the run at once with the server's message.  A response
without usable log-probabilities (none, or the letters not among them) stops
the run with a clear error instead of reporting chance-level results.
Results are returned in item order, each item exactly once.
"""

from __future__ import annotations

import email.utils
import logging
import math
import os
import random
import threading
import time
from collections.abc import Callable, Sequence
from concurrent.futures import FIRST_EXCEPTION, ThreadPoolExecutor, wait
from typing import Any
from urllib.parse import urlsplit, urlunsplit

from dnia.errors import DniaError
from dnia.eval.scorers.base import Generator, Scorer
from dnia.prompting.item import PromptItem
from dnia.vocabulary import LETTERS

log = logging.getLogger(__name__)

ENV_BASE_URL = "OPENAI_BASE_URL"
ENV_API_KEY = "OPENAI_API_KEY"
DEFAULT_BASE_URL = "https://api.openai.com/v1"
ENDPOINTS: tuple[str, ...] = ("auto", "completions", "chat")

#: The paper's logit-bias token ids (" A" .. " E", cl100k_base) for the models that use them.
PAPER_LETTER_IDS: dict[str, tuple[int, ...]] = {
    "gpt-3.5-turbo-instruct": (362, 426, 356, 423, 469),
}

#: The bias the paper put on each letter token.
LOGIT_BIAS = 100

#: The longest ``Retry-After`` the client waits (seconds); a longer one stops the run.
MAX_RETRY_AFTER_S = 600.0


class _NotFound(Exception):
    """The endpoint answered 404 or 405 (the ``auto`` endpoint then tries chat)."""


class _Retryable(Exception):
    def __init__(self, reason: str, delay: float | None = None) -> None:
        super().__init__(reason)
        self.reason = reason
        self.delay = delay


def _check_positive_int(name: str, value: Any, minimum: int = 1) -> int:
    if not isinstance(value, int) or isinstance(value, bool) or value < minimum:
        raise DniaError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value


def _check_positive_float(name: str, value: Any, allow_zero: bool = False) -> float:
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
    """

    def __init__(
        self,
        model: str,
        *,
        base_url: str | None = None,
        timeout: float = 60.0,
        max_retries: int = 6,
        backoff: float = 0.5,
        max_backoff: float = 30.0,
    ) -> None:
        self.model = model
        url = base_url or os.environ.get(ENV_BASE_URL) or DEFAULT_BASE_URL
        parts = urlsplit(url.strip())
        if parts.scheme not in ("http", "https") or not parts.hostname:
            raise DniaError(
                f"openai:{model}: base URL {public_url(url)!r} is not an http(s) URL "
                f"(expected e.g. http://127.0.0.1:8000/v1)"
            )
        self.base_url = url.strip().rstrip("/")
        self.public_base_url = public_url(self.base_url)
        self.timeout = _check_positive_float("timeout", timeout)
        self.max_retries = _check_positive_int("max_retries", max_retries, 0)
        self.backoff = _check_positive_float("backoff", backoff, allow_zero=True)
        self.max_backoff = _check_positive_float("max_backoff", max_backoff, allow_zero=True)
        self._key = os.environ.get(ENV_API_KEY) or None
        if self._key is None and urlsplit(self.base_url).hostname == "api.openai.com":
            raise DniaError(
                f"openai:{model}: set the environment variable {ENV_API_KEY} "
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
            import requests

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
        _NotFound
            On 404 or 405.
        DniaError
            On any other 4xx, a non-JSON answer, or when the retries are spent.
        """
        import requests

        last = ""
        for attempt in range(self.max_retries + 1):
            if self.stop.is_set():
                raise DniaError(f"openai:{self.model}: stopped ({what})")
            try:
                return self._post_once(url, body, what=what)
            except _Retryable as exc:
                last = exc.reason
                if attempt == self.max_retries:
                    break
                delay = exc.delay if exc.delay is not None else self._delay(attempt)
                log.info(
                    "openai:%s: %s: %s; retry %d of %d in %.2f s",
                    self.model,
                    what,
                    exc.reason,
                    attempt + 1,
                    self.max_retries,
                    delay,
                )
                if self.stop.wait(delay):
                    raise DniaError(f"openai:{self.model}: stopped ({what})") from None
            except requests.RequestException as exc:  # not a connection problem: a bad request
                raise DniaError(
                    f"openai:{self.model}: request to {public_url(url)} failed: "
                    f"{self.redact(type(exc).__name__)}"
                ) from None
        raise DniaError(
            f"openai:{self.model}: {what} at {public_url(url)} gave up after "
            f"{self.max_retries + 1} attempts; last: {last}"
        )

    def _post_once(self, url: str, body: dict[str, Any], *, what: str) -> dict[str, Any]:
        import requests

        try:
            response = self._session().post(url, json=body, timeout=self.timeout)
        except (
            requests.ConnectionError,
            requests.Timeout,
            requests.exceptions.ChunkedEncodingError,
            requests.exceptions.ContentDecodingError,
        ) as exc:
            raise _Retryable(f"connection problem ({type(exc).__name__})") from None
        status = response.status_code
        if status == 200:
            try:
                data = response.json()
            except ValueError:
                raise _Retryable("the response body is not complete JSON") from None
            if not isinstance(data, dict):
                raise DniaError(
                    f"openai:{self.model}: {public_url(url)} answered JSON that is not an object"
                )
            return data
        if status == 429 or 500 <= status < 600:
            delay = parse_retry_after(response.headers.get("Retry-After"))
            if delay is not None:
                if delay > MAX_RETRY_AFTER_S:
                    raise DniaError(
                        f"openai:{self.model}: {public_url(url)} answered {status} and asks to "
                        f"wait {delay:.0f} s (Retry-After), longer than {MAX_RETRY_AFTER_S:.0f} s"
                    )
                delay *= random.uniform(1.0, 1.1)
            raise _Retryable(f"HTTP {status}", delay)
        if status in (404, 405):
            raise _NotFound(f"HTTP {status}: {self.redact(_error_text(response))}")
        raise DniaError(
            f"openai:{self.model}: {public_url(url)} answered HTTP {status} to the {what} "
            f"request: {self.redact(_error_text(response))}"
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


def _run_ordered(fn: Callable[[int], Any], n: int, concurrency: int, stop: threading.Event):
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


class _Endpoint:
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
                except _NotFound as exc:
                    log.info(
                        "openai:%s: no completions endpoint (%s); using chat",
                        self.client.model,
                        exc,
                    )
                    self._chosen = "chat"
            return self._chosen


class OpenAIScorer(Scorer):
    """A-E log-probabilities from an OpenAI-compatible server (see the module docstring).

    Parameters
    ----------
    model:
        The server's model name.
    base_url:
        The API root; default ``OPENAI_BASE_URL`` or OpenAI.
    endpoint:
        ``auto`` (completions, chat where completions is absent), ``completions`` or ``chat``.
    concurrency:
        Requests in flight at once.
    max_retries, timeout, backoff, max_backoff:
        Retry policy (:class:`OpenAIClient`).
    logit_bias:
        Put a bias of 100 on the letter tokens (where their ids are known).
    letter_token_ids:
        The five letter token ids (overrides the table and ``/tokenize``).
    top_logprobs:
        How many top log-probabilities to ask for (OpenAI allows at most 5 in
        completions, 20 in chat; other servers may allow more).
    """

    def __init__(
        self,
        model: str,
        *,
        base_url: str | None = None,
        endpoint: str = "auto",
        concurrency: int = 4,
        max_retries: int = 6,
        timeout: float = 60.0,
        logit_bias: bool = True,
        letter_token_ids: Sequence[int] | None = None,
        top_logprobs: int = 5,
        backoff: float = 0.5,
        max_backoff: float = 30.0,
    ) -> None:
        self.model = model
        self.spec = f"openai:{model}"
        self.client = OpenAIClient(
            model,
            base_url=base_url,
            timeout=timeout,
            max_retries=max_retries,
            backoff=backoff,
            max_backoff=max_backoff,
        )
        self.endpoint = _Endpoint(self.client, endpoint)
        self.concurrency = _check_positive_int("concurrency", concurrency)
        self.top_logprobs = _check_positive_int("top_logprobs", top_logprobs)
        self.use_bias = bool(logit_bias)
        self._given_ids: tuple[int, ...] | None = None
        if letter_token_ids is not None:
            ids = tuple(letter_token_ids)
            if len(ids) != len(LETTERS) or not all(
                isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in ids
            ):
                raise DniaError(
                    f"{self.spec}: letter_token_ids must be five token ids (A..E), got {ids!r}"
                )
            self._given_ids = ids
        self._bias: dict[str, tuple[tuple[int, ...] | None, str]] = {}
        self._lock = threading.Lock()

    # -- bias ---------------------------------------------------------------------------------

    def letter_forms(self, endpoint: str) -> tuple[str, ...]:
        """The letter token texts for ``endpoint``: ``" A"`` (completions) or ``"A"`` (chat)."""
        return tuple((" " + c) if endpoint == "completions" else c for c in LETTERS)

    def bias_ids(self, endpoint: str) -> tuple[tuple[int, ...] | None, str]:
        """``(ids or None, where they came from)`` for ``endpoint`` (module docstring)."""
        with self._lock:
            if endpoint not in self._bias:
                self._bias[endpoint] = self._find_bias_ids(endpoint)
            return self._bias[endpoint]

    def _find_bias_ids(self, endpoint: str) -> tuple[tuple[int, ...] | None, str]:
        if not self.use_bias:
            return None, "off"
        if self._given_ids is not None:
            return self._given_ids, "option letter_token_ids"
        if endpoint == "completions" and self.model in PAPER_LETTER_IDS:
            return PAPER_LETTER_IDS[self.model], "paper table Logit Bias Settings"
        ids = []
        for form in self.letter_forms(endpoint):
            tokens = self._tokenize(form)
            if tokens is None:
                log.info("%s: the server has no /tokenize; scoring without logit bias", self.spec)
                return None, "none (no /tokenize on the server)"
            if len(tokens) != 1:
                log.info(
                    "%s: %r is %d tokens; scoring without logit bias", self.spec, form, len(tokens)
                )
                return None, f"none ({form!r} is not a single token)"
            ids.append(tokens[0])
        return tuple(ids), "server /tokenize"

    def _tokenize(self, text: str) -> list[int] | None:
        """Token ids of ``text`` from the server's ``/tokenize`` (vLLM or llama.cpp form)."""
        body = {
            "model": self.model,
            "prompt": text,
            "content": text,
            "add_special_tokens": False,
            "add_special": False,
        }
        for url in dict.fromkeys(
            [self.client.api_root + "/tokenize", self.client.base_url + "/tokenize"]
        ):
            try:
                data = self.client.post(url, body, what="tokenize")
            except _NotFound:
                continue
            except DniaError as exc:
                log.info("%s: /tokenize failed (%s)", self.spec, exc)
                return None
            tokens = data.get("tokens")
            if isinstance(tokens, list):
                out = []
                for t in tokens:
                    tid = t.get("id") if isinstance(t, dict) else t
                    if not isinstance(tid, int) or isinstance(tid, bool):
                        return None
                    out.append(tid)
                return out
            return None
        return None

    # -- identity and scoring -----------------------------------------------------------------

    def identity(self) -> dict[str, Any]:
        """Backend, model, server, endpoint and the logit bias (never the key)."""
        endpoint = self.endpoint.chosen()
        ids, source = self.bias_ids(endpoint)
        return {
            "backend": "openai",
            "model": self.model,
            "base_url": self.client.public_base_url,
            "endpoint": endpoint,
            "logit_bias": {str(i): LOGIT_BIAS for i in ids} if ids else None,
            "logit_bias_source": source,
            "top_logprobs": self.top_logprobs,
        }

    def _body(self, endpoint: str, prompt: str) -> dict[str, Any]:
        ids, _ = self.bias_ids(endpoint)
        body: dict[str, Any] = {"model": self.model, "max_tokens": 1, "temperature": 0}
        if endpoint == "completions":
            body["prompt"] = prompt
            body["logprobs"] = self.top_logprobs
        else:
            body["messages"] = [{"role": "user", "content": prompt}]
            body["logprobs"] = True
            body["top_logprobs"] = self.top_logprobs
        if ids:
            body["logit_bias"] = {str(i): LOGIT_BIAS for i in ids}
        return body

    def _top(self, endpoint: str, data: dict[str, Any], item: PromptItem) -> dict[str, float]:
        """The first position's ``{token text: logprob}``, or a clear error."""
        where = f"{self.spec}: the server's answer for {item.clip_id} ({item.mode})"
        try:
            choice = data["choices"][0]
            logprobs = choice.get("logprobs")
            if not logprobs:
                raise DniaError(
                    f"{where} has no log-probabilities (logprobs): this server or model does "
                    f"not return them, so A-E cannot be scored (no chance-level filler is used)"
                )
            if endpoint == "completions":
                top = logprobs["top_logprobs"][0]
                pairs = list(top.items()) if isinstance(top, dict) else []
            else:
                top = logprobs["content"][0]["top_logprobs"]
                pairs = [(t["token"], t["logprob"]) for t in top]
        except DniaError:
            raise
        except (KeyError, IndexError, TypeError, AttributeError):
            raise DniaError(
                f"{where} has no usable top log-probabilities (expected "
                + (
                    "choices[0].logprobs.top_logprobs[0]"
                    if endpoint == "completions"
                    else "choices[0].logprobs.content[0].top_logprobs"
                )
                + "): this server does not return them, so A-E cannot be scored"
            ) from None
        out: dict[str, float] = {}
        for token, lp in pairs:
            if isinstance(token, str) and isinstance(lp, (int, float)) and token not in out:
                out[token] = float(lp)
        return out

    def _letters(self, endpoint: str, top: dict[str, float], item: PromptItem) -> list[float]:
        values, missing = [], []
        spaced_first = endpoint == "completions"
        for letter in LETTERS:
            forms = (" " + letter, letter) if spaced_first else (letter, " " + letter)
            for form in forms:
                if form in top:
                    values.append(top[form])
                    break
            else:
                missing.append(letter)
        if missing:
            ids, source = self.bias_ids(endpoint)
            hint = (
                "the logit bias did not bring them to the top: check letter_token_ids"
                if ids
                else f"there is no logit bias ({source}): give letter_token_ids=, use a server "
                f"with /tokenize, or raise top_logprobs (now {self.top_logprobs})"
            )
            raise DniaError(
                f"{self.spec}: the letters {', '.join(missing)} are not among the top "
                f"log-probabilities the server returned for {item.clip_id} ({item.mode}), so A-E "
                f"cannot be scored; {hint}"
            )
        if not all(math.isfinite(v) for v in values):
            raise DniaError(
                f"{self.spec}: non-finite log-probabilities {values} for {item.clip_id} ({item.mode})"
            )
        return values

    def _score_one(self, item: PromptItem) -> list[float]:
        prompt = item.prompt.rstrip()
        if not prompt:
            raise DniaError(f"{self.spec}: cannot score an empty prompt ({item.clip_id})")
        endpoint = self.endpoint.chosen()
        path = "/completions" if endpoint == "completions" else "/chat/completions"
        data = self.client.post(
            self.client.base_url + path,
            self._body(endpoint, prompt),
            what=f"{endpoint} ({item.clip_id}, {item.mode})",
        )
        return self._letters(endpoint, self._top(endpoint, data, item), item)

    def score(self, items: Sequence[PromptItem]) -> list[list[float]]:
        """Five log-probabilities (A..E) per item, in order; stops on the first unusable answer."""
        try:
            return _run_ordered(
                lambda i: self._score_one(items[i]), len(items), self.concurrency, self.client.stop
            )
        except _NotFound as exc:
            raise DniaError(
                f"{self.spec}: {self.client.public_base_url} has no "
                f"{self.endpoint.chosen()} endpoint for this model ({exc})"
            ) from None


class OpenAIGenerator(Generator):
    """Greedy (temperature 0) text from an OpenAI-compatible server.

    Completions: the text is ``system``, a blank line and the prompt; chat:
    ``system`` is the system message and the prompt the user message.
    Parameters as for :class:`OpenAIScorer`.
    """

    def __init__(
        self,
        model: str,
        *,
        base_url: str | None = None,
        endpoint: str = "auto",
        concurrency: int = 4,
        max_retries: int = 6,
        timeout: float = 120.0,
        backoff: float = 0.5,
        max_backoff: float = 30.0,
    ) -> None:
        self.model = model
        self.spec = f"openai:{model}"
        self.client = OpenAIClient(
            model,
            base_url=base_url,
            timeout=timeout,
            max_retries=max_retries,
            backoff=backoff,
            max_backoff=max_backoff,
        )
        self.endpoint = _Endpoint(self.client, endpoint)
        self.concurrency = _check_positive_int("concurrency", concurrency)

    def identity(self) -> dict[str, Any]:
        """Backend, model, server, endpoint and decoding (never the key)."""
        return {
            "backend": "openai",
            "model": self.model,
            "base_url": self.client.public_base_url,
            "endpoint": self.endpoint.chosen(),
            "decoding": "greedy",
        }

    def _one(self, prompt: str, system: str | None, max_new_tokens: int) -> str:
        endpoint = self.endpoint.chosen()
        body: dict[str, Any] = {
            "model": self.model,
            "max_tokens": max_new_tokens,
            "temperature": 0,
        }
        if endpoint == "completions":
            body["prompt"] = f"{system}\n\n{prompt}" if system else prompt
            path = "/completions"
        else:
            messages = [{"role": "system", "content": system}] if system else []
            body["messages"] = [*messages, {"role": "user", "content": prompt}]
            path = "/chat/completions"
        data = self.client.post(self.client.base_url + path, body, what=f"{endpoint} generation")
        try:
            choice = data["choices"][0]
            text = choice["text"] if endpoint == "completions" else choice["message"]["content"]
        except (KeyError, IndexError, TypeError):
            raise DniaError(
                f"{self.spec}: the server's {endpoint} answer has no generated text"
            ) from None
        if not isinstance(text, str):
            raise DniaError(f"{self.spec}: the server's {endpoint} answer has no generated text")
        return text.strip()

    def generate(
        self, prompts: Sequence[str], *, system: str | None = None, max_new_tokens: int = 256
    ) -> list[str]:
        """One greedy completion per prompt, in order."""
        _check_positive_int("max_new_tokens", max_new_tokens)
        try:
            return _run_ordered(
                lambda i: self._one(prompts[i], system, max_new_tokens),
                len(prompts),
                self.concurrency,
                self.client.stop,
            )
        except _NotFound as exc:
            raise DniaError(
                f"{self.spec}: {self.client.public_base_url} has no "
                f"{self.endpoint.chosen()} endpoint for this model ({exc})"
            ) from None
