"""What a scorer is given: one prompt with the facts a baseline or a cache needs."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class PromptItem:
    """One prompt to score, with what a baseline or a cache needs to know.

    ``prefix`` is the part of ``prompt`` shared by every item of a run (the
    system prompt and in-context examples); ``prompt.startswith(prefix)``
    holds, so a scorer may compute it once and reuse it.
    """

    clip_id: str
    mode: str
    prompt: str
    prefix: str = ""
    transcription: str = ""
    choices: tuple[str, ...] = ()
    uncertainty: str = ""
