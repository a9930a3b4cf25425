"""The ``hf:`` constrained decoder: generation held to a JSON schema with lm-format-enforcer.

:meth:`dnia.eval.scorers.hf.generator.HfGenerator.generate_json` uses
`lm-format-enforcer <https://github.com/noamgat/lm-format-enforcer>`_:
its :class:`JsonSchemaParser` walks the schema character by character and
``build_transformers_prefix_allowed_tokens_fn`` turns it into the
``prefix_allowed_tokens_fn`` of ``model.generate``, so at each step only
the tokens that keep the text a prefix of a valid document may be chosen
(and the end-of-sequence token only once the document is complete).  The
keys are forced in the schema's ``required`` order (``Reasoning`` first,
then ``A`` .. ``E``, as the paper's example writes them) and runs of
whitespace outside strings are capped at
:data:`MAX_CONSECUTIVE_WHITESPACES` characters, so a small model cannot
spend its tokens on blank lines.
"""

from __future__ import annotations

import functools
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError, version
from typing import Any

from dnia.errors import DependencyError

#: The PyPI package of the ``hf:`` constrained decoder.
ENFORCER_PACKAGE = "lm-format-enforcer"

#: Revision of dnia's handling of the enforcer (its configuration put back, whole tokens
#: only, no space clean-up): part of a generator's identity, so answers cached under an
#: earlier handling are not reused.
DECODER_REVISION = 2

#: The most whitespace characters in a row the decoder allows outside strings.
MAX_CONSECUTIVE_WHITESPACES = 4


def enforcer_version() -> str:
    """The installed lm-format-enforcer's version.

    Raises
    ------
    DependencyError
        Where it is not installed, with the install command.
    """
    try:
        return version(ENFORCER_PACKAGE)
    except PackageNotFoundError:
        raise DependencyError(
            f"constrained JSON decoding for hf: generators needs {ENFORCER_PACKAGE}: "
            f"pip install 'dnia[eval]'"
        ) from None


def whole_token(text: str) -> bool:
    """Whether the decoder may choose a token that decodes to ``text``.

    Two kinds are left out, each of which let a random model's answers come
    out as invalid JSON under lm-format-enforcer 0.11:

    * a token that decodes to U+FFFD: a byte-level tokenizer's token for part
      of a multi-byte character, which decodes to another character beside
      its neighbours than alone, so the enforcer checks one text and the
      answer holds another;
    * a token holding a control character other than newline and carriage
      return: the enforcer's fast path for free text inside a string checks
      quotes, backslashes and newlines but lets a raw tab or bell through,
      which JSON allows only escaped.  Outside strings, spaces and newlines
      remain for whitespace.
    """
    return "\ufffd" not in text and all(ord(c) >= 0x20 or c in "\n\r" for c in text)


def json_string_alphabet(alphabet: str) -> str:
    """``alphabet`` without the characters a JSON string may not hold raw (U+0000-U+001F)."""
    return "".join(c for c in dict.fromkeys(alphabet) if ord(c) >= 0x20)


def decode_as_generated(tokenizer: Any, tokens: Any) -> str:
    """The text of ``tokens`` exactly as generated: no clean-up of spaces, special tokens kept.

    What the decoder checks and what :meth:`dnia.eval.scorers.hf.generator.HfGenerator.generate_json`
    returns must be one text; a trailing U+FFFD (a character still incomplete) is dropped,
    as lm-format-enforcer's own decoder does.
    """
    return tokenizer.decode(tokens, clean_up_tokenization_spaces=False).rstrip("\ufffd")


class JsonConstraint:
    """Builds ``prefix_allowed_tokens_fn`` functions for one tokenizer.

    The tokenizer's token table (every token decoded, about 2 s for a
    49k-token vocabulary) is built once per instance; each
    :meth:`prefix_fn` is a fresh parser of a schema for one ``generate``
    call (a batch).

    Parameters
    ----------
    tokenizer:
        A transformers tokenizer.
    """

    def __init__(self, tokenizer: Any) -> None:
        enforcer_version()
        from lmformatenforcer import TokenEnforcerTokenizerData  # deferred: pydantic
        from lmformatenforcer.integrations.transformers import (  # deferred: transformers, torch
            build_token_enforcer_tokenizer_data,
        )

        self.tokenizer = tokenizer
        # The tokens' texts as generated, without the tokenizer's clean-up of spaces before
        # punctuation (SmolLM2's is on): with it, the enforcer read '"x" ,"' as '"x","', lost
        # track of the document, and ended the answer after the comma.
        cleanup = getattr(tokenizer, "clean_up_tokenization_spaces", False)
        tokenizer.clean_up_tokenization_spaces = False
        try:
            full = build_token_enforcer_tokenizer_data(tokenizer)
        finally:
            tokenizer.clean_up_tokenization_spaces = cleanup
        self._data = TokenEnforcerTokenizerData(
            [t for t in full.regular_tokens if whole_token(t[1])],
            functools.partial(decode_as_generated, tokenizer),
            full.eos_token_id,
            full.use_bitmask,
            full.vocab_size,
        )
        #: The characters a string may hold: those of the tokenizer's one-character
        #: tokens less the control characters, which JSON allows only escaped.
        self.alphabet = json_string_alphabet(self._data.tokenizer_alphabet)

    def prefix_fn(self, schema: Mapping[str, Any]) -> Any:
        """A new ``prefix_allowed_tokens_fn`` for ``model.generate`` of one call, for ``schema``."""
        from lmformatenforcer import (  # deferred: lm-format-enforcer imports pydantic
            CharacterLevelParserConfig,
            JsonSchemaParser,
        )
        from lmformatenforcer.integrations.transformers import (  # deferred: transformers, torch
            build_transformers_prefix_allowed_tokens_fn,
        )

        def config() -> Any:
            return CharacterLevelParserConfig(
                alphabet=self.alphabet,
                max_consecutive_whitespaces=MAX_CONSECUTIVE_WHITESPACES,
                force_json_field_order=True,
            )

        parser = JsonSchemaParser(dict(schema), config=config())
        fn = build_transformers_prefix_allowed_tokens_fn(self._data, parser)
        # lm-format-enforcer 0.11's TokenEnforcer replaces the parser's config with its
        # defaults (12 whitespaces in a row, any key order, the tokenizer's whole alphabet):
        # put ours back, or a small model fills its answer with tabs.
        parser.config = config()
        return fn
