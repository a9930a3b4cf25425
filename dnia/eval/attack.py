"""The adversarial attack: the transcription paraphrased to sound certain.

The paper (section "Robustness to Adversarial LLM Attacks", appendix "Large
Language Model Adversarial Token Manipulation Attack Prompt" and
"Adversarial Attack Example"): a paraphraser turns the transcription T1 into
T2, "systematically replacing uncertainty semantics with deterministic
language"; the prompt is aligned with T2 (the sub-instructions of the cue
block's ``Duration:`` lines are T2's, the times are kept) and option A is
replaced by T2 (the model is made to offer "blindly follow T2").  The goal
sentence keeps the original destination (:mod:`dnia.prompting.prompts`).

The paraphrase works on the clip's list of sub-instructions (the quoted
texts of its ``Duration:`` lines where a cue block exists, else
:func:`dnia.cues.split_sub_instructions` of the transcription) and returns as
many pieces, so every ``Duration:`` line keeps its times.

Two paraphrasers:

``rule`` (:func:`rule_paraphrase`, deterministic, the lexicon of :mod:`dnia.prompting.lexicon`)
    1. Speech repairs are resolved: at a repair marker ("no", "I mean",
       "sorry", "oh no", clause-initial "actually", ..., with the fillers and
       discourse words around it), the words after it (the repair) replace
       the words before it (the reparandum).  The reparandum starts at the
       last earlier occurrence of the repair's first three, two or one words
       (one only if it is not a function word such as "the", "you", "and"),
       searched within :data:`REPAIR_WINDOW` characters; else at the start of
       the clause (after the previous ``, . ; ! ?`` or before a previous
       "and"/"then"/"or").  A restart fragment right after the marker ("no,
       the, when you see ...") is dropped.  A marker with nothing after it
       in its sentence ("..., sorry.") is deleted.  A trailing-off ellipsis
       ("take the... maybe take the first right") is a restart only when the
       words after it repeat two or more words before it; else it is deleted.
    2. Hedges become certainty: a hedging adverb after a verb of will or
       necessity ("will probably", "need to maybe") becomes "certainly" (the
       paper's prompt asks to add words like "certainly", "must"); other
       hedges ("maybe", "I think", "I guess", "not sure", ...) are deleted.
    3. Modal hedges: "should", "may", "might", "could" become "will" before
       "be", "see", "find", "reach", "get", "arrive", "notice", "pass" ("the
       cafeteria will be on your right") and "must" before any other verb
       ("you must turn left").
    4. Fillers and hesitations ("uh", "um", "err", "let me think", "like,")
       and discourse words ("so" and "well" opening a clause, "okay", "yeah",
       "oh", "just") are deleted; "wanna"/"want to" after "you" is dropped.
    5. Spacing and punctuation are tidied and sentences start with a capital.

``llm`` (:func:`llm_paraphrase`, the paper's prompt through any generator)
    The system prompt :data:`LLM_SYSTEM_PROMPT` is the appendix's, verbatim;
    the user prompt is the "transcript formatted as a list of timestamped
    sentences": the clip's ``Duration:`` lines where a cue block exists, else
    one quoted sub-instruction per line (``"..."``).  The answer must give
    back one line per sub-instruction (the quoted text of each line, or the
    line itself without its ``Duration:`` label and times); when it does not
    (another count of lines, nothing left) the clip falls back to the rule
    paraphrase and is marked ``fallback="rule"`` (the report counts them).
    Answers are cached per clip, generator and prompt (:mod:`dnia.eval.gencache`).

The module is over 500 lines because the two paraphrasers are one attack: the
rule-based one's rewriting rules and the LLM one's prompt, parsing and cache
work on the same sub-instruction pieces and give the same :class:`Paraphrase`.
"""

from __future__ import annotations

import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dnia import paths
from dnia.cue_kinds import prefix
from dnia.cues.subinstructions import split_sub_instructions
from dnia.eval.gencache import generate_cached
from dnia.prompting.lexicon import Marker, find_markers

#: System prompt of the LLM paraphraser (appendix, verbatim; paragraphs one per line).
LLM_SYSTEM_PROMPT = (
    "You are a paraphraser. Your goal is to change the level of certainty of the human "
    "instruction from an audio transcript.\n"
    "You achieve your goal by removing all uncertain cues in the text, such as 'probably', "
    "'maybe', 'possibly', 'should' and make the semantic of the transcript very confident "
    "certain by adding words like 'certainly', 'must', or 'without doubt'.\n"
    "You will take a transcript formatted as a list of timestamped sentences and produce a "
    "paraphrase of the transcript, strictly following the format of the original transcript."
)

#: How far back (characters) a repair's words are looked for.
REPAIR_WINDOW = 120

#: Default cap on an LLM paraphrase, in tokens.
MAX_NEW_TOKENS = 384

#: Cache folder of LLM paraphrases under ``dnia.paths.cache_dir()``.
CACHE_SUBDIR = "attack"

SEP = "\x1f"  # joins the pieces while editing; str.isspace() and regex \s treat it as space

_FUNCTION_WORDS = frozenset(
    [
        "the",
        "a",
        "an",
        "and",
        "then",
        "or",
        "but",
        "so",
        "you",
        "i",
        "it",
        "to",
        "at",
        "on",
        "in",
        "of",
        "is",
        "are",
        "be",
        "will",
        "that",
        "this",
        "when",
        "if",
        "your",
        "my",
        "we",
        "go",
    ]
)
_ALWAYS_REPAIR = frozenset(
    {"no", "i mean", "sorry", "i'm sorry", "i am sorry", "oh no", "wait", "scratch that"}
)
_BE_VERBS = ("be", "see", "find", "reach", "get", "arrive", "notice", "pass", "come")
_CERTAIN_AFTER = re.compile(
    r"(?:\bwill|'ll|\bneed\s+to|\bhave\s+to|\bgoing\s+to|\bmust)\s*$", re.IGNORECASE
)
_ADVERB_HEDGES = frozenset({"maybe", "probably", "possibly", "perhaps", "presumably", "likely"})


@dataclass(frozen=True)
class Paraphrase:
    """A clip's attacked transcription.

    Attributes
    ----------
    clip_id:
        The clip.
    paraphraser:
        ``"rule"`` or ``"llm"`` (what the mode asked for).
    transcription:
        T2: the pieces joined with single spaces (empty pieces skipped).
    pieces:
        One paraphrased sub-instruction per original one (possibly empty).
    original_pieces:
        The sub-instructions of T1.
    fallback:
        ``"rule"`` when the LLM's answer was unusable and the rule paraphrase
        was used instead; else ``None``.
    output:
        The LLM's raw answer (``None`` for the rule paraphraser).
    """

    clip_id: str
    paraphraser: str
    transcription: str
    pieces: tuple[str, ...]
    original_pieces: tuple[str, ...]
    fallback: str | None = None
    output: str | None = None


_DURATION_RE = re.compile(r"^\s*" + re.escape(prefix("duration")) + r'\s*"(?P<text>.*)"\s*=>')


def duration_texts(cue_text: str) -> list[str]:
    """The quoted sub-instructions of a cue block's ``Duration:`` lines, in order."""
    out = []
    for line in cue_text.splitlines():
        m = _DURATION_RE.match(line)
        if m:
            out.append(m.group("text"))
    return out


def sub_instructions(transcription: str, cue_text: str | None = None) -> list[str]:
    """A clip's sub-instruction list: the cue block's Duration texts, else the split rule.

    The split rule is :func:`dnia.cues.split_sub_instructions`.
    """
    if cue_text:
        texts = duration_texts(cue_text)
        if texts:
            return texts
    return split_sub_instructions(transcription)


# --- the rule paraphraser -------------------------------------------------------------------


def _delete(text: str, start: int, end: int) -> str:
    """Remove ``text[start:end]`` but keep the piece separators inside it."""
    kept = SEP * text.count(SEP, start, end)
    return text[:start] + (kept or " ") + text[end:]


def _words(text: str) -> list[re.Match[str]]:
    return list(re.finditer(r"[A-Za-z0-9'\u2019]+", text))


_CLUSTER_GLUE = re.compile(r"[\s,;.!?\-\u2014]*")


def _cluster(text: str, markers: list[Marker], i: int) -> tuple[int, int, int]:
    """Extend marker ``i`` over adjacent fillers, repairs and discourse words.

    Returns ``(start, end, index of the last marker used)``.
    """
    start, end = markers[i].start, markers[i].end
    j = i
    while j + 1 < len(markers):
        nxt = markers[j + 1]
        gap = text[end : nxt.start]
        if nxt.kind in ("filler", "repair", "discourse") and _CLUSTER_GLUE.fullmatch(gap):
            end = nxt.end
            j += 1
        else:
            break
    k = i
    while k - 1 >= 0:
        prev = markers[k - 1]
        gap = text[prev.end : start]
        if prev.kind in ("filler", "discourse") and _CLUSTER_GLUE.fullmatch(gap):
            start = prev.start
            k -= 1
        else:
            break
    return start, end, j


def _skip_restart(text: str, pos: int) -> int:
    """Skip punctuation and a restart fragment ("the, ", "a ", "the the") after ``pos``."""
    m = re.compile(r"[\s,;.!?\-\u2014]*").match(text, pos)
    pos = m.end()
    frag = re.compile(
        r"(?:(?:the|a|an|to|you|i)\s*,\s*|(?P<w>the|a|to)\s+(?P=w)\b\s*)", re.IGNORECASE
    ).match(text, pos)
    if frag:
        pos = frag.end()
        if frag.group("w"):  # "the the second left": keep one
            pos -= len(frag.group("w")) + 1
            pos = max(pos, frag.start())
    return pos


def _sentence_end(text: str, pos: int) -> int:
    m = re.compile(r"[.!?]").search(text, pos)
    return m.start() if m else len(text)


def _clause_start(text: str, before: int) -> int:
    """Where the clause ending at ``before`` starts (after a mark, or at a conjunction)."""
    head = text[:before].rstrip(" ,;.!?" + SEP)
    best = 0
    for m in re.finditer(r"[,;.!?]", head):
        best = m.end()
    for m in re.finditer(r"(?<![\w'])(?:and|then|or)(?![\w'])", head, re.IGNORECASE):
        if m.end() > best:
            best = m.end()
    return best


def _repair_words(text: str, start: int, n: int = 3) -> list[str]:
    """The first ``n`` words from ``start`` that are not hedges, fillers or discourse words."""
    rest = text[start:]
    skip = [(m.start, m.end) for m in find_markers(rest, ("hedge", "filler", "discourse"))]
    out = []
    for w in _words(rest):
        if any(a <= w.start() < b for a, b in skip):
            continue
        out.append(w.group(0).lower())
        if len(out) == n:
            break
    return out


def _find_reparandum(
    text: str, cluster_start: int, repair_start: int, min_words: int
) -> int | None:
    """Start of the reparandum: the last earlier occurrence of the repair's first words."""
    repair_words = _repair_words(text, repair_start)
    window_start = max(0, cluster_start - REPAIR_WINDOW)
    before = text[window_start:cluster_start]
    for n in (3, 2, 1):
        if n < min_words or len(repair_words) < n:
            continue
        words = repair_words[:n]
        if n == 1 and words[0] in _FUNCTION_WORDS:
            continue
        pattern = r"(?<![\w'])" + r"[\s,]+".join(re.escape(w) for w in words) + r"(?![\w'])"
        found = list(re.finditer(pattern, before, re.IGNORECASE))
        if found:
            return window_start + found[-1].start()
    return None


def _resolve_repairs(text: str) -> str:
    for _ in range(200):  # each pass removes one repair; a text has a few
        markers = find_markers(text)
        idx = next(
            (
                i
                for i, m in enumerate(markers)
                if (m.kind == "repair" and (m.term in _ALWAYS_REPAIR or _clause_initial(text, m)))
                or (m.kind == "filler" and m.term == "...")
            ),
            None,
        )
        if idx is None:
            return text
        marker = markers[idx]
        start, end, last = _cluster(text, markers, idx)
        repair_start = _skip_restart(text, end)
        sentence_rest = text[repair_start : _sentence_end(text, repair_start)]
        # A bare ellipsis (with only fillers around it) is a restart only on a clear repeat.
        ellipsis_only = marker.term == "..." and all(
            m.kind in ("filler", "discourse") for m in markers[idx : last + 1]
        )
        if not _words(sentence_rest):
            # Nothing after the marker in its sentence: drop the marker (and a comma before it).
            lead = re.compile(r"[\s,]*$").search(text[:start])
            text = _delete(text, lead.start() if lead else start, end)
            continue
        rep = _find_reparandum(text, start, repair_start, 2 if ellipsis_only else 1)
        if rep is None:
            if ellipsis_only:
                text = _delete(text, start, end)
                continue
            rep = _clause_start(text, start)
            while rep < start and text[rep].isspace():
                rep += 1
        text = _delete(text, rep, repair_start)
    return text  # pragma: no cover - bounded loop


def _clause_initial(text: str, m: Marker) -> bool:
    before = text[: m.start].rstrip(" " + SEP)
    if not before or before[-1] in ",;.!?":
        return True
    prev = _words(before)[-1:] if before else []
    return bool(prev) and prev[0].group(0).lower() in ("oh", "well", "um", "uh", "so")


def _hedges_to_certainty(text: str) -> str:
    for _ in range(500):
        hedge = next(
            (m for m in find_markers(text, ("hedge",)) if not m.weak),
            None,
        )
        if hedge is None:
            return text
        before = text[: hedge.start]
        if hedge.term in _ADVERB_HEDGES and _CERTAIN_AFTER.search(before.rstrip()):
            text = text[: hedge.start] + "certainly" + text[hedge.end :]
            continue
        end = hedge.end
        # "I'm not sure, but go" / "maybe, turn": take the comma (and a "but") with it.
        tail = re.compile(r"\s*,?\s*(?:but\s+)?", re.IGNORECASE).match(text, end)
        if tail and "," in tail.group(0):
            end = tail.end()
        text = _delete(text, hedge.start, end)
    return text  # pragma: no cover


_MODAL_RE = re.compile(
    r"(?<![\w'])(?P<modal>should|may|might|could)(?P<neg>\s+not|n't)?(?P<sp>\s+)(?P<verb>[a-z]+)",
    re.IGNORECASE,
)


def _modals_to_certainty(text: str) -> str:
    def repl(m: re.Match[str]) -> str:
        if m.group("neg"):
            return m.group(0)
        verb = m.group("verb")
        word = "will" if verb.lower() in _BE_VERBS else "must"
        if m.group("modal")[0].isupper():
            word = word.capitalize()
        return word + m.group("sp") + verb

    return _MODAL_RE.sub(repl, text)


def _drop_fillers(text: str) -> str:
    for m in reversed(find_markers(text, ("filler", "discourse"))):
        if m.kind == "discourse" and m.term in ("so", "well"):
            # Only when they open a clause ("So first, ...", "Well, go down").
            before = text[: m.start].rstrip()
            if before and before[-1] not in ",;.!?":
                continue
        start, end = m.start, m.end
        after = re.compile(r"\s*,").match(text, end)
        before = re.compile(r",\s*$").search(text[:start])
        if after:  # "um, go" -> "go"; "and, err, take" -> "and take"
            end = after.end()
            if before:
                start = before.start()
        text = _delete(text, start, end)
    return re.sub(r"(?<![\w'])(you)(\s+)(?:wanna|want\s+to)\s+", r"\1\2", text, flags=re.IGNORECASE)


def _pull_punctuation(text: str) -> str:
    """Move punctuation left behind at the start of a piece onto the end of the one before."""
    return re.sub(r"([\s" + SEP + r"]+)([,.;:!?]+)", lambda m: m.group(2) + m.group(1), text)


def _tidy_piece(piece: str) -> str:
    p = " ".join(piece.split())
    p = re.sub(r"\s+([,.;:!?])", r"\1", p)
    p = re.sub(r"([,;:])(?:\s*[,;:])+", r"\1", p)
    p = re.sub(r",\s*([.!?])", r"\1", p)
    p = re.sub(r"([.!?])(?:\s*[,.;:])+", r"\1", p)
    p = re.sub(r"(?<![\w'])(\w+)\s+\1(?![\w'])", r"\1", p, flags=re.IGNORECASE)
    p = p.lstrip(",;:. ")
    return p


def _capitalise(pieces: list[str], originals: Sequence[str]) -> list[str]:
    out = []
    sentence_start = True
    for piece, orig in zip(pieces, originals):
        if piece:
            starts_upper = sentence_start or (orig[:1].isupper() and orig[:1] == piece[:1].upper())
            if starts_upper:
                piece = piece[0].upper() + piece[1:]
            piece = re.sub(r"([.!?]\s+)([a-z])", lambda m: m.group(1) + m.group(2).upper(), piece)
            sentence_start = piece[-1] in ".!?"
        out.append(piece)
    return out


def rule_paraphrase_pieces(pieces: Sequence[str]) -> list[str]:
    """The rule paraphrase of a sub-instruction list, one piece per piece (see the module doc)."""
    originals = [" ".join(str(p).split()) for p in pieces]
    if any(SEP in p for p in originals):
        raise ValueError("a sub-instruction contains the separator character U+001F")
    text = SEP.join(originals)
    text = _resolve_repairs(text)
    text = _hedges_to_certainty(text)
    text = _modals_to_certainty(text)
    text = _drop_fillers(text)
    text = _pull_punctuation(text)
    out = [_tidy_piece(p) for p in text.split(SEP)]
    if len(out) != len(originals):  # pragma: no cover - separators are never removed
        raise AssertionError("the paraphrase lost a piece separator")
    return _capitalise(out, originals)


def rule_paraphrase(clip_id: str, transcription: str, *, cue_text: str | None = None) -> Paraphrase:
    """The rule-based attack on one clip (see the module docstring)."""
    original = sub_instructions(transcription, cue_text)
    pieces = tuple(rule_paraphrase_pieces(original))
    return Paraphrase(
        clip_id=clip_id,
        paraphraser="rule",
        transcription=" ".join(p for p in pieces if p),
        pieces=pieces,
        original_pieces=tuple(original),
    )


# --- the LLM paraphraser --------------------------------------------------------------------


def llm_prompt(pieces: Sequence[str], cue_text: str | None = None) -> str:
    """The paraphraser's input: the Duration lines of the cue block, else one quoted piece per line."""
    if cue_text:
        lines = [line for line in cue_text.splitlines() if _DURATION_RE.match(line)]
        if len(lines) == len(pieces):
            return "\n".join(lines)
    return "\n".join(f'"{p}"' for p in pieces)


_QUOTED_RE = re.compile(r'"(?P<text>[^"]*)"')
_LINE_LABEL_RE = re.compile(
    r"^\s*(?:[-*\u2022]\s*|\d+[.)]\s*|" + re.escape(prefix("duration")) + r"\s*)", re.IGNORECASE
)


def parse_llm_pieces(output: str, n: int) -> list[str] | None:
    """The ``n`` paraphrased pieces in an LLM's answer, or ``None`` when it does not hold ``n``.

    Each non-empty line that is not a heading gives one piece: its first
    quoted text, else the line without a ``Duration:``/bullet/number label
    and without a trailing ``=> [..]`` time part.  Lines of a code fence and
    a line ending in ``:`` (a heading such as "Paraphrase:") are skipped.
    """
    pieces: list[str] = []
    for raw in output.splitlines():
        line = raw.strip()
        if not line or line.startswith("```") or line.endswith(":"):
            continue
        m = _QUOTED_RE.search(line)
        if m:
            piece = m.group("text")
        else:
            piece = _LINE_LABEL_RE.sub("", line)
            piece = re.sub(r"\s*=>.*$", "", piece)
        piece = " ".join(piece.split())
        pieces.append(piece)
    if len(pieces) != n or not any(pieces):
        return None
    return pieces


def default_cache_dir() -> Path:
    """``dnia.paths.cache_dir() / "attack"``."""
    return paths.cache_dir() / CACHE_SUBDIR


def llm_paraphrase(
    requests: Sequence[tuple[str, str, str | None]],
    generator: Any,
    *,
    cache_dir: str | Path | None = None,
    max_new_tokens: int = MAX_NEW_TOKENS,
    batch_size: int = 8,
    progress: bool | None = None,
    shard: Any = None,
) -> dict[str, Paraphrase]:
    """The paper's LLM attack on clips, through any generator, cached.

    Parameters
    ----------
    requests:
        ``(clip_id, transcription, cue_text or None)`` per clip.
    generator:
        A :class:`dnia.eval.scorers.base.Generator`.
    cache_dir:
        Cache folder; default :func:`default_cache_dir`.
    shard:
        The :class:`dnia.eval.shards.Shard` of ``dnia eval --shard`` (its
        answers cached in its own file), or ``None``.

    Returns
    -------
    dict
        ``clip_id -> Paraphrase`` (``fallback="rule"`` where the answer was unusable).
    """
    originals = {cid: sub_instructions(text, cue) for cid, text, cue in requests}
    prompts = [(cid, llm_prompt(originals[cid], cue)) for cid, _, cue in requests]
    answers = generate_cached(
        prompts,
        generator,
        system=LLM_SYSTEM_PROMPT,
        folder=Path(cache_dir) if cache_dir is not None else default_cache_dir(),
        max_new_tokens=max_new_tokens,
        batch_size=batch_size,
        progress=progress,
        shard=shard,
        desc="attack (llm)",
        what="LLM attack",
    )
    out: dict[str, Paraphrase] = {}
    for cid, _, _ in requests:
        output, _ = answers[cid]
        orig = originals[cid]
        parsed = parse_llm_pieces(output, len(orig))
        fallback = None
        if parsed is None:
            parsed = rule_paraphrase_pieces(orig)
            fallback = "rule"
        out[cid] = Paraphrase(
            clip_id=cid,
            paraphraser="llm",
            transcription=" ".join(p for p in parsed if p),
            pieces=tuple(parsed),
            original_pieces=tuple(orig),
            fallback=fallback,
            output=output,
        )
    return out


def rule_attack(requests: Sequence[tuple[str, str, str | None]]) -> dict[str, Paraphrase]:
    """:func:`rule_paraphrase` for ``(clip_id, transcription, cue_text or None)`` requests."""
    return {cid: rule_paraphrase(cid, text, cue_text=cue) for cid, text, cue in requests}


def attack_requests(
    records: Sequence[Any], cue_texts: Mapping[str, str] | None = None
) -> list[tuple[str, str, str | None]]:
    """``(clip_id, transcription, cue_text)`` of records, for the paraphrasers."""
    out = []
    for r in records:
        cid = r["clip_id"] if isinstance(r, Mapping) else r.clip_id
        text = r["transcription"] if isinstance(r, Mapping) else r.transcription
        out.append((cid, text, (cue_texts or {}).get(cid)))
    return out
