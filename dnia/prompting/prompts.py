"""The paper's choice-selection prompts, built for DNIA clips.

The system prompt and the three prompt shapes are those of the paper's
appendix "Prompts and Examples for Choice Selection (GPT-3.5)", verbatim;
the ``# To be filled in`` markers are the slots.  How the appendix's boxes are
turned into text (one rule for every shape):

* each paragraph of a box is one line; a ``\\vspace`` between paragraphs is
  one empty line (so the three paragraphs of the system prompt are three
  consecutive lines);
* the slots ``Human Response: {}``, ``Your goal is to find the direction to
  the Cafeteria`` and ``Reasoning is: {}`` take their text on the same line;
* the multi-line blocks go on the lines after their label: ``Choices:`` is
  followed by one ``A: ...`` line per option (A..E, as in the appendix's
  examples), and ``Human Affective Cue:`` by the lines of ``cue_text``;
* the paper scored with a completions model (``gpt-3.5-turbo-instruct``),
  which has no system role, so the system prompt and the shape are joined
  into one text by :data:`JOIN` (an empty line): ``SYSTEM + "\\n\\n" +
  shape``;
* the prompt ends with ``Answer:`` and no space, so the next token is the
  letter with its space, ``" A"`` .. ``" E"`` (the tokens the paper put its
  logit bias on).

``cues-noreason`` (the ablation's "without reasoning" cue rows) has no box of
its own in the paper: it is the third shape without its ``Reasoning is:``
paragraph.

Audio modes (not in the paper) mark where the clip's audio goes with
:data:`dnia.prompting.item.AUDIO_SLOT`: ``audio`` fills the transcription
slot with it (``Human Response: [audio]``), ``audio+BASE`` puts it before the
transcription of BASE's prompt (``Human Response: [audio] go left ...``).
Everything else is BASE's prompt, so an audio mode and its text mode differ
by the audio alone.

Every prompt of a run starts with :data:`PREFIX` (the system prompt, the
empty line and ``Human Response:``), which is :attr:`PromptItem.prefix`: a
scorer computes it once.  It ends right before the space that starts the
transcription, a token boundary for BPE tokenizers.

:func:`build_prompts` is pure: no model, no I/O.  Cue texts, reasonings and
attack paraphrases are given to it (the runner computes them).
"""

from __future__ import annotations

import hashlib
from collections.abc import Mapping, Sequence
from typing import Any, Protocol

from dnia.cue_kinds import prefix
from dnia.cues.text import filter_cue_text
from dnia.errors import DniaError
from dnia.prompting.destination import destination
from dnia.prompting.item import AUDIO_SLOT, ClipAudio, PromptItem
from dnia.prompting.modes import Mode, parse_modes
from dnia.prompting.rotations import IDENTITY, shown
from dnia.vocabulary import LETTERS

#: System prompt for selecting an answer from choices (appendix, verbatim).
SCORING_SYSTEM_PROMPT = (
    "You are a robot exploring a building. You are in the middle of the building and are "
    "seeking directions from a human.\n"
    "Your goal is to provide possible next steps based on human response. The human response "
    "may not be trustworthy and contain disfluency. Based on the following information, find "
    "the optimal choice that most accurately reflects the human response.\n"
    "If the human response is not trustworthy, you should choose the choice that asks for help "
    "at the uncertain instruction part."
)

#: Joins the system prompt and the prompt shape (an empty line).
JOIN = "\n\n"

#: The part every prompt starts with (``PromptItem.prefix``).
PREFIX = SCORING_SYSTEM_PROMPT + JOIN + "Human Response:"

# The paragraphs the shapes share ("" = a \\vspace).
_RESPONSE = ("Human Response: {transcription}", "")
_CUE = ("Human Affective Cue: {cues}", "")
_GOAL = "Your goal is to find the direction to {destination}"
_REASONING = ("Reasoning is: {reasoning}", "")
_ASK = ("Question: where should you go next?", "", "Choices: {choices}", "Answer:")

#: The prompt shapes, line by line, as the appendix prints them ("" = a \\vspace).
#: Slots: {transcription}, {destination}, {reasoning}; block slots: {cues}, {choices}.
SCORING_SHAPES: dict[str, tuple[str, ...]] = {
    "transcript": (*_RESPONSE, _GOAL, *_ASK),
    "reasoning": (*_RESPONSE, _GOAL, "", *_REASONING, *_ASK),
    "cues": (*_RESPONSE, *_CUE, _GOAL, "", *_REASONING, *_ASK),
    # Not in the paper: the third shape without its reasoning paragraph.
    "cues-noreason": (*_RESPONSE, *_CUE, _GOAL, "", *_ASK),
}

_BLOCK_SLOTS = ("{cues}", "{choices}")


class AttackText(Protocol):
    """What :func:`build_prompts` needs of an attack paraphrase (see :mod:`dnia.eval.attack`)."""

    paraphraser: str
    transcription: str
    pieces: tuple[str, ...]


def prompt_sha256(prompt: str) -> str:
    """The sha256 of a prompt's UTF-8 text (the results cache key)."""
    return hashlib.sha256(prompt.encode("utf-8")).hexdigest()


def paper_form(base: str) -> str:
    """A shape as the appendix prints it: slots as ``{} # To be filled in``, goal "the Cafeteria".

    Used by the tests to compare :data:`SCORING_SHAPES` with the paper's text.
    """
    text = "\n".join(SCORING_SHAPES[base])
    for slot in ("{transcription}", "{reasoning}", "{cues}", "{choices}"):
        text = text.replace(slot, "{} # To be filled in")
    return text.replace("{destination}", "the Cafeteria")


def render_choices(choices: Sequence[str]) -> str:
    """The choices block: one ``A: ...`` line per option, A to E.

    Raises
    ------
    DniaError
        When there are not exactly five options.
    """
    if len(choices) != len(LETTERS):
        raise DniaError(f"expected five choices A-E, got {len(choices)}")
    return "\n".join(f"{letter}: {' '.join(str(c).split())}" for letter, c in zip(LETTERS, choices))


def _render_shape(base: str, slots: Mapping[str, str]) -> str:
    out: list[str] = []
    for line in SCORING_SHAPES[base]:
        block = next((s for s in _BLOCK_SLOTS if s in line), None)
        if block is not None:
            label = line.replace(block, "").rstrip()
            out.append(label)
            body = slots[block.strip("{}")]
            if body:
                out.extend(body.splitlines())
            continue
        for key in ("transcription", "destination", "reasoning"):
            token = "{" + key + "}"
            if token in line:
                line = line.replace(token, slots[key])
        out.append(line)
    return "\n".join(out)


def render_prompt(
    mode: Mode | str,
    *,
    transcription: str,
    choices: Sequence[str],
    goal: str,
    reasoning: str | None = None,
    cue_block: str | None = None,
) -> str:
    """The full prompt text (system prompt + shape) of one clip in one mode.

    Parameters
    ----------
    mode:
        The mode; its base picks the shape.
    transcription, choices:
        What fills "Human Response:" and the choices block.
    goal:
        The destination noun phrase ("the cafeteria").
    reasoning:
        Required for modes with reasoning; whitespace is collapsed to one line.
    cue_block:
        Required for cue modes: the (subset of the) cue block.
    """
    mode = parse_modes(mode)[0] if isinstance(mode, str) else mode
    heard = " ".join(transcription.split())
    if mode.audio == "alone":
        heard = AUDIO_SLOT
    elif mode.audio:
        heard = f"{AUDIO_SLOT} {heard}".rstrip()
    slots = {
        "transcription": heard,
        "destination": goal,
        "choices": render_choices(choices),
        "reasoning": " ".join((reasoning or "").split()),
        "cues": (cue_block or "").strip("\n"),
    }
    if mode.reasoning and reasoning is None:
        raise DniaError(f"mode {mode}: a reasoning is required")
    if mode.has_cues and cue_block is None:
        raise DniaError(f"mode {mode}: a cue block is required")
    return SCORING_SYSTEM_PROMPT + JOIN + _render_shape(mode.base, slots)


def _field(record: Any, name: str) -> Any:
    if isinstance(record, Mapping):
        return record[name]
    return getattr(record, name)


def _lookup(table: Mapping | None, clip_id: str, mode: Mode) -> Any:
    if table is None:
        return None
    for key in ((clip_id, mode.name), clip_id):
        if key in table:
            return table[key]
    return None


def replace_duration_texts(cue_text: str, pieces: Sequence[str]) -> str:
    """``cue_text`` with the quoted sub-instruction of each ``Duration:`` line replaced, in order.

    The paper's attack keeps the times and replaces the words
    (appendix "Adversarial Attack Example").

    A block without ``Duration:`` lines (a clip the aligner timed no word
    of, ``dnia precompute-cues``) is returned as it is.

    Raises
    ------
    ValueError
        When the number of ``Duration:`` lines differs from ``len(pieces)``.
    """
    lines = cue_text.splitlines()
    duration = prefix("duration")
    idx = [i for i, line in enumerate(lines) if line.lstrip().startswith(duration)]
    if not idx:
        return cue_text
    if len(idx) != len(pieces):
        raise ValueError(
            f"the cue block has {len(idx)} Duration lines but the paraphrase {len(pieces)} pieces"
        )
    for i, piece in zip(idx, pieces):
        line = lines[i]
        first = line.find('"')
        last = line.find('" =>', first + 1)
        if first < 0 or last < 0:
            raise ValueError(f"cannot find the quoted sub-instruction in {line!r}")
        lines[i] = line[: first + 1] + piece + line[last:]
    return "\n".join(lines)


def cue_block_for(mode: Mode, cue_text: str | None, attack: AttackText | None = None) -> str | None:
    """The cue block a mode's prompt holds: the attack's sub-instructions, then the mode's subset.

    ``None`` for modes without a cue block.

    Raises
    ------
    ValueError
        When a cue mode has no ``cue_text``, or the attack's pieces do not
        match the block's ``Duration:`` lines.
    """
    if not mode.has_cues:
        return None
    if cue_text is None:
        raise ValueError("no cue block")
    block = cue_text
    if mode.attack is not None and attack is not None:
        block = replace_duration_texts(block, attack.pieces)
    return filter_cue_text(block, mode.cues)


def _record_fields(record: Any) -> tuple[str, str, tuple[str, ...], str]:
    """``(clip_id, transcription, choices, uncertainty)`` of a record, five choices checked."""
    clip_id = str(_field(record, "clip_id"))
    original = str(_field(record, "transcription"))
    choices = tuple(str(c) for c in _field(record, "choices"))
    uncertainty = str(_field(record, "uncertainty"))
    if len(choices) != len(LETTERS):
        raise DniaError(f"clip {clip_id}: expected five choices A-E, got {len(choices)}")
    return clip_id, original, choices, uncertainty


def _attacked(
    clip_id: str, mode: Mode, attack: AttackText | None, text: str, choices: tuple[str, ...]
) -> tuple[str, tuple[str, ...]]:
    """The transcription and choices of a prompt: under attack, the paraphrase in both."""
    if mode.attack is None:
        return text, choices
    if attack is None:
        raise DniaError(f"clip {clip_id}: mode {mode} needs the clip's {mode.attack} paraphrase")
    if attack.paraphraser != mode.attack:
        raise DniaError(f"clip {clip_id}: mode {mode} was given a {attack.paraphraser} paraphrase")
    return attack.transcription, (attack.transcription, *choices[1:])


def build_prompt(
    record: Any,
    mode: Mode | str,
    *,
    cue_text: str | None = None,
    reasoning: str | None = None,
    attack: AttackText | None = None,
    audio: ClipAudio | None = None,
    rotation: str = IDENTITY,
) -> PromptItem:
    """One clip's prompt in one mode.

    Parameters
    ----------
    record:
        A :class:`dnia.sources.ClipRecord` or a mapping with ``clip_id``,
        ``transcription``, ``choices`` (five options) and ``uncertainty``
        (a clips-table row).
    mode:
        A :class:`Mode` or a mode name.
    cue_text:
        The clip's full cue block (cue modes); the mode's subset is kept.
    reasoning:
        The clip's reasoning (modes with reasoning).
    attack:
        The clip's paraphrase (attack modes): it replaces the transcription
        and option A; for cue modes its pieces replace the sub-instructions
        of the ``Duration:`` lines.  The goal sentence keeps the destination
        of the original text.
    audio:
        The clip's audio file (audio modes).
    rotation:
        The order the options are shown in (:mod:`dnia.prompting.rotations`),
        applied after the attack put its paraphrase in option A; the
        paper's order by default.

    Raises
    ------
    DniaError
        Naming the clip and what is missing.
    """
    mode = parse_modes(mode)[0] if isinstance(mode, str) else mode
    clip_id, original, choices, uncertainty = _record_fields(record)
    goal = destination(original)
    if mode.has_cues and cue_text is None:
        raise DniaError(
            f"clip {clip_id}: mode {mode} needs the clip's cue block from "
            "ROOT/derived/cues.parquet; compute it with 'dnia precompute-cues ROOT'"
        )
    text, choices = _attacked(clip_id, mode, attack, original, choices)
    choices = shown(choices, rotation)
    try:
        block = cue_block_for(mode, cue_text, attack)
    except ValueError as exc:
        raise DniaError(f"clip {clip_id}: mode {mode}: {exc}") from None
    if mode.reasoning and reasoning is None:
        raise DniaError(
            f"clip {clip_id}: mode {mode} needs a reasoning (generated by the reasoning stage: "
            "dnia eval --generator SPEC)"
        )
    prompt = render_prompt(
        mode,
        transcription=text,
        choices=choices,
        goal=goal,
        reasoning=reasoning,
        cue_block=block,
    )
    assert prompt.startswith(PREFIX)
    if mode.has_audio:
        _check_audio(clip_id, mode, prompt, audio)
    return PromptItem(
        clip_id=clip_id,
        mode=mode.name,
        prompt=prompt,
        prefix=PREFIX,
        transcription=" ".join(text.split()),
        choices=choices,
        uncertainty=uncertainty,
        audio=audio.path if audio is not None and mode.has_audio else "",
        audio_sha256=audio.sha256 if audio is not None and mode.has_audio else "",
        rotation="" if rotation == IDENTITY else rotation,
    )


def _check_audio(clip_id: str, mode: Mode, prompt: str, audio: ClipAudio | None) -> None:
    """An audio mode's item has an audio file, and its prompt holds the slot once."""
    if audio is None:
        raise DniaError(
            f"clip {clip_id}: mode {mode} attaches the clip's audio, and the clip has no "
            "audio file in ROOT/audio/"
        )
    if prompt.count(AUDIO_SLOT) != 1:
        raise DniaError(
            f"clip {clip_id}: its text holds {AUDIO_SLOT!r}, which marks where an audio "
            f"mode's prompt holds the audio; mode {mode} cannot place the audio"
        )


def build_prompts(
    records: Sequence[Any],
    modes: str | Mode | Sequence[str | Mode],
    *,
    cue_texts: Mapping[str, str] | None = None,
    reasonings: Mapping[Any, str] | None = None,
    attack: Mapping[Any, AttackText] | None = None,
    audio: Mapping[str, ClipAudio] | None = None,
    rotations: Sequence[str] = (IDENTITY,),
) -> list[PromptItem]:
    """The prompts of every record in every mode: modes outer, records inner, in order
    (each record's ``rotations`` of its options innermost).

    Parameters
    ----------
    records:
        Clip records or clips-table rows (see :func:`build_prompt`).
    modes:
        Mode names (``"transcript,cues-noreason[pitch]"``), :class:`Mode`
        objects, or a sequence of either.
    cue_texts:
        ``clip_id -> cue_text`` (the cues table), needed by cue modes.
    reasonings:
        The reasoning per clip, keyed ``(clip_id, mode name)`` or ``clip_id``
        (the first found is used), needed by modes with reasoning.
    attack:
        The paraphrase per clip, keyed ``(clip_id, mode name)`` or
        ``clip_id``, needed by attack modes.
    audio:
        ``clip_id -> ClipAudio``, needed by audio modes.
    rotations:
        The orders of the options each prompt is built in
        (:func:`dnia.prompting.rotations.rotations`); the paper's order alone
        by default.

    Raises
    ------
    DniaError
        For an unknown mode, or naming the first clip whose cue block,
        reasoning, paraphrase or audio is missing.
    """
    parsed = parse_modes(modes)
    items: list[PromptItem] = []
    for mode in parsed:
        for record in records:
            clip_id = str(_field(record, "clip_id"))
            items.extend(
                build_prompt(
                    record,
                    mode,
                    cue_text=(cue_texts or {}).get(clip_id) if mode.has_cues else None,
                    reasoning=_lookup(reasonings, clip_id, mode) if mode.reasoning else None,
                    attack=_lookup(attack, clip_id, mode) if mode.attack else None,
                    audio=(audio or {}).get(clip_id) if mode.has_audio else None,
                    rotation=rotation,
                )
                for rotation in rotations
            )
    return items
