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
connection, a timeout and a truncated body are retried with backoff; any
other 4xx stops the run at once with the server's message (the client:
:mod:`dnia.eval.scorers.openai.client`).  A response without usable
log-probabilities (none, or the letters not among them) stops the run with a
clear error instead of reporting chance-level results.  Results are returned
in item order, each item exactly once.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Callable, Sequence
from typing import Any

from dnia.errors import DniaError
from dnia.eval.scorers.base import Scorer
from dnia.eval.scorers.openai.client import (
    Endpoint,
    NotFound,
    OpenAIClient,
    Refused,
    check_positive_int,
    run_ordered,
)
from dnia.prompting.item import PromptItem
from dnia.vocabulary import LETTERS

log = logging.getLogger(__name__)

#: The paper's logit-bias token ids (" A" .. " E", cl100k_base) for the models that use them.
PAPER_LETTER_IDS: dict[str, tuple[int, ...]] = {
    "gpt-3.5-turbo-instruct": (362, 426, 356, 423, 469),
}

#: The bias the paper put on each letter token.
LOGIT_BIAS = 100

#: The tokens a sampled answer may take (``--scoring sample:K``): a letter, "A: text" cut short.
SAMPLE_MAX_TOKENS = 8

#: What the errors of a model without log-probabilities tell the user to do instead.
SAMPLE_HINT = "score it by sampling answers instead: --scoring sample:K (e.g. --scoring sample:20)"


class OpenAIBackend:
    """What the scorer and the generator share: the server, the endpoint and the threads.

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
        Retry policy (:class:`~dnia.eval.scorers.openai.client.OpenAIClient`);
        ``timeout`` (seconds) defaults to the class's :attr:`default_timeout`.
    """

    #: Seconds to wait for a response where ``timeout`` is not given.
    default_timeout: float = 60.0
    #: The spec's backend name (``openai:MODEL``).
    backend: str = "openai"

    def __init__(
        self,
        model: str,
        *,
        base_url: str | None = None,
        endpoint: str = "auto",
        concurrency: int = 4,
        max_retries: int = 6,
        timeout: float | None = None,
        backoff: float = 0.5,
        max_backoff: float = 30.0,
    ) -> None:
        self.model = model
        self.spec = f"{self.backend}:{model}"
        self.client = OpenAIClient(
            model,
            spec=self.spec,
            base_url=base_url,
            timeout=self.default_timeout if timeout is None else timeout,
            max_retries=max_retries,
            backoff=backoff,
            max_backoff=max_backoff,
        )
        self.endpoint = Endpoint(self.client, endpoint)
        self.concurrency = check_positive_int("concurrency", concurrency)

    def _run(self, fn: Callable[[int], Any], n: int) -> list[Any]:
        """``[fn(0), ..., fn(n-1)]`` on the backend's threads; a missing endpoint is a clear error."""
        try:
            return run_ordered(fn, n, self.concurrency, self.client.stop)
        except NotFound as exc:
            raise DniaError(
                f"{self.spec}: {self.client.public_base_url} has no "
                f"{self.endpoint.chosen()} endpoint for this model ({exc})"
            ) from None


class OpenAIScorer(OpenAIBackend, Scorer):
    """A-E log-probabilities from an OpenAI-compatible server (see the module docstring).

    Parameters
    ----------
    model, base_url, endpoint, concurrency, max_retries, timeout, backoff, max_backoff:
        As for :class:`OpenAIBackend` (``timeout`` default 60 s).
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
        logit_bias: bool = True,
        letter_token_ids: Sequence[int] | None = None,
        top_logprobs: int = 5,
        **connection: Any,
    ) -> None:
        super().__init__(model, **connection)
        self.top_logprobs = check_positive_int("top_logprobs", top_logprobs)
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
            except NotFound:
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
            "backend": self.backend,
            "model": self.model,
            "base_url": self.client.public_base_url,
            "endpoint": endpoint,
            "logit_bias": {str(i): LOGIT_BIAS for i in ids} if ids else None,
            "logit_bias_source": source,
            "top_logprobs": self.top_logprobs,
        }

    def _content(self, item: PromptItem, prompt: str) -> str | list[dict[str, Any]]:
        """The chat user message's content for ``item`` (``prompt``: its text as sent)."""
        return prompt

    def _body(self, endpoint: str, prompt: str, item: PromptItem | None = None) -> dict[str, Any]:
        ids, _ = self.bias_ids(endpoint)
        body: dict[str, Any] = {"model": self.model, "max_tokens": 1, "temperature": 0}
        if endpoint == "completions":
            body["prompt"] = prompt
            body["logprobs"] = self.top_logprobs
        else:
            content = prompt if item is None else self._content(item, prompt)
            body["messages"] = [{"role": "user", "content": content}]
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
                    f"not return them, so A-E cannot be scored (no chance-level filler is "
                    f"used); {SAMPLE_HINT}"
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
        try:
            data = self.client.post(
                self.client.base_url + path,
                self._body(endpoint, prompt, item),
                what=f"{endpoint} ({item.clip_id}, {item.mode})",
            )
        except Refused as exc:
            if "logprobs" not in exc.message.lower():
                raise
            raise DniaError(
                f"{self.spec}: the server refuses log-probabilities for this model "
                f"(HTTP {exc.status}: {exc.message}), so A-E cannot be scored from them; "
                f"{SAMPLE_HINT}"
            ) from None
        return self._letters(endpoint, self._top(endpoint, data, item), item)

    # -- sampling (--scoring sample:K) ----------------------------------------------------------

    def sampling(self) -> dict[str, Any]:
        """How answers are drawn: free text, at most :data:`SAMPLE_MAX_TOKENS` tokens, no bias."""
        return {"answers": "free text", "max_tokens": SAMPLE_MAX_TOKENS}

    def _sample_body(
        self, item: PromptItem, prompt: str, n: int, temperature: float, seed: int
    ) -> dict[str, Any]:
        """A request for ``n`` answers: no ``logprobs``, no ``logit_bias`` (free text)."""
        body: dict[str, Any] = {
            "model": self.model,
            "max_tokens": SAMPLE_MAX_TOKENS,
            "temperature": temperature,
            "seed": seed,
            "n": n,
        }
        if self.endpoint.chosen() == "completions":
            body["prompt"] = prompt
        else:
            body["messages"] = [{"role": "user", "content": self._content(item, prompt)}]
        return body

    def _answers(self, data: dict[str, Any], item: PromptItem) -> list[str]:
        """The answer texts of a response (``text`` or ``message.content`` of each choice)."""
        texts = []
        for choice in data.get("choices") or []:
            if not isinstance(choice, dict):
                continue
            message = choice.get("message")
            text = message.get("content") if isinstance(message, dict) else choice.get("text")
            texts.append(text if isinstance(text, str) else "")
        if not texts:
            raise DniaError(
                f"{self.spec}: the server's answer for {item.clip_id} ({item.mode}) has no "
                "choices (expected choices[].message.content or choices[].text)"
            )
        return texts

    def _sample_one(self, item: PromptItem, k: int, temperature: float, seed: int) -> list[str]:
        """``k`` answers for ``item``: ``n`` per request; a server that answers fewer is asked
        again (request ``j`` with seed ``seed + j``) until there are ``k``."""
        prompt = item.prompt.rstrip()
        if not prompt:
            raise DniaError(f"{self.spec}: cannot sample an empty prompt ({item.clip_id})")
        endpoint = self.endpoint.chosen()
        path = "/completions" if endpoint == "completions" else "/chat/completions"
        answers: list[str] = []
        for j in range(k):
            if len(answers) >= k:
                break
            body = self._sample_body(item, prompt, k - len(answers), temperature, seed + j)
            data = self.client.post(
                self.client.base_url + path,
                body,
                what=f"{endpoint} sample ({item.clip_id}, {item.mode})",
            )
            answers.extend(self._answers(data, item)[: k - len(answers)])
        return answers

    def sample(
        self, items: Sequence[PromptItem], k: int, temperature: float, seeds: Sequence[int]
    ) -> list[list[str]]:
        """``k`` free-text answers per item, in order (``seeds[i]`` for item ``i``)."""
        return self._run(
            lambda i: self._sample_one(items[i], k, temperature, int(seeds[i])), len(items)
        )

    def score(self, items: Sequence[PromptItem]) -> list[list[float]]:
        """Five log-probabilities (A..E) per item, in order; stops on the first unusable answer."""
        return self._run(lambda i: self._score_one(items[i]), len(items))
