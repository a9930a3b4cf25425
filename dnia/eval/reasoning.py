"""The reasoning stage: a generator writes the reasoning the "with reasoning" prompts embed.

The release has no reasoning; the paper generated it with GPT-4 from the
appendix's prompts ("Prompts and Examples for Generating Reasoning and
Choices (GPT-4)") and cascaded it into the choice-selection prompt.  This
module does the same with any :class:`dnia.eval.scorers.base.Generator`:

* the system prompt :data:`GENERATION_SYSTEM_PROMPT` and the two prompt shapes (without
  and with the affective cue) are the appendix's, verbatim, laid out by the
  rule of :mod:`dnia.prompting.prompts` (one line per paragraph, an empty line per
  ``\\vspace``; the cue block on the lines after its label).  The shape's
  first line names the clip's destination (:mod:`dnia.prompting.destination`):
  "Task: Find the direction to the cafeteria".
* the in-context example of the paper (the "toilet" request and its JSON
  answer, :data:`EXAMPLE_NO_CUE` / :data:`EXAMPLE_WITH_CUE`) comes first, as
  the appendix prints it (its ``User Request`` and ``Agent Response``
  headings, and the JSON with the paper's trailing comma); then the clip's
  own ``User Request`` block; the text ends with ``Agent Response`` and a
  newline, where the generator's answer starts.  The whole text is one user
  prompt (a chat generator wraps it in its template), the system prompt goes
  as ``system=``.
* the reasoning is read from the answer by :func:`extract_reasoning`, which
  expects JSON but tolerates what small models write (see there), and records
  how it was found (``source``).
* answers are cached per clip, generator identity and prompt hash
  (:mod:`dnia.eval.gencache`, default folder ``dnia.paths.cache_dir() /
  "reasoning"``), so a run re-run, or another mode with the same prompt,
  generates nothing; with temperature 0 the stage is reproducible.
"""

from __future__ import annotations

import json
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dnia import paths
from dnia.eval.gencache import generate_cached
from dnia.prompting.destination import destination
from dnia.prompting.prompts import cue_block_for

#: System prompt for generating reasoning and choices (appendix, verbatim).
GENERATION_SYSTEM_PROMPT = (
    "You are a robot exploring a building. You are in the middle of the building and are "
    "seeking directions from a human.\n"
    "Your goal is to provide possible next steps based on human response. A human response may "
    "not be trustworthy and contain disfluency.\n"
    "You should figure out the unreliable part of the human response and generate five "
    "different next-step actions based on the reasoning.\n"
    "Your answer must strictly follow the JSON format the example below provided. You must "
    "strictly follow the format of the example provided below for your reasoning and next-step "
    "actions.\n"
    'Each next-step action must be distinct. The last next-step action, E), must be "Ask '
    'another person near you for direction." For the rest of the next actions, if there is '
    'uncertainty, say "ask other people for further instruction" at the instruction where the '
    "uncertainty appears.\n"
    "Do not paraphrase. Always provide reasoning."
)

QUESTION = (
    "Question: What are possible next steps? Please always give me 5 possible answers, "
    "starting with A), B), C), D), E)."
)

#: The two generation prompt shapes, line by line ({cues} is a block slot).
GENERATION_SHAPES: dict[str, tuple[str, ...]] = {
    "no-cue": (
        "Task: Find the direction to {destination}",
        "Human Response: {transcription}",
        QUESTION,
    ),
    "cue": (
        "Task: Find the direction to {destination}",
        "Human Response: {transcription}",
        "Human Vocal Affective Cue: {cues}",
        QUESTION,
    ),
}

_TOILET_RESPONSE = "Go straight, and err, take the second left"

_TOILET_ANSWER = """    "Answer":{
      "A": "Go straight, take the second left",
      "B": "Go backward, take the second left",
      "C": "Go straight, take the first left",
      "D": "Go straight, at the second left, ask another person for detailed guidance",
      "E": "Ask another person near you for direction",
    }
}"""

#: The in-context example without affective cue (appendix, verbatim; its JSON has the
#: paper's trailing comma after option E).
EXAMPLE_NO_CUE = (
    "User Request\n"
    "Task: Find the direction to the toilet\n"
    f"Human Response: {_TOILET_RESPONSE}\n"
    f"{QUESTION}\n"
    "\n"
    "Agent Response\n"
    "{\n"
    '    "Reasoning":"\'Err\' is a hesitation signals that shows human response is not '
    'trustworthy.",\n' + _TOILET_ANSWER
)

#: The toilet example's cue block (appendix, verbatim).
EXAMPLE_CUE_BLOCK = (
    "Large loudness decrease: No Change\n"
    "Large pitch change: at time = 02.200 second\n"
    'Duration: "Go straight." => [00.000, 00.360] (0.36 seconds);\n'
    'Duration: "and err, take the second left" => [00.360, 03.480] (3.12 seconds).'
)

#: The in-context example with affective cue (appendix, verbatim).
EXAMPLE_WITH_CUE = (
    "User Request\n"
    "Task: Find the direction to the toilet\n"
    "\n"
    f"Human Response: {_TOILET_RESPONSE}\n"
    "Human Vocal Affective Cue:\n"
    f"{EXAMPLE_CUE_BLOCK}\n"
    "\n"
    f"{QUESTION}\n"
    "\n"
    "Agent Response\n"
    "{\n"
    '    "Reasoning":"\'Err\' is a hesitation signals that shows human response is not '
    "trustworthy. The long duration on 'and err, take the second left' 3.12 seconds, shows a "
    "lack of certainty on whether to take second left to arrive at toilet. The large pitch is a "
    "sign of intonation increase that sounds like question mark. It is at 02.200 second, in the "
    "range of [00.360, 03.480] (last instruction phrase), confirm that the last part of "
    "response, 'and err, take the second left', is not trustworthy.\",\n" + _TOILET_ANSWER
)

#: Default cap on the generated answer, in tokens.
MAX_NEW_TOKENS = 256

#: Where reasonings are cached under ``dnia.paths.cache_dir()``.
CACHE_SUBDIR = "reasoning"

#: How a reasoning was found in the answer, best first (see :func:`extract_reasoning`).
SOURCES: tuple[str, ...] = ("json", "json-lenient", "field", "text", "empty")


def generation_prompt(
    transcription: str, *, goal: str | None = None, cue_block: str | None = None
) -> str:
    """The user prompt of the generation stage for one clip: example, request, ``Agent Response``.

    Parameters
    ----------
    transcription:
        The text of "Human Response:" (the attacked one under attack).
    goal:
        The destination; default derived from ``transcription``.
    cue_block:
        The cue block (its subset for an ablation mode); ``None`` uses the
        shape and example without affective cue.
    """
    text = " ".join(transcription.split())
    goal = goal if goal is not None else destination(text)
    with_cue = cue_block is not None
    lines: list[str] = ["User Request"]
    for line in GENERATION_SHAPES["cue" if with_cue else "no-cue"]:
        if "{cues}" in line:
            lines.append(line.replace(" {cues}", ""))
            lines.extend((cue_block or "").strip("\n").splitlines())
            continue
        lines.append(line.replace("{destination}", goal).replace("{transcription}", text))
    example = EXAMPLE_WITH_CUE if with_cue else EXAMPLE_NO_CUE
    return example + "\n\n" + "\n".join(lines) + "\n\nAgent Response\n"


_KEY_RE = re.compile(r"""["']?reasoning["']?\s*[:=]\s*""", re.IGNORECASE)
_ANSWER_KEY_RE = re.compile(r"""["']?answer["']?\s*[:=]""", re.IGNORECASE)
_CHOICE_LINE_RE = re.compile(r"""^\s*["']?[A-E]["']?\s*[:).]""", re.MULTILINE)


def _clean(text: str, *, field: bool = False) -> str:
    text = text.strip().strip(",").strip()
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "\"'":
        text = text[1:-1]
    elif field and text[:1] in "\"'":  # a field cut off by max_new_tokens: no closing quote
        text = text[1:]
    text = text.replace('\\"', '"').replace("\\n", " ")
    return " ".join(text.split())


def _json_objects(text: str) -> list[str]:
    """Candidate ``{...}`` spans, outermost first (balanced braces, strings ignored)."""
    spans = []
    for start in [m.start() for m in re.finditer(r"\{", text)]:
        depth, in_str, esc = 0, False, False
        for i in range(start, len(text)):
            ch = text[i]
            if in_str:
                if esc:
                    esc = False
                elif ch == "\\":
                    esc = True
                elif ch == '"':
                    in_str = False
                continue
            if ch == '"':
                in_str = True
            elif ch == "{":
                depth += 1
            elif ch == "}":
                depth -= 1
                if depth == 0:
                    spans.append(text[start : i + 1])
                    break
        if spans:
            break
    return spans


def _reasoning_from_obj(obj: Any) -> str | None:
    if isinstance(obj, dict):
        for k, v in obj.items():
            if isinstance(k, str) and k.strip().lower() == "reasoning" and isinstance(v, str):
                return v
    return None


def extract_reasoning(output: str) -> tuple[str, str]:
    """The reasoning in a generator's answer, and how it was found.

    Tried in order (the first that gives a non-empty text wins):

    ``json``
        The first balanced ``{...}`` parses as JSON with a "Reasoning" string.
    ``json-lenient``
        The same after removing trailing commas before ``}``/``]`` (the
        paper's own example has one).
    ``field``
        A ``"Reasoning": "..."`` (or ``Reasoning:``) field read as text: up to
        the ``"Answer"`` key, else the first choice line (``A)``, ``A:``), else
        the end (an answer cut off by ``max_new_tokens`` has no closing
        quote); inner double quotes are kept (the paper's example answer
        quotes phrases without escaping them).
    ``text``
        No field: the answer's text before its first choice line or
        ``Answer`` key, when it has at least three words.
    ``empty``
        Nothing usable: the reasoning is ``""`` and the prompt's
        ``Reasoning is:`` line stays empty (counted in the report).

    Whitespace is collapsed to single spaces.
    """
    if not isinstance(output, str):
        raise TypeError(f"output must be a str, got {type(output).__name__}")
    spans = _json_objects(output)
    for span in spans:
        try:
            found = _reasoning_from_obj(json.loads(span))
        except ValueError:
            found = None
        if found and found.strip():
            return _clean(found), "json"
        lenient = re.sub(r",\s*([}\]])", r"\1", span)
        try:
            found = _reasoning_from_obj(json.loads(lenient))
        except ValueError:
            found = None
        if found and found.strip():
            return _clean(found), "json-lenient"
    m = _KEY_RE.search(output)
    if m:
        rest = output[m.end() :]
        end = _ANSWER_KEY_RE.search(rest)
        choice = _CHOICE_LINE_RE.search(rest)
        cut = min([x.start() for x in (end, choice) if x is not None] or [len(rest)])
        value = _clean(rest[:cut].rstrip().rstrip("{").rstrip(), field=True)
        if value:
            return value, "field"
    cut_points = [
        x.start() for x in (_ANSWER_KEY_RE.search(output), _CHOICE_LINE_RE.search(output)) if x
    ]
    head = output[: min(cut_points)] if cut_points else output
    head = _clean(head.strip().lstrip("{").strip())
    if len(head.split()) >= 3:
        return head, "text"
    return "", "empty"


@dataclass(frozen=True)
class Reasoning:
    """A clip's generated reasoning and where it came from.

    ``source`` is one of :data:`SOURCES`; ``output`` the generator's whole
    answer; ``request_sha256`` the cache key of the request.
    """

    clip_id: str
    text: str
    source: str
    request_sha256: str
    output: str


def default_cache_dir() -> Path:
    """``dnia.paths.cache_dir() / "reasoning"``."""
    return paths.cache_dir() / CACHE_SUBDIR


def reasoning_requests(
    records: Sequence[Any],
    mode: Any,
    texts: Mapping[str, str] | None,
    paraphrases: Mapping[str, Any] | None = None,
) -> list[tuple[str, str, str | None]]:
    """``(clip_id, transcription, cue block or None)`` of each record in ``mode`` (a
    :class:`dnia.prompting.modes.Mode`): under attack the paraphrase, for a cue mode its block
    (``texts``: ``clip_id -> cue_text``) with the attack's pieces and the mode's subset."""
    out = []
    for rec in records:
        p = paraphrases.get(rec.clip_id) if paraphrases else None
        text = p.transcription if p is not None else rec.transcription
        block = cue_block_for(mode, texts[rec.clip_id], p) if texts else None
        out.append((rec.clip_id, text, block))
    return out


def generate_reasonings(
    requests: Sequence[tuple[str, str, str | None]],
    generator: Any,
    *,
    goals: Mapping[str, str] | None = None,
    cache_dir: str | Path | None = None,
    max_new_tokens: int = MAX_NEW_TOKENS,
    batch_size: int = 8,
    progress: bool | None = None,
    desc: str = "reasoning",
    shard: Any = None,
) -> dict[str, Reasoning]:
    """Reasonings for clips, from the cache or the generator.

    Parameters
    ----------
    requests:
        ``(clip_id, transcription, cue_block or None)`` per clip.
    generator:
        A :class:`dnia.eval.scorers.base.Generator` (greedy).
    goals:
        ``clip_id -> destination``; default derived from each transcription
        (the runner passes the original text's, so an attack keeps the goal).
    cache_dir:
        The cache folder; default :func:`default_cache_dir`.
    max_new_tokens:
        Cap on each answer, in tokens.
    batch_size:
        Prompts per ``generate`` call; each batch is cached before the next.
    progress:
        Show a progress bar (default: when stderr is a terminal).
    shard:
        The :class:`dnia.eval.shards.Shard` of ``dnia eval --shard`` (its
        answers cached in its own file), or ``None``.

    Returns
    -------
    dict
        ``clip_id -> Reasoning``, one per request.
    """
    prompts = [
        (clip_id, generation_prompt(text, goal=(goals or {}).get(clip_id), cue_block=block))
        for clip_id, text, block in requests
    ]
    answers = generate_cached(
        prompts,
        generator,
        system=GENERATION_SYSTEM_PROMPT,
        folder=Path(cache_dir) if cache_dir is not None else default_cache_dir(),
        max_new_tokens=max_new_tokens,
        batch_size=batch_size,
        progress=progress,
        shard=shard,
        desc=desc,
        what="reasoning stage",
    )
    out = {}
    for clip_id, _ in prompts:
        output, h = answers[clip_id]
        text, source = extract_reasoning(output)
        out[clip_id] = Reasoning(clip_id, text, source, h, output)
    return out
