"""The ``openai-audio:`` backend: a chat server that hears the clip scores A-E.

GPT-4o-style audio chat models, and any OpenAI-compatible server that takes
an ``input_audio`` content part (vLLM serving Qwen2-Audio, say).  Everything
but the message is the ``openai:`` scorer's chat path
(:mod:`dnia.eval.scorers.openai.scorer`): the base URL (``base_url=``, else
``OPENAI_BASE_URL``), the key (``OPENAI_API_KEY`` only, never written
anywhere), ``max_tokens: 1``, ``temperature: 0``, ``logprobs: true`` and
``top_logprobs`` on the first token of the reply, the logit bias on
``"A"`` .. ``"E"`` where the server's ``/tokenize`` gives their ids, the
retries of 429, 5xx and dropped connections, and a clear stop where the
answer has no usable log-probabilities.  The results file makes a killed
run resume, as for every scorer.

The message: an item of an audio mode is one user message whose content is
the prompt's text before :data:`dnia.prompting.item.AUDIO_SLOT`, an
``input_audio`` part (``{"data": BASE64, "format": "wav"}``: the clip as
16-bit PCM WAV, mono, at its own rate unless ``sample_rate=`` asks for
another, resampled with soxr), and the text after it.  An item of a text
mode is the prompt as the user message, as ``openai:`` sends it in chat.

Options: those of ``openai:`` but ``endpoint`` (always chat), and
``sample_rate`` (Hz).
"""

from __future__ import annotations

import base64
from typing import Any

from dnia.errors import DniaError
from dnia.eval.scorers.audio_clip import hear, wav_bytes
from dnia.eval.scorers.openai.client import check_positive_int
from dnia.eval.scorers.openai.scorer import OpenAIScorer
from dnia.prompting.item import PromptItem

#: The spec's backend name.
BACKEND = "openai-audio"


def audio_content(item: PromptItem, spec: str, sample_rate: int | None = None) -> list[dict]:
    """The content parts of an audio item's user message: text, ``input_audio``, text."""
    before, after = item.around_audio()
    clip = hear(item, spec, rate=sample_rate)
    data = base64.b64encode(wav_bytes(clip.samples, clip.sample_rate)).decode("ascii")
    parts: list[dict[str, Any]] = []
    if before:
        parts.append({"type": "text", "text": before})
    parts.append({"type": "input_audio", "input_audio": {"data": data, "format": "wav"}})
    after = after.rstrip()
    if after:
        parts.append({"type": "text", "text": after})
    return parts


class OpenAIAudioScorer(OpenAIScorer):
    """A-E log-probabilities from a chat server that takes ``input_audio`` (module docstring).

    Parameters
    ----------
    model:
        The server's model name.
    sample_rate:
        Resample every clip to this rate (Hz) before sending it; default
        each clip's own rate.
    **options:
        As for :class:`~dnia.eval.scorers.openai.scorer.OpenAIScorer`, but
        ``endpoint`` (always ``chat``).
    """

    hears_audio = True
    backend = BACKEND

    def __init__(self, model: str, *, sample_rate: int | None = None, **options: Any) -> None:
        if "endpoint" in options:
            raise DniaError(
                f"{BACKEND}:{model}: option endpoint does not apply: audio goes to the chat "
                "endpoint only"
            )
        super().__init__(model, endpoint="chat", **options)
        self.sample_rate = (
            None if sample_rate is None else check_positive_int("sample_rate", sample_rate)
        )

    def identity(self) -> dict[str, Any]:
        """As ``openai:``'s, with the backend and the rate the audio is sent at."""
        return {**super().identity(), "sample_rate": self.sample_rate}

    def _content(self, item: PromptItem, prompt: str) -> str | list[dict[str, Any]]:
        """An audio item's text and ``input_audio`` parts; a text item's prompt."""
        if not item.audio:
            return prompt
        return audio_content(item, self.spec, self.sample_rate)
