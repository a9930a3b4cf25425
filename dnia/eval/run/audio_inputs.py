"""The audio an evaluation's audio modes attach, and who may score them.

An audio mode (``audio``, ``audio+BASE``: :mod:`dnia.prompting.modes`) hands
the scorer each clip's audio file beside the prompt.  :func:`clip_audio`
finds the file of every clip and hashes it (the hash is an input of each
result, so a normalised or replaced file is scored again);
:func:`check_hears_audio` refuses, before anything is loaded, a scorer that
reads text only.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from dnia.errors import DniaError, few
from dnia.eval.scorers import SCORERS, join_words, parse_spec
from dnia.fsutil import sha256_file
from dnia.prompting.item import ClipAudio
from dnia.prompting.modes import Mode


def audio_modes(modes: Sequence[Mode]) -> list[Mode]:
    """The modes of ``modes`` that attach the clip's audio."""
    return [m for m in modes if m.has_audio]


def clip_audio(root: Any, records: Sequence[Any], modes: Sequence[Mode]) -> dict[str, ClipAudio]:
    """``clip_id -> ClipAudio`` of every record, where some mode attaches audio (else empty).

    Raises
    ------
    DniaError
        Naming the clips whose audio file is missing and where it was expected.
    """
    heard = audio_modes(modes)
    if not heard:
        return {}
    paths = {rec.clip_id: root.audio_path(rec) for rec in records}
    missing = [clip for clip, path in paths.items() if not path.is_file()]
    if missing:
        raise DniaError(
            f"{root.audio_dir}: mode {heard[0]} attaches each clip's audio, and clip(s) "
            f"{few(missing)} have no audio file (expected {paths[missing[0]]})"
        )
    return {clip: ClipAudio(str(path), sha256_file(path)) for clip, path in paths.items()}


def check_hears_audio(model: Any, modes: Sequence[Mode]) -> None:
    """Refuse audio modes for a scorer that reads text only (a spec or a scorer object).

    Raises
    ------
    DniaError
        Naming the audio modes, the model and the backends that hear audio.
    """
    heard = audio_modes(modes)
    if not heard:
        return
    if isinstance(model, str):
        backend, _ = parse_spec(model)
        hears = backend in SCORERS and SCORERS[backend].hears_audio
        name = model
    else:
        hears = bool(getattr(model, "hears_audio", False))
        name = getattr(model, "spec", "") or type(model).__name__
    if not hears:
        usages = join_words([b.usage for b in SCORERS.values() if b.hears_audio])
        raise DniaError(
            f"mode(s) {', '.join(m.name for m in heard)} attach the clip's audio, and "
            f"{name} reads text only: score them with {usages}"
        )
