"""The ``openai:`` generator (:class:`OpenAIGenerator`): text from an OpenAI-compatible server.

The server, the key and the failures are as for the scorer
(:mod:`dnia.eval.scorers.openai.scorer`); the generator sends the prompt to the
same endpoints with ``temperature`` 0 (or the seed and temperature given) and
reads the text, or a JSON answer through ``response_format``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from dnia.errors import DniaError
from dnia.eval.scorers.base import SCHEMA_NAME, Generator, check_decoding
from dnia.eval.scorers.openai.client import (
    check_positive_int,
)
from dnia.eval.scorers.openai.scorer import OpenAIBackend


class OpenAIGenerator(OpenAIBackend, Generator):
    """Greedy (temperature 0) text from an OpenAI-compatible server; JSON through ``response_format``.

    Completions: the text is ``system``, a blank line and the prompt; chat:
    ``system`` is the system message and the prompt the user message.
    :meth:`generate_json` asks the server for an answer in a JSON schema.
    Parameters as for :class:`OpenAIBackend` (``timeout`` default 120 s).
    """

    #: Seconds to wait for a response where ``timeout`` is not given.
    default_timeout: float = 120.0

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
        return self._text(endpoint, data)

    def _text(self, endpoint: str, data: Any) -> str:
        """The generated text of a server's answer, stripped, or a clear error."""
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
        check_positive_int("max_new_tokens", max_new_tokens)
        return self._run(lambda i: self._one(prompts[i], system, max_new_tokens), len(prompts))

    def json_endpoint(self) -> str:
        """Where :meth:`generate_json` asks: ``chat``, unless ``endpoint="completions"`` was given."""
        return "completions" if self.endpoint.requested == "completions" else "chat"

    def json_decoder(self) -> dict[str, Any]:
        """How :meth:`generate_json` constrains the answer: the server's response format."""
        return {"json_decoder": "response_format json_schema", "endpoint": self.json_endpoint()}

    def _one_json(
        self,
        prompt: str,
        system: str | None,
        schema: Mapping[str, Any],
        max_new_tokens: int,
        temperature: float,
        seed: int,
    ) -> str:
        endpoint = self.json_endpoint()
        body: dict[str, Any] = {
            "model": self.model,
            "max_tokens": max_new_tokens,
            "temperature": float(temperature),
            "seed": seed,
            "response_format": {
                "type": "json_schema",
                "json_schema": {"name": SCHEMA_NAME, "schema": dict(schema), "strict": True},
            },
        }
        if endpoint == "completions":
            body["prompt"] = f"{system}\n\n{prompt}" if system else prompt
        else:
            messages = [{"role": "system", "content": system}] if system else []
            body["messages"] = [*messages, {"role": "user", "content": prompt}]
        path = "/completions" if endpoint == "completions" else "/chat/completions"
        data = self.client.post(
            self.client.base_url + path, body, what=f"{endpoint} JSON generation"
        )
        return self._text(endpoint, data)

    def generate_json(
        self,
        prompts: Sequence[str],
        *,
        system: str | None = None,
        schema: Mapping[str, Any],
        max_new_tokens: int = 512,
        temperature: float = 0.0,
        seed: int = 0,
    ) -> list[str]:
        """One answer per prompt in the JSON ``schema``, through the server's ``response_format``.

        Chat (``POST {base}/chat/completions``) with ``response_format:
        {"type": "json_schema", "json_schema": {"name": ..., "schema": ...,
        "strict": true}}``, ``temperature`` and ``seed``: OpenAI, vLLM and
        llama.cpp's server decode to the schema there.  With
        ``endpoint="completions"`` the same ``response_format`` goes to the
        completions endpoint, where the OpenAI protocol defines none: a
        server that ignores it returns free text, which the caller's parse
        check then refuses (nothing is repaired).  OpenAI's strict mode may
        refuse keywords it does not support (such as ``maxLength``) with a
        400, which stops the run with the server's message.
        """
        check_positive_int("max_new_tokens", max_new_tokens)
        check_decoding(temperature, seed)
        return self._run(
            lambda i: self._one_json(prompts[i], system, schema, max_new_tokens, temperature, seed),
            len(prompts),
        )
