"""Modes: what a prompt holds (reasoning, which vocal cues, an attack).

``dnia eval --modes``, the loader's ``prompts`` configs and the lm-eval
export name their prompts by mode.  A mode name is read left to right::

    [ "audio+" ] BASE [ "[" CUE, ... "]" ] [ "{" "l=" THETA_L "," "p=" THETA_P "}" ]
         [ "+attack=" PARAPHRASER ] [ "+wording=directional" ]
    "audio" [ "+attack=" PARAPHRASER ]

``audio``
    The clip's audio in place of the transcription: "Human Response:" is
    followed by the audio itself (:data:`dnia.prompting.item.AUDIO_SLOT`
    marks where), and the prompt holds no transcription, reasoning or cue
    block.  Only a scorer that hears audio (``hf-audio:``,
    ``openai-audio:``) scores it.
``audio+BASE``
    BASE's prompt with the clip's audio attached right after "Human
    Response:", before the transcription (``audio+transcript``,
    ``audio+reasoning``, ``audio+cues``, ``audio+cues-noreason``, and their
    cue subsets, thresholds, attacks and wordings): the same prompt as BASE
    but for the audio, so each audio mode differs from its text mode by the
    audio alone.

``BASE``
    ``transcript`` (transcription only), ``reasoning`` (transcription and
    reasoning), ``cues`` (transcription, reasoning and the vocal cue block:
    the paper's "Ours"), ``cues-noreason`` (transcription and the cue block).
``[CUE, ...]``
    For ``cues`` and ``cues-noreason``: the subset of the cue kinds
    (:mod:`dnia.cue_kinds`: ``pitch``, ``loudness``, ``duration``) kept in
    the cue block (the paper's Table
    "Ablation Study").  The full subset is the bare name (``cues``); the
    empty subset is ``reasoning`` / ``transcript``.
``{l=..., p=...}``
    For cue modes: the loudness and pitch lines recomputed from the
    ``frames`` table at these thresholds (loudness on the cue table's linear
    scale, pitch in Hz) instead of taken from the ``cues`` table (the
    paper's "Sensitivity Study").
``+attack=rule`` / ``+attack=llm``
    The adversarial attack: the transcription paraphrased to sound certain by
    the rule-based or the LLM paraphraser, and option A replaced by the
    paraphrase (:mod:`dnia.eval.attack`).
``+wording=directional``
    For cue modes: the loudness line names the direction of the change
    ("Large loudness increase" where the audio got louder) instead of the
    paper's wording ("Large loudness decrease" for the largest absolute
    change, whichever way it went; the default, left out of the name).  So
    the two wordings are two modes, side by side in one output folder.

Names are canonical: cues in the paper's order (pitch, loudness, duration),
thresholds with ``%g``.  :func:`parse_mode` accepts any order and spacing and
returns the canonical :class:`Mode`; ``str(mode)`` is its canonical name.
"""

from __future__ import annotations

import math
import re
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

from dnia.cue_kinds import ablation_subsets, paper_order
from dnia.errors import DniaError

#: The paraphrasers of the adversarial attack.
ATTACKS: tuple[str, ...] = ("rule", "llm")

#: How a cue block's loudness line is worded (:data:`dnia.cues.text.CUE_WORDINGS`); the first
#: is the paper's and the default.
WORDINGS: tuple[str, ...] = ("paper", "directional")

#: Base names and what they hold: (reasoning, cue block).
BASES: dict[str, tuple[bool, bool]] = {
    "transcript": (False, False),
    "reasoning": (True, False),
    "cues": (True, True),
    "cues-noreason": (False, True),
}

#: The paper's three methods (Table "Winning Rate by Context and Audio Type").
PAPER_METHODS: tuple[str, ...] = ("transcript", "reasoning", "cues")

#: How a mode attaches the clip's audio: not at all, in place of the transcription
#: (``audio``), or beside the text of a text mode (``audio+BASE``).
AUDIO_FORMS: tuple[str, ...] = ("", "alone", "beside")

#: The audio modes ``dnia eval --modes`` names in its help and the report compares.
AUDIO_METHODS: tuple[str, ...] = ("audio", "audio+transcript", "audio+cues")

_MODE_RE = re.compile(
    r"""^(?:(?P<audio>audio)\+)?
        (?P<base>[a-z-]+)
        (?:\[(?P<cues>[^\]]*)\])?
        (?:\{(?P<thr>[^}]*)\})?
        (?:\+attack=(?P<attack>[a-z]+))?
        (?:\+wording=(?P<wording>[a-z]+))?$""",
    re.VERBOSE,
)


class ModeError(DniaError):
    """A mode name that cannot be parsed; the message says what is accepted."""


@dataclass(frozen=True, order=True)
class Mode:
    """One mode.

    Attributes
    ----------
    reasoning:
        The prompt holds a generated reasoning ("Reasoning is: ...").
    cues:
        The vocal cues in the cue block, a subset of the cue kinds in the
        paper's order (:func:`dnia.cue_kinds.paper_order`); empty for no cue
        block.
    thresholds:
        ``(loudness, pitch_hz)`` to recompute the loudness and pitch lines
        from the frames table, or ``None`` to use the cues table as it is.
    attack:
        ``"rule"`` or ``"llm"`` for the adversarial paraphrase, else ``None``.
    wording:
        How the cue block's loudness line is worded: ``"paper"`` (the
        default) or ``"directional"``; cue modes only.
    audio:
        How the clip's audio is attached (:data:`AUDIO_FORMS`): ``""`` (a
        text mode), ``"alone"`` (``audio``: in place of the transcription;
        no reasoning, no cue block) or ``"beside"`` (``audio+BASE``).
    """

    reasoning: bool
    cues: tuple[str, ...] = ()
    thresholds: tuple[float, float] | None = None
    attack: str | None = None
    wording: str = "paper"
    audio: str = ""

    def __post_init__(self) -> None:
        kinds = paper_order()
        if any(c not in kinds for c in self.cues):
            raise ModeError(f"unknown cue(s) in {self.cues}; expected some of {list(kinds)}")
        ordered = tuple(c for c in kinds if c in self.cues)
        if ordered != self.cues:
            object.__setattr__(self, "cues", ordered)
        if self.thresholds is not None and not self.cues:
            raise ModeError("thresholds apply only to modes with a cue block")
        if self.attack is not None and self.attack not in ATTACKS:
            raise ModeError(f"unknown attack {self.attack!r}; expected one of {list(ATTACKS)}")
        if self.wording not in WORDINGS:
            raise ModeError(f"unknown wording {self.wording!r}; expected one of {list(WORDINGS)}")
        if self.wording != WORDINGS[0] and not self.cues:
            raise ModeError("a cue wording applies only to modes with a cue block")
        if self.audio not in AUDIO_FORMS:
            raise ModeError(f"unknown audio form {self.audio!r}; expected one of {AUDIO_FORMS}")
        if self.audio == "alone" and (self.reasoning or self.cues):
            raise ModeError(
                "the audio mode holds no transcription, reasoning or cue block; "
                "use audio+reasoning or audio+cues for the audio beside them"
            )

    @property
    def base(self) -> str:
        """The text shape: ``transcript``, ``reasoning``, ``cues`` or ``cues-noreason``
        (``transcript`` for ``audio``, whose transcription slot holds the audio)."""
        if self.cues:
            return "cues" if self.reasoning else "cues-noreason"
        return "reasoning" if self.reasoning else "transcript"

    @property
    def has_cues(self) -> bool:
        """True when the prompt holds a cue block (it needs the cues table)."""
        return bool(self.cues)

    @property
    def has_audio(self) -> bool:
        """True when the prompt attaches the clip's audio (only scorers that hear audio score it)."""
        return bool(self.audio)

    @property
    def needs_model_output(self) -> bool:
        """True when building the prompt needs a generator (reasoning or the LLM attack)."""
        return self.reasoning or self.attack == "llm"

    @property
    def name(self) -> str:
        """The canonical mode name (see the module docstring)."""
        if self.audio == "alone":
            return "audio" + (f"+attack={self.attack}" if self.attack else "")
        out = ("audio+" if self.audio else "") + self.base
        if self.cues and self.cues != paper_order():
            out += "[" + ",".join(self.cues) + "]"
        if self.thresholds is not None:
            loud, pitch = self.thresholds
            out += f"{{l={loud:g},p={pitch:g}}}"
        if self.attack:
            out += f"+attack={self.attack}"
        if self.wording != WORDINGS[0]:
            out += f"+wording={self.wording}"
        return out

    def clean(self) -> Mode:
        """The same mode without the attack (what the attack's decrease is measured against)."""
        return Mode(self.reasoning, self.cues, self.thresholds, None, self.wording, self.audio)

    def with_attack(self, attack: str | None) -> Mode:
        """The same mode under ``attack`` (``None`` removes it)."""
        return Mode(self.reasoning, self.cues, self.thresholds, attack, self.wording, self.audio)

    def without_audio(self) -> Mode:
        """The text mode this mode attaches the audio to (``audio`` alone: ``transcript``)."""
        return Mode(self.reasoning, self.cues, self.thresholds, self.attack, self.wording)

    def with_audio(self, audio: str = "beside") -> Mode:
        """The same prompt with the clip's audio attached (:data:`AUDIO_FORMS`)."""
        return Mode(self.reasoning, self.cues, self.thresholds, self.attack, self.wording, audio)

    def with_cues(self, cues: Iterable[str]) -> Mode:
        """The same mode with another cue subset (an empty one drops the cue block)."""
        cues = tuple(cues)
        return Mode(
            self.reasoning,
            cues,
            self.thresholds if cues else None,
            self.attack,
            self.wording if cues else WORDINGS[0],
            self.audio,
        )

    def with_wording(self, wording: str) -> Mode:
        """The same mode with another cue wording; a mode without a cue block is unchanged."""
        if not self.cues:
            return self
        return Mode(self.reasoning, self.cues, self.thresholds, self.attack, wording, self.audio)

    def __str__(self) -> str:
        return self.name


def _parse_cue_list(text: str, mode: str) -> tuple[str, ...]:
    kinds = paper_order()
    items = [c.strip().lower() for c in text.split(",") if c.strip()]
    bad = [c for c in items if c not in kinds]
    if bad:
        raise ModeError(
            f"mode {mode!r}: unknown cue(s) {', '.join(bad)}; expected some of {', '.join(kinds)}"
        )
    if len(set(items)) != len(items):
        raise ModeError(f"mode {mode!r}: a cue is listed twice")
    return tuple(items)


def _parse_thresholds(text: str, mode: str) -> tuple[float, float]:
    values: dict[str, float] = {}
    for part in text.split(","):
        key, sep, value = part.partition("=")
        key = key.strip().lower()
        if not sep or key not in ("l", "p") or key in values:
            raise ModeError(
                f"mode {mode!r}: thresholds must read {{l=LOUDNESS,p=PITCH_HZ}}, "
                f"e.g. {{l=0.05,p=500}}"
            )
        try:
            values[key] = float(value)
        except ValueError:
            raise ModeError(f"mode {mode!r}: threshold {value.strip()!r} is not a number") from None
        if not (math.isfinite(values[key]) and values[key] > 0):
            raise ModeError(f"mode {mode!r}: thresholds must be positive finite numbers")
    if set(values) != {"l", "p"}:
        raise ModeError(f"mode {mode!r}: give both thresholds, e.g. {{l=0.05,p=500}}")
    return values["l"], values["p"]


def _attack(m: re.Match, raw: str) -> str | None:
    attack = m.group("attack")
    if attack is not None and attack not in ATTACKS:
        raise ModeError(f"mode {raw!r}: unknown attack {attack!r}; expected rule or llm")
    return attack


def _audio_alone(m: re.Match, raw: str) -> Mode:
    """``audio`` (optionally ``+attack=...``): the clip in place of the transcription."""
    if any(m.group(g) is not None for g in ("cues", "thr", "wording")):
        raise ModeError(
            f"mode {raw!r}: the audio mode holds no cue block; use audio+cues or "
            "audio+cues-noreason for the audio beside the cues"
        )
    return Mode(False, attack=_attack(m, raw), audio="alone")


def parse_mode(text: str | Mode) -> Mode:
    """Parse one mode name (see the module docstring) into a canonical :class:`Mode`.

    Raises
    ------
    ModeError
        Naming the mode and what is accepted.
    """
    if isinstance(text, Mode):
        return text
    raw = str(text)
    compact = re.sub(r"\s+", "", raw).lower()
    m = _MODE_RE.match(compact)
    alone = m is not None and m.group("base") == "audio" and m.group("audio") is None
    if alone:
        return _audio_alone(m, raw)
    if not m or m.group("base") not in BASES:
        raise ModeError(
            f"unknown mode {raw!r}; expected transcript, reasoning, cues, cues-noreason, "
            "a cue subset such as cues[pitch,loudness] or cues-noreason[duration], "
            "optionally {l=0.05,p=500}, +attack=rule or +attack=llm, and +wording=directional; "
            "audio, or audio+ before any of them (audio+transcript, audio+cues)"
        )
    reasoning, has_block = BASES[m.group("base")]
    cues: tuple[str, ...] = paper_order() if has_block else ()
    if m.group("cues") is not None:
        if not has_block:
            raise ModeError(f"mode {raw!r}: a cue subset applies to cues and cues-noreason only")
        cues = _parse_cue_list(m.group("cues"), raw)
    thresholds = None
    if m.group("thr") is not None:
        if not cues:
            raise ModeError(f"mode {raw!r}: thresholds apply only to modes with a cue block")
        thresholds = _parse_thresholds(m.group("thr"), raw)
    wording = m.group("wording") or WORDINGS[0]
    if wording not in WORDINGS:
        raise ModeError(
            f"mode {raw!r}: unknown wording {wording!r}; expected {' or '.join(WORDINGS)}"
        )
    if wording != WORDINGS[0] and not cues:
        raise ModeError(f"mode {raw!r}: a cue wording applies only to cues and cues-noreason")
    audio = "beside" if m.group("audio") else ""
    return Mode(reasoning, cues, thresholds, _attack(m, raw), wording, audio)


def split_mode_list(text: str) -> list[str]:
    """Split ``"transcript,cues[pitch,loudness]"`` at the commas outside brackets."""
    parts, depth, current = [], 0, []
    for ch in text:
        if ch in "[{":
            depth += 1
        elif ch in "]}":
            depth = max(0, depth - 1)
        if ch == "," and depth == 0:
            parts.append("".join(current))
            current = []
        else:
            current.append(ch)
    parts.append("".join(current))
    return [p.strip() for p in parts if p.strip()]


def parse_modes(modes: str | Mode | Sequence[str | Mode]) -> list[Mode]:
    """Parse a comma-separated list (or a sequence) of mode names; duplicates dropped, order kept.

    Raises
    ------
    ModeError
        For an empty list or any unknown mode.
    """
    if isinstance(modes, Mode):
        items: list[str | Mode] = [modes]
    elif isinstance(modes, str):
        items = list(split_mode_list(modes))
    else:
        items = []
        for m in modes:
            items.extend(split_mode_list(m) if isinstance(m, str) else [m])
    out: list[Mode] = []
    for item in items:
        mode = parse_mode(item)
        if mode not in out:
            out.append(mode)
    if not out:
        raise ModeError("no mode given; expected e.g. transcript,reasoning,cues")
    return out


def ablation_modes() -> list[Mode]:
    """The paper's ablation grid: every cue subset (8) without and with reasoning (16 modes).

    The empty subset is ``transcript`` / ``reasoning``.  Order: without
    reasoning first, subsets in the paper's table order
    (:func:`dnia.cue_kinds.ablation_subsets`).
    """
    return [Mode(reasoning, s) for reasoning in (False, True) for s in ablation_subsets()]


#: The thresholds of the paper's Table "Sensitivity Study": (loudness, pitch Hz).
SENSITIVITY_THRESHOLDS: tuple[tuple[float, float], ...] = (
    (0.03, 300.0),
    (0.05, 300.0),
    (0.03, 500.0),
    (0.05, 500.0),
)
