"""What a scorer is given: one prompt with the facts a baseline or a cache needs."""

from __future__ import annotations

from dataclasses import dataclass

#: Where an audio mode's prompt holds the clip's audio: right after "Human Response:".
#: A scorer that hears audio puts the clip there (its own audio tokens, or an
#: ``input_audio`` part); the text itself never reaches a model.
AUDIO_SLOT = "[audio]"


@dataclass(frozen=True)
class ClipAudio:
    """A clip's audio file as an audio mode's prompt attaches it.

    Attributes
    ----------
    path:
        The audio file.
    sha256:
        The sha256 of its bytes (part of a result's inputs, so a changed file
        is scored again).
    """

    path: str
    sha256: str


@dataclass(frozen=True)
class PromptItem:
    """One prompt to score, with what a baseline or a cache needs to know.

    ``prefix`` is the part of ``prompt`` shared by every item of a run (the
    system prompt and in-context examples); ``prompt.startswith(prefix)``
    holds, so a scorer may compute it once and reuse it.

    ``audio`` is the path of the clip's audio file for an item of an audio
    mode (``""`` otherwise); its prompt then holds :data:`AUDIO_SLOT`
    exactly once, and ``audio_sha256`` is the sha256 of the file's bytes.

    ``rotation`` is the order the prompt shows its options in
    (:mod:`dnia.prompting.rotations`: ``"BCDAE"`` shows option B at A, ...),
    ``""`` for the paper's order; ``choices`` are then as shown.
    """

    clip_id: str
    mode: str
    prompt: str
    prefix: str = ""
    transcription: str = ""
    choices: tuple[str, ...] = ()
    uncertainty: str = ""
    audio: str = ""
    audio_sha256: str = ""
    rotation: str = ""

    def around_audio(self) -> tuple[str, str]:
        """The prompt's text before and after :data:`AUDIO_SLOT` (an item with audio).

        Raises
        ------
        ValueError
            When the item has no audio or its prompt does not hold the slot once.
        """
        if not self.audio or self.prompt.count(AUDIO_SLOT) != 1:
            raise ValueError(
                f"{self.clip_id} ({self.mode}): expected an audio file and one {AUDIO_SLOT} "
                "in the prompt"
            )
        before, _, after = self.prompt.partition(AUDIO_SLOT)
        return before, after
