"""The paper's stage 1: a generator writes each clip's reasoning and five next-step options.

:func:`generate_options` is what ``dnia options ROOT --generator SPEC`` does:

1. the paper's generation prompt (:func:`dnia.eval.reasoning.generation_prompt`,
   system prompt :data:`dnia.eval.reasoning.GENERATION_SYSTEM_PROMPT`) with the clip's
   transcription and, for ``shape="cue"``, its cue block from
   ``ROOT/derived/cues.parquet``.  A clip without a transcription, or without
   a cue block for ``cue``, stops the run before anything is generated, the
   message naming the clips and the command that fills the gap;
2. the answer, decoded to the JSON schema
   :func:`dnia.eval.options.schema.options_schema` (``generate_json``:
   lm-format-enforcer for ``hf:``, the server's ``response_format`` for
   ``openai:``), greedy first;
3. the mechanical checks of :mod:`dnia.eval.options.checks` (five non-empty
   distinct options, E the release's fallback); a set that fails is
   generated again at ``retry_temperature`` with seed 1, 2, ... up to
   ``retries`` times, and a clip still failing is reported as failed with
   each attempt's reason: it gets no row, nothing is filled in for it;
4. every answer is cached per clip, generator identity (with its JSON
   decoder) and request hash (prompt, schema, token cap, temperature, seed;
   :class:`dnia.eval.gencache.GenerationCache`, folder
   ``dnia.paths.cache_dir() / "options"``), so a rerun generates nothing
   and ends as the first run did;
5. ``ROOT/derived/options.parquet`` (schema ``options``) is rewritten
   atomically with provenance under the root's lock: the clips of this run
   as they came out (a failed clip's earlier row is removed), the rows of
   clips not in this run kept;
6. on a root ``dnia ingest --recordings`` created, the options go into the
   annotation's ``choices`` (:func:`dnia.ingest.recordings.fill_annotation`)
   where it has none yet or still holds the options an earlier run wrote
   (options edited by hand are kept).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from dnia import paths
from dnia.annotate.set_aside import set_aside_votes
from dnia.errors import DniaError, few
from dnia.eval.options.attempts import generate_attempts
from dnia.eval.options.checks import (
    AnswerRejected,
    ExtraCheck,
    OptionSet,
    check_answer,
)
from dnia.eval.options.outcome import Attempt, ClipOptions, OptionsOutcome
from dnia.eval.options.schema import options_schema, schema_sha256, token_budget
from dnia.eval.options.table import read_options, with_generated_choices, write_options
from dnia.eval.reasoning import GENERATION_SYSTEM_PROMPT, generation_prompt
from dnia.eval.scorers import load_generator
from dnia.ingest.recordings import fill_annotation, owns_annotation
from dnia.lock import root_lock
from dnia.prompting.cue_texts import load_cue_texts
from dnia.prompting.modes import parse_mode
from dnia.root import Root, open_root
from dnia.voted_clips import check_regenerated, check_voted_clips

#: The two generation prompts of the paper (:data:`dnia.eval.reasoning.GENERATION_SHAPES`).
SHAPE_NAMES: tuple[str, ...] = ("cue", "no-cue")

#: Generations after the first for a set that fails the checks.
DEFAULT_RETRIES = 3

#: Temperature of the retries (the first attempt is greedy).
RETRY_TEMPERATURE = 0.8

#: Where answers are cached under ``dnia.paths.cache_dir()``.
CACHE_SUBDIR = "options"


def default_cache_dir() -> Path:
    """``dnia.paths.cache_dir() / "options"``."""
    return paths.cache_dir() / CACHE_SUBDIR


def clip_requests(root: Root, records: Sequence[Any], shape: str) -> list[tuple[str, str]]:
    """``(clip_id, user prompt)`` of every record for a prompt shape.

    Raises
    ------
    DniaError
        For an unknown shape; naming the clips without a transcription
        (``dnia transcribe ROOT --fill``), and for ``cue`` a missing, stale or
        incomplete cues table (``dnia precompute-cues ROOT``, or ``--shape no-cue``).
    """
    if shape not in SHAPE_NAMES:
        raise DniaError(f"shape {shape!r}: expected one of {', '.join(SHAPE_NAMES)}")
    untranscribed = [r.clip_id for r in records if not r.transcription.strip()]
    if untranscribed:
        raise DniaError(
            f"{root.annotation_path}: no transcription yet for {few(untranscribed)}; the "
            f"generation prompt needs one: run 'dnia transcribe {root.path} --fill' first"
        )
    blocks: Mapping[str, str] = {}
    if shape == "cue":
        blocks = _cue_blocks(root, records)
    return [
        (r.clip_id, generation_prompt(r.transcription, cue_block=blocks.get(r.clip_id)))
        for r in records
    ]


def _cue_blocks(root: Root, records: Sequence[Any]) -> dict[str, str]:
    from dnia.store import read_table  # deferred: pyarrow

    path = root.derived("cues")
    hint = f"run 'dnia precompute-cues {root.path}' or use --shape no-cue"
    if not path.is_file():
        raise DniaError(f"{path} not found: --shape cue needs each clip's cue block; {hint}")
    table, _ = read_table(path, "cues")
    have = set(table.column("clip_id").to_pylist())
    missing = [r.clip_id for r in records if r.clip_id not in have]
    if missing:
        raise DniaError(f"{path} has no cue block for {few(missing)}; {hint}")
    return load_cue_texts(root, records, [parse_mode("cues")])


def _checked(
    retries: int,
    retry_temperature: float,
    batch_size: int,
    schema: Mapping[str, Any] | None,
    max_new_tokens: int | None,
) -> tuple[dict[str, Any], int]:
    """The options of :func:`generate_options` and :func:`generate_one` checked: ``(schema,
    token cap)``."""
    if not isinstance(retries, int) or isinstance(retries, bool) or retries < 0:
        raise DniaError(f"retries must be 0 or more, got {retries!r}")
    if not retry_temperature > 0:
        raise DniaError(f"the retries' temperature must be positive, got {retry_temperature!r}")
    if batch_size < 1:
        raise DniaError(f"batch size must be positive, got {batch_size}")
    schema = dict(schema) if schema is not None else options_schema()
    cap = max_new_tokens if max_new_tokens is not None else token_budget(schema)
    if cap < 1:
        raise DniaError(f"max_new_tokens must be positive, got {cap}")
    return schema, cap


def generate_options(
    root: str | Path,
    generator: str | Any,
    *,
    shape: str = "cue",
    retries: int = DEFAULT_RETRIES,
    retry_temperature: float = RETRY_TEMPERATURE,
    max_new_tokens: int | None = None,
    schema: Mapping[str, Any] | None = None,
    extra_checks: Sequence[ExtraCheck] = (),
    force: bool = False,
    cache_dir: str | Path | None = None,
    generator_options: Mapping[str, Any] | None = None,
    batch_size: int = 4,
    progress: bool | None = None,
    discard_votes: bool = False,
) -> OptionsOutcome:
    """Stage 1 for every clip of a root; ``ROOT/derived/options.parquet`` (module docstring).

    Parameters
    ----------
    root:
        A DNIA root whose clips have transcriptions (and, for ``cue``, cues).
    generator:
        A generator spec (``hf:smollm2``, ``openai:MODEL``) or a
        :class:`dnia.eval.scorers.base.Generator` with ``generate_json``.
    shape:
        ``"cue"`` (the prompt with the clip's cue block) or ``"no-cue"``.
    retries:
        Sampled attempts after the greedy one for a set that fails the checks.
    retry_temperature:
        The retries' temperature (their seeds are 1, 2, ...).
    max_new_tokens:
        Cap on each answer, in tokens; default
        :func:`dnia.eval.options.schema.token_budget` of the schema.
    schema:
        The answer's JSON schema; default :func:`options_schema`.
    extra_checks:
        Stricter checks of a parsed set (:mod:`dnia.eval.options.checks`).
    force:
        Generate again even where the cache has an answer (the new answers
        are cached).
    cache_dir:
        The cache folder; default :func:`default_cache_dir`.
    generator_options:
        Options for :func:`dnia.eval.scorers.load_generator` (a spec only).
    batch_size:
        Prompts per ``generate_json`` call; each batch is cached before the next.
    progress:
        Progress bars (default: when stderr is a terminal).
    discard_votes:
        Where listeners voted on a clip whose choices would change in the
        annotation: set those votes aside and write (else refused, naming
        the clips: :mod:`dnia.voted_clips`).

    Raises
    ------
    DniaError
        For a bad root, shape, option or generator, clips without a
        transcription or cue block, or a root another command holds.
    """
    schema, cap = _checked(retries, retry_temperature, batch_size, schema, max_new_tokens)
    r = open_root(root)
    with root_lock(r.path, "options"):
        records = r.records()
        requests = clip_requests(r, records, shape)
        owned = owns_annotation(r.path)
        earlier = read_options(r.derived("options"))
        if force and owned:
            # --force generates anew: refuse before any model loads where voted clips'
            # choices would be re-written with texts no one knows yet.
            check_regenerated(
                r.path, _refillable(records, earlier), "choices", discard_votes=discard_votes
            )
        gen = _loaded(generator, generator_options)
        spec = getattr(gen, "spec", "") or type(gen).__name__
        settings = (schema, cap, tuple(extra_checks), force, batch_size, progress)
        folder = Path(cache_dir) if cache_dir is not None else default_cache_dir()
        try:
            identity, clips, stage = generate_attempts(
                gen, records, requests, settings, folder, retries, retry_temperature
            )
        finally:
            if gen is not generator:
                getattr(gen, "close", lambda: None)()
        outcome = OptionsOutcome(
            r.derived("options"), spec, shape, clips, stage.generated, stage.cached
        )
        params = {
            "max_new_tokens": cap,
            "retries": retries,
            "retry_temperature": retry_temperature,
            "schema": schema,
            "schema_sha256": schema_sha256(schema),
        }
        _write(r, records, outcome, (identity, params), earlier if owned else None, discard_votes)
    return outcome


def _loaded(generator: str | Any, options: Mapping[str, Any] | None) -> Any:
    """The generator a spec names (loaded with ``options``), or the object given."""
    return (
        load_generator(generator, **dict(options or {}))
        if isinstance(generator, str)
        else generator
    )


def _write(
    r: Root,
    records: Sequence[Any],
    outcome: OptionsOutcome,
    provenance: tuple[Mapping[str, Any], Mapping[str, Any]],
    earlier: Mapping[str, Mapping[str, Any]] | None,
    discard_votes: bool,
) -> None:
    """``derived/options.parquet``, then the choices into the annotation dnia owns
    (``earlier``: the table before, None for a release's annotation); a change of voted
    clips is refused before either is written, unless ``discard_votes``."""
    values = _fill_values(records, outcome, earlier) if earlier is not None else {}
    if values and not discard_votes:
        check_voted_clips(r.path, records, values, discard_votes=None)  # before any write
    write_options(r, records, outcome, *provenance)
    if values:
        fill_annotation(r.path, values, discard_votes=set_aside_votes if discard_votes else None)
    outcome.filled = sorted(values)


def _refillable(records: Sequence[Any], earlier: Mapping[str, Mapping[str, Any]]) -> list[str]:
    """The clips whose annotation choices a run would replace: none yet, or an earlier run's."""
    out = []
    for rec in records:
        mine = tuple(rec.choices)
        if not mine or mine == tuple(earlier.get(rec.clip_id, {}).get("choices") or ()):
            out.append(rec.clip_id)
    return out


def _fill_values(
    records: Sequence[Any],
    outcome: OptionsOutcome,
    before: Mapping[str, Mapping[str, Any]],
) -> dict[str, dict[str, object]]:
    """What goes into the annotation dnia owns: the options where it has none or still an
    earlier run's (``before``: the table's rows before this run); hand-edited ones are kept."""
    current = {rec.clip_id: tuple(rec.choices) for rec in records}
    values: dict[str, dict[str, object]] = {}
    for c in outcome.clips:
        if c.options is None:
            continue
        mine = current.get(c.clip_id, ())
        earlier = tuple(before.get(c.clip_id, {}).get("choices") or ())
        if mine == c.options.choices:
            continue
        if not mine or mine == earlier:
            values[c.clip_id] = {"choices": c.options.choices}
        else:
            outcome.kept_in_annotation.append(c.clip_id)
    return values


def generate_one(
    generator: Any,
    transcription: str,
    cue_block: str | None = None,
    *,
    retries: int = DEFAULT_RETRIES,
    retry_temperature: float = RETRY_TEMPERATURE,
    schema: Mapping[str, Any] | None = None,
    max_new_tokens: int | None = None,
) -> OptionSet:
    """Stage 1 for one transcription, uncached (what ``dnia decide --generator`` runs).

    The paper's generation prompt (with ``cue_block``, the "cue" shape;
    without, "no-cue"), decoded to the schema, greedy first, then up to
    ``retries`` sampled attempts (seeds 1, 2, ...) while the answer fails the
    checks of :func:`check_answer`.

    Raises
    ------
    DniaError
        For bad retries, temperature or token cap; when every attempt
        failed, with the last attempt's reason.
    """
    schema, cap = _checked(retries, retry_temperature, 1, schema, max_new_tokens)
    prompt = generation_prompt(transcription, cue_block=cue_block)
    reason = ""
    for round_ in range(retries + 1):
        t, seed = (0.0, 0) if round_ == 0 else (retry_temperature, round_)
        [answer] = generator.generate_json(
            [prompt],
            system=GENERATION_SYSTEM_PROMPT,
            schema=schema,
            max_new_tokens=cap,
            temperature=t,
            seed=seed,
        )
        try:
            return check_answer(str(answer))
        except AnswerRejected as exc:
            reason = str(exc)
    spec = getattr(generator, "spec", "") or type(generator).__name__
    raise DniaError(
        f"{spec}: the generated options failed the checks {retries + 1} times (greedy, then "
        f"sampled at temperature {retry_temperature}); the last: {reason}"
    )


__all__ = [
    "DEFAULT_RETRIES",
    "RETRY_TEMPERATURE",
    "SHAPE_NAMES",
    "Attempt",
    "ClipOptions",
    "OptionsOutcome",
    "check_answer",
    "clip_requests",
    "generate_one",
    "generate_options",
    "read_options",
    "with_generated_choices",
    "write_options",
]
