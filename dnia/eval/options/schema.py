"""Stage 1's answer schema: a reasoning and five next-step options A-E as JSON.

The paper's stage 1 asks GPT-4 for a reasoning and five next-step options
as JSON (:mod:`dnia.eval.reasoning` holds its prompt).  A small model asked
the same thing repeats itself to the token cap; constrained decoding makes
every answer well-formed JSON of :func:`options_schema` whatever the model
(``hf:`` through :mod:`dnia.eval.scorers.hf.json_decoder`, ``openai:`` as the
server's ``response_format``).

A string's ``maxLength`` (in characters) is where the decoder closes it:
with the cap on every field, the whole answer fits in
:func:`token_budget` tokens, so no answer is cut by ``max_new_tokens``.
"""

from __future__ import annotations

import hashlib
import json
from collections.abc import Mapping
from typing import Any

from dnia.errors import DniaError
from dnia.sources import FALLBACK_OPTION
from dnia.vocabulary import LETTERS

#: Default ``maxLength`` of the reasoning, in characters.
REASONING_MAX_CHARS = 600

#: Default ``maxLength`` of each option, in characters (the release's longest option has
#: about 200 characters).
OPTION_MAX_CHARS = 240


def options_schema(
    *,
    reasoning_max_chars: int = REASONING_MAX_CHARS,
    option_max_chars: int = OPTION_MAX_CHARS,
    pin_fallback: bool = False,
) -> dict[str, Any]:
    """The JSON schema of the paper's answer: ``{"Reasoning": str, "Answer": {"A".."E": str}}``.

    Every key is required and no other key is allowed; each option has a
    ``minLength`` of 1 and every string a ``maxLength``, in characters.

    Parameters
    ----------
    reasoning_max_chars, option_max_chars:
        The ``maxLength`` of the reasoning and of each option, in characters.
    pin_fallback:
        Make E an ``enum`` of the one string :data:`dnia.sources.FALLBACK_OPTION`,
        so the decoder writes it whatever the model prefers.  Off by default:
        as in the paper, the model writes E and the check of
        :mod:`dnia.eval.options.checks` refuses a wrong one.

    Raises
    ------
    DniaError
        For a length below 1.
    """
    for name, value in (
        ("reasoning_max_chars", reasoning_max_chars),
        ("option_max_chars", option_max_chars),
    ):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise DniaError(f"{name} must be a positive number of characters, got {value!r}")
    option = {"type": "string", "minLength": 1, "maxLength": option_max_chars}
    props: dict[str, Any] = {letter: dict(option) for letter in LETTERS}
    if pin_fallback:
        props[LETTERS[-1]] = {"type": "string", "enum": [FALLBACK_OPTION]}
    answer = {
        "type": "object",
        "properties": props,
        "required": list(LETTERS),
        "additionalProperties": False,
    }
    return {
        "type": "object",
        "properties": {
            "Reasoning": {"type": "string", "maxLength": reasoning_max_chars},
            "Answer": answer,
        },
        "required": ["Reasoning", "Answer"],
        "additionalProperties": False,
    }


def schema_json(schema: Mapping[str, Any]) -> str:
    """The schema as canonical JSON (sorted keys, no spaces): what its hash covers."""
    return json.dumps(schema, sort_keys=True, separators=(",", ":"), ensure_ascii=False)


def schema_sha256(schema: Mapping[str, Any]) -> str:
    """sha256 of :func:`schema_json`, hex."""
    return hashlib.sha256(schema_json(schema).encode("utf-8")).hexdigest()


def _max_lengths(schema: Any) -> list[int]:
    if isinstance(schema, Mapping):
        own = [int(schema["maxLength"])] if "maxLength" in schema else []
        own += [len(str(v)) for v in schema.get("enum") or ()][:1]
        return own + [n for v in schema.values() for n in _max_lengths(v)]
    if isinstance(schema, list):
        return [n for v in schema for n in _max_lengths(v)]
    return []


def token_budget(schema: Mapping[str, Any]) -> int:
    """Tokens enough for every answer the decoder can produce for ``schema``: none is cut.

    Twice the sum of the strings' ``maxLength`` (a character can take two,
    escaped, and a token holds at least one) plus 256 for the keys, quotes,
    braces and the whitespace between them (at most
    :data:`MAX_CONSECUTIVE_WHITESPACES` in a row).  A model that writes words
    stops far sooner: the decoder ends the answer once the document is
    complete.
    """
    return 2 * sum(_max_lengths(schema)) + 256
