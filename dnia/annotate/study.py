"""A listening study: the root's clips, the study's settings and the default instructions."""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

from dnia.errors import DniaError, few
from dnia.root import open_root
from dnia.sources import ClipRecord

#: The instructions of the first page, neutral as the paper's were ("careful listening and
#: unbiased selection, with a constraint of a maximum of one minute per clip"; the listener
#: chooses "the most accurate and efficient answer").  Nothing in it points at one option or at
#: one kind of evidence (the words, or how they are said): that is what the study measures.
#: Paragraphs are separated by blank lines; ``{time_limit}`` is replaced by the limit in words
#: and ``{keys}`` by how an answer is given (:meth:`StudySettings.keys_line`).  The earlier,
#: cue-aware text is kept as an example of a custom ``--instructions`` file:
#: ``docs/instructions-cue-aware.txt``.
DEFAULT_INSTRUCTIONS = """\
Thank you for taking part. You will hear short spoken navigation instructions, the kind a \
person gives a robot that asks for the way. After each one, choose what the robot should do next.

Listen carefully, with headphones if you can, to the whole instruction before you choose. \
The options unlock when the clip has played to the end once; you may replay it as often as you like.

Choose the option you believe is the most accurate and efficient next step for the robot. \
Choose without bias: there are no right or wrong answers, and the order of the options means \
nothing.

{time_limit}

{keys} You can close the page at any time; your link brings you back where you stopped.
"""


@dataclass(frozen=True)
class StudySettings:
    """How the study is run (stored with every vote).

    Attributes
    ----------
    votes_per_clip:
        K: a clip with K votes is served no more (the paper had 20 listeners); None: no cap.
    time_limit_s:
        Seconds a listener has per clip before it is recorded as timed out and
        the next one loads (the paper: one minute); None: no limit.
    transcript:
        Show the release transcription under the player (the paper's
        listeners judged what they heard: hidden by default).
    shuffle_options:
        Show A-D in an order shuffled per listener and clip (E always last).
    confirm:
        A choice only selects an option; a Confirm button (or Enter) casts the
        vote, as on the paper's page.  False: a choice casts the vote at once.
        Stored with every vote (:meth:`stored`); a vote whose stored settings
        lack it was cast before dnia had the step, with no Confirm.
    instructions:
        The first page's text (:data:`DEFAULT_INSTRUCTIONS`); not stored with
        the vote, its sha256 is (``instructions_sha256``).
    """

    votes_per_clip: int | None = 20
    time_limit_s: float | None = 60.0
    transcript: bool = False
    shuffle_options: bool = True
    confirm: bool = True
    instructions: str = field(default=DEFAULT_INSTRUCTIONS, compare=False)

    def __post_init__(self) -> None:
        if self.votes_per_clip is not None and self.votes_per_clip < 1:
            raise DniaError(f"votes per clip must be at least 1, got {self.votes_per_clip}")
        if self.time_limit_s is not None and self.time_limit_s <= 0:
            raise DniaError(f"the time limit must be positive, got {self.time_limit_s} s")

    def stored(self) -> dict[str, Any]:
        """What is stored with each vote: every setting (``confirm`` too) but the
        instructions' text, whose hash each vote keeps instead."""
        out = asdict(self)
        out.pop("instructions")
        return out

    def keys_line(self) -> str:
        """How an answer is given, mouse and keys, as the instructions' ``{keys}`` says it."""
        if self.confirm:
            return (
                "Click an option to select it, then Confirm to give your answer. Keys: space "
                "plays and pauses, 1 to 5 select an option, Enter confirms it, backspace goes "
                "back to the previous clip to change your answer."
            )
        return (
            "Click an option to give your answer; it is saved at once. Keys: space plays and "
            "pauses, 1 to 5 choose an option, backspace goes back to the previous clip to "
            "change your answer."
        )

    def instruction_paragraphs(self) -> list[str]:
        """The instructions as paragraphs, the time limit spelled out."""
        if self.time_limit_s is None:
            limit = "There is no time limit."
        else:
            limit = (
                f"You have at most {self.time_limit_s:g} seconds per clip; when the time is "
                "up the next clip loads."
            )
        text = self.instructions.replace("{time_limit}", limit).replace("{keys}", self.keys_line())
        return [" ".join(p.split()) for p in text.split("\n\n") if p.strip()]


def clip_duration_s(path: Path) -> float | None:
    """A clip's duration in seconds from its file's header; None where it cannot be read."""
    import soundfile  # deferred: libsndfile

    try:
        info = soundfile.info(str(path))
    except (RuntimeError, OSError, ValueError):
        return None
    if not info.samplerate or info.frames < 0:
        return None
    return info.frames / info.samplerate


@dataclass(frozen=True)
class Study:
    """The clips a study serves: the root's annotation rows whose audio file exists.

    ``durations`` holds each clip's length in seconds as its file's header
    says (what a vote is checked heard against); a clip missing there is
    not checked.
    """

    root: Path
    records: dict[str, ClipRecord]
    audio: dict[str, Path]
    settings: StudySettings
    #: The resolved ``ROOT/audio/`` folder every file of ``audio`` lies in.
    audio_dir: Path = Path()
    #: Each clip's duration in seconds, from its file header (absent where unreadable).
    durations: dict[str, float] = field(default_factory=dict)

    @classmethod
    def of_root(cls, root: str | Path, settings: StudySettings | None = None) -> Study:
        """Read ``root``'s annotation; keep the clips that have audio.

        Raises
        ------
        DniaError
            A missing root, a broken annotation, no clip with audio, or clips
            without their five choices yet (new recordings: ``dnia options``
            writes them), named.
        """
        r = open_root(root)
        records = r.records()
        bare = [rec.clip_id for rec in records if not rec.choices]
        if bare:
            raise DniaError(
                f"{r.annotation_path}: {len(bare)} clips have no choices to vote on ({few(bare)}); "
                f"run 'dnia options {r.path} --generator SPEC' first"
            )
        folder = r.audio_dir.resolve()
        audio = {rec.clip_id: r.audio_path(rec).resolve() for rec in records}
        # Only files inside ROOT/audio/ are ever served, whatever a row's file name says.
        audio = {c: p for c, p in audio.items() if p.is_file() and folder in p.parents}
        if not audio:
            raise DniaError(f"{r.audio_dir}: no clip of {r.annotation_path} has audio to listen to")
        kept = {rec.clip_id: rec for rec in records if rec.clip_id in audio}
        durations = {c: d for c, p in audio.items() if (d := clip_duration_s(p)) is not None}
        return cls(
            Path(r.path).resolve(), kept, audio, settings or StudySettings(), folder, durations
        )

    @property
    def clip_ids(self) -> list[str]:
        """The clips, in annotation order."""
        return list(self.records)
