"""A real HTTP server on 127.0.0.1 that speaks the OpenAI completions and chat protocols.

It serves a real local model (an :class:`dnia.eval.scorers.hf.scorer.HfScorer` and
its tokenizer): the next-token log-softmax over the whole vocabulary after
the prompt, with the request's ``logit_bias`` added to the logits, and the
``logprobs`` / ``top_logprobs`` most likely tokens; ``max_tokens > 1`` is
greedy generation, decoded to the JSON schema of a ``response_format`` (lm-format-enforcer,
as vLLM decodes server-side) where the request has one.  A vLLM-style ``POST /tokenize`` is served unless turned
off.

Faults are injected from a script: each request to a completions or chat
endpoint takes the next entry of ``faults`` (``None`` = answer normally):

``"429"``      HTTP 429 with ``Retry-After: <retry_after>``
``"500"``      HTTP 500
``"drop"``     a 200 whose body is cut in the middle (the connection closes)
``"reset"``    the connection closes before any answer
``"nologprobs"`` a 200 without ``logprobs``
``"400"``      HTTP 400 with an error message

Every request is recorded (path, body, fault, arrival time, whether the
Authorization header carried the expected key).

A model without log-probabilities (``refuse_logprobs=True``): a request
that has ``logprobs`` is answered HTTP 400 naming the parameter, as OpenAI's
gpt-4o audio models answer it.  A sampling request (``temperature > 0``,
``max_tokens > 1``, no ``response_format``: what ``--scoring sample:K``
sends) is answered with ``n`` choices (one unless ``n_supported``), each one
token drawn from the model's next-token distribution after the prompt (the
clip heard where the message has it) at the request's temperature, from a
``torch.Generator`` seeded with the request's ``seed``; the texts answered
are recorded in ``answered``.

Served by a model that hears audio (``scorer.hears_audio``, an
:class:`dnia.eval.scorers.hf.audio.HfAudioScorer`), a chat message whose
content holds an ``input_audio`` part is heard: the part is base64-decoded,
read as a WAV file (the sha256 of its int16 samples is recorded in
``heard``) and given to the model where the part stood, between the text
parts.
"""

from __future__ import annotations

import base64
import hashlib
import io
import json
import socket
import tempfile
import threading
import time
from collections.abc import Iterable
from dataclasses import dataclass, field
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from typing import Any


@dataclass
class Seen:
    path: str
    body: dict[str, Any]
    fault: str | None
    at: float
    authorized: bool


@dataclass
class ServerState:
    scorer: Any
    api_key: str | None = None
    faults: list[str | None] = field(default_factory=list)
    retry_after: str = "1"
    completions: bool = True
    tokenize: bool = True
    refuse_logprobs: bool = False
    n_supported: bool = True
    answered: list[str] = field(default_factory=list)
    seen: list[Seen] = field(default_factory=list)
    heard: list[str] = field(default_factory=list)
    lock: threading.Lock = field(default_factory=threading.Lock)
    model_lock: threading.Lock = field(default_factory=threading.Lock)

    def next_fault(self) -> str | None:
        with self.lock:
            return self.faults.pop(0) if self.faults else None

    def prompts(self, path: str | None = None) -> list[str]:
        return [_prompt_of(s.body) for s in self.seen if path is None or s.path == path]


def _text_of(content: Any) -> str:
    """A message's text; an ``input_audio`` part is the audio slot."""
    if isinstance(content, str):
        return content
    from dnia.prompting.item import AUDIO_SLOT

    return "".join(p["text"] if p["type"] == "text" else AUDIO_SLOT for p in content)


def _prompt_of(body: dict[str, Any]) -> str:
    if "prompt" in body:
        return str(body["prompt"])
    return "\n\n".join(_text_of(m.get("content", "")) for m in body.get("messages", []))


def _audio_part(body: dict[str, Any]) -> dict[str, Any] | None:
    for m in body.get("messages", []):
        if isinstance(m.get("content"), list):
            for part in m["content"]:
                if part.get("type") == "input_audio":
                    return part["input_audio"]
    return None


def heard_logits(state: ServerState, body: dict[str, Any], prompt: str) -> Any:
    """The served audio model's next-token logits after the prompt, the audio where it stood."""
    import soundfile as sf

    from dnia.prompting.item import PromptItem

    audio = _audio_part(body)
    if audio is None:
        return state.scorer.last_logits([PromptItem("served", "text", prompt)])[0]
    data = base64.b64decode(audio["data"], validate=True)
    samples, _ = sf.read(io.BytesIO(data), dtype="int16")
    with state.lock:
        state.heard.append(hashlib.sha256(samples.tobytes()).hexdigest())
    with tempfile.NamedTemporaryFile(suffix="." + audio.get("format", "wav")) as f:
        f.write(data)
        f.flush()
        item = PromptItem("served", "audio", prompt, audio=f.name)
        return state.scorer.last_logits([item])[0]


class _Handler(BaseHTTPRequestHandler):
    server_version = "dnia-test-openai/1"
    protocol_version = "HTTP/1.1"

    def log_message(self, *args: Any) -> None:  # keep test output quiet
        pass

    @property
    def state(self) -> ServerState:
        return self.server.state  # type: ignore[attr-defined]

    def _send(self, status: int, payload: dict[str, Any], headers: Iterable[tuple[str, str]] = ()):
        body = json.dumps(payload).encode()
        self.send_response(status)
        self.send_header("Content-Type", "application/json")
        self.send_header("Content-Length", str(len(body)))
        for k, v in headers:
            self.send_header(k, v)
        self.end_headers()
        self.wfile.write(body)

    def do_POST(self) -> None:
        state = self.state
        length = int(self.headers.get("Content-Length", "0"))
        body = json.loads(self.rfile.read(length) or b"{}")
        auth = self.headers.get("Authorization")
        authorized = state.api_key is None or auth == f"Bearer {state.api_key}"
        path = self.path
        if path == "/tokenize" and state.tokenize:
            with state.lock:
                state.seen.append(Seen(path, body, None, time.monotonic(), authorized))
            ids = state.scorer.tokenizer.encode(body["prompt"], add_special_tokens=False)
            self._send(200, {"tokens": ids, "count": len(ids)})
            return
        endpoints = {"/v1/chat/completions"} | ({"/v1/completions"} if state.completions else set())
        if path not in endpoints:
            with state.lock:
                state.seen.append(Seen(path, body, None, time.monotonic(), authorized))
            self._send(404, {"error": {"message": f"no route {path}"}})
            return
        fault = state.next_fault()
        with state.lock:
            state.seen.append(Seen(path, body, fault, time.monotonic(), authorized))
        if not authorized:
            # Like OpenAI, the error quotes the key it was given: the client must redact it.
            self._send(401, {"error": {"message": f"Incorrect API key provided: {auth}"}})
            return
        if fault == "429":
            self._send(
                429, {"error": {"message": "rate limited"}}, [("Retry-After", state.retry_after)]
            )
            return
        if fault == "500":
            self._send(500, {"error": {"message": "internal error"}})
            return
        if fault == "400":
            self._send(400, {"error": {"message": "bad request: max_tokens is too large"}})
            return
        if state.refuse_logprobs and "logprobs" in body:
            self._send(
                400,
                {
                    "error": {
                        "message": "Unsupported parameter: 'logprobs' is not supported with "
                        "this model.",
                        "type": "invalid_request_error",
                        "param": "logprobs",
                        "code": "unsupported_parameter",
                    }
                },
            )
            return
        if fault == "reset":
            self.connection.shutdown(socket.SHUT_RDWR)
            self.close_connection = True
            return
        payload = self._answer(path, body, with_logprobs=fault != "nologprobs")
        if fault == "drop":
            data = json.dumps(payload).encode()
            self.send_response(200)
            self.send_header("Content-Type", "application/json")
            self.send_header("Content-Length", str(len(data)))
            self.end_headers()
            self.wfile.write(data[: len(data) // 2])
            self.wfile.flush()
            self.connection.shutdown(socket.SHUT_RDWR)
            self.close_connection = True
            return
        self._send(200, payload)

    def _answer(self, path: str, body: dict[str, Any], *, with_logprobs: bool) -> dict[str, Any]:
        import torch

        state = self.state
        scorer = state.scorer
        tok = scorer.tokenizer
        chat = path.endswith("/chat/completions")
        prompt = _prompt_of(body)
        max_tokens = int(body.get("max_tokens", 16))
        sampling = (
            max_tokens > 1
            and float(body.get("temperature", 0)) > 0
            and not body.get("response_format")
        )
        with state.model_lock:
            if sampling:
                return self._sampled(body, prompt, chat)
            if max_tokens > 1:
                from dnia.eval.scorers.hf.generator import HfGenerator

                gen = HfGenerator(scorer.model, tok, name="served")
                system, user = _chat_parts(body) if chat else (None, prompt)
                fmt = body.get("response_format") or {}
                if fmt.get("type") == "json_schema":
                    # Decoded to the schema server-side, as vLLM and llama.cpp's server do.
                    text = gen.generate_json(
                        [user],
                        system=system,
                        schema=fmt["json_schema"]["schema"],
                        max_new_tokens=max_tokens,
                        temperature=float(body.get("temperature", 0)),
                        seed=int(body.get("seed", 0)),
                    )[0]
                else:
                    text = gen.generate([user], system=system, max_new_tokens=max_tokens)[0]
                if chat:
                    return {
                        "choices": [{"index": 0, "message": {"role": "assistant", "content": text}}]
                    }
                return {"choices": [{"index": 0, "text": text}]}
            if getattr(scorer, "hears_audio", False):
                logits = heard_logits(state, body, prompt).double()
            else:
                logits = scorer.last_logits([prompt])[0].double()
        for tid, bias in (body.get("logit_bias") or {}).items():
            logits[int(tid)] += float(bias)
        logprobs = torch.log_softmax(logits, -1)
        k = int(body.get("top_logprobs", 0) if chat else body.get("logprobs", 0) or 0)
        top = torch.topk(logprobs, max(k, 1))
        tokens = [tok.decode([int(i)]) for i in top.indices]
        values = [float(v) for v in top.values]
        if chat:
            choice: dict[str, Any] = {
                "index": 0,
                "message": {"role": "assistant", "content": tokens[0]},
                "logprobs": {
                    "content": [
                        {
                            "token": tokens[0],
                            "logprob": values[0],
                            "top_logprobs": [
                                {"token": t, "logprob": v} for t, v in zip(tokens, values)
                            ],
                        }
                    ]
                }
                if with_logprobs and body.get("logprobs")
                else None,
            }
        else:
            choice = {
                "index": 0,
                "text": tokens[0],
                "logprobs": {
                    "tokens": [tokens[0]],
                    "token_logprobs": [values[0]],
                    "top_logprobs": [dict(zip(tokens, values))],
                }
                if with_logprobs and k
                else None,
            }
        return {"object": "chat.completion" if chat else "text_completion", "choices": [choice]}

    def _sampled(self, body: dict[str, Any], prompt: str, chat: bool) -> dict[str, Any]:
        """``n`` one-token answers drawn at the request's temperature and seed (module docstring)."""
        import torch

        state = self.state
        if getattr(state.scorer, "hears_audio", False):
            logits = heard_logits(state, body, prompt).double()
        else:
            logits = state.scorer.last_logits([prompt])[0].double()
        n = int(body.get("n", 1)) if state.n_supported else 1
        probs = torch.softmax(logits / float(body["temperature"]), -1)
        gen = torch.Generator().manual_seed(int(body.get("seed", 0)))
        drawn = torch.multinomial(probs, n, replacement=True, generator=gen).tolist()
        texts = [state.scorer.tokenizer.decode([int(i)]) for i in drawn]
        with state.lock:
            state.answered.extend(texts)
        if chat:
            choices = [
                {"index": i, "message": {"role": "assistant", "content": t}, "logprobs": None}
                for i, t in enumerate(texts)
            ]
        else:
            choices = [{"index": i, "text": t, "logprobs": None} for i, t in enumerate(texts)]
        return {"object": "chat.completion" if chat else "text_completion", "choices": choices}


def _chat_parts(body: dict[str, Any]) -> tuple[str | None, str]:
    """A chat request's system message (or None) and its last user message."""
    system = next((m["content"] for m in body["messages"] if m["role"] == "system"), None)
    return system, [m["content"] for m in body["messages"] if m["role"] == "user"][-1]


class FakeOpenAI:
    """The server in a thread: ``with FakeOpenAI(scorer) as srv: srv.base_url ...``."""

    def __init__(self, scorer: Any, **state: Any) -> None:
        self.state = ServerState(scorer=scorer, **state)
        self.httpd = ThreadingHTTPServer(("127.0.0.1", 0), _Handler)
        self.httpd.daemon_threads = True
        self.httpd.state = self.state  # type: ignore[attr-defined]
        self.thread = threading.Thread(target=self.httpd.serve_forever, daemon=True)

    @property
    def base_url(self) -> str:
        host, port = self.httpd.server_address[:2]
        return f"http://{host}:{port}/v1"

    def __enter__(self) -> FakeOpenAI:
        self.thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()
        self.thread.join(timeout=5)
