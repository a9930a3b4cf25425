"""Run an evaluation: prompts for every clip and mode, scored, cached, in JSONL.

:func:`run_eval` is what ``dnia eval ROOT --model SPEC --out DIR`` does:

1. read ``ROOT/annotation.csv`` (strictly; ``--limit N`` keeps the first N
   clips of each LU/VU group, ``--limit-total N`` the first N clips:
   :mod:`dnia.eval.run.selection`), and the human label distributions rho* (:mod:`dnia.clips_table`,
   :mod:`dnia.labels`; from a votes CSV if given, else from the root's own
   ``votes/``: :mod:`dnia.annotate.evidence`);
2. for cue modes, read ``ROOT/derived/cues.parquet`` (checked fresh against
   the audio present), and for threshold modes ``ROOT/derived/frames.parquet``
   (Algorithm 1 is run again on it at the mode's thresholds by
   :func:`dnia.cues.detect_from_frames`; the ``Duration:`` lines are kept);
   the loudness line is written in the mode's wording (the paper's,
   or ``+wording=directional``) from the table's time and direction;
   text-only modes read no audio and no derived table; audio modes
   (``audio``, ``audio+cues``: a scorer that hears audio only,
   :mod:`dnia.eval.run.audio_inputs`) hash each clip's audio file, an input of
   its result;
3. per mode: the attack paraphrases (:mod:`dnia.eval.attack`), then the
   reasonings (:mod:`dnia.eval.reasoning`), then the prompts
   (:func:`dnia.prompting.prompts.build_prompts`);
4. the items not yet in the results file (:mod:`dnia.eval.results`: same
   scorer, mode, clip, prompt, label, rho*, reasoning and paraphrase) of
   every mode are scored as one workload, clip by clip: each scorer call
   gets every mode's prompts of a few whole clips (at least ``chunk_size``
   items), so a scorer that shares the tokens of its prompts (``hf:``'s
   prefix tree) computes a clip's system prompt, transcription and cue block
   once for all its modes; each chunk is appended and fsynced before the
   next; a row whose inputs changed is stale and never served.  A prompt the
   same scorer already scored (in another mode, or for this item against an
   older label or rho*) has its log-probabilities copied, not scored again
   (except for a scorer whose scores depend on the clip and mode,
   ``baseline:random``);
5. after the scoring, the run record (:mod:`dnia.eval.run.current`) says which
   rows are this run's, so the report uses the current items only (a killed
   run leaves its rows to the next run, which serves them);
6. a progress bar shows prompts per second.

:func:`grid_modes` lists the paper's whole grid for ``dnia eval grid``.

The plan of a run (its shared state, the rows already written, each mode's
items sorted into cached, copied and to score) is in
:mod:`dnia.eval.run.plan`, what it did in :mod:`dnia.eval.run.outcome`; the
cue blocks are in :mod:`dnia.prompting.cue_texts`, the results file in
:mod:`dnia.eval.results`, the run record in :mod:`dnia.eval.run.current`.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from dnia.annotate.evidence import check_rho, label_inputs
from dnia.errors import DniaError
from dnia.eval.options.table import with_generated_choices
from dnia.eval.results import (
    ResultsFile,
    read_rows,
    results_path,
    row_key,
)
from dnia.eval.run.audio_inputs import check_hears_audio, clip_audio
from dnia.eval.run.current import read_record, record_mode
from dnia.eval.run.outcome import ModeOutcome, RunOutcome
from dnia.eval.run.plan import (
    Earlier,
    Inputs,
    Run,
    Scoring,
    Todo,
    attack_paraphrases,
    by_clips,
    mode_reasonings,
    plan_mode,
)
from dnia.eval.run.readiness import check_ready
from dnia.eval.run.selection import select_clips
from dnia.eval.run.settings import EvalSettings
from dnia.eval.sampling import item_seed, parse_scoring, sample_scores
from dnia.eval.scorers import GENERATORS, load_generator, load_scorer, parse_spec
from dnia.eval.shards import Shard, parse_shard, scorer_files, select_shard
from dnia.progress import progress_bar
from dnia.prompting.cue_texts import CueTexts
from dnia.prompting.modes import (
    PAPER_METHODS,
    SENSITIVITY_THRESHOLDS,
    Mode,
    ablation_modes,
    parse_mode,
    parse_modes,
)
from dnia.prompting.prompts import build_prompts
from dnia.prompting.rotations import IDENTITY, check_permute
from dnia.root import open_root

#: Where the choices of the prompts come from: the annotation, or ``dnia options``.
CHOICES_FROM: tuple[str, ...] = ("release", "generated")


def grid_modes(*, attack: str = "rule", with_sensitivity: bool = True) -> list[Mode]:
    """The paper's grid for one model, in report order.

    The three methods (transcript, reasoning, cues), the rest of the cue
    ablation (8 subsets x without/with reasoning), the attack pair
    (``transcript`` and ``cues`` under ``attack``) and, with
    ``with_sensitivity``, ``cues`` at the four thresholds of the paper's
    sensitivity study.
    """
    out: list[Mode] = [parse_mode(m) for m in PAPER_METHODS]
    for m in ablation_modes():
        if m not in out:
            out.append(m)
    out.append(parse_mode("transcript").with_attack(attack))
    out.append(parse_mode("cues").with_attack(attack))
    if with_sensitivity:
        for loud, pitch in SENSITIVITY_THRESHOLDS:
            out.append(Mode(True, parse_mode("cues").cues, (loud, pitch)))
    return out


# --- inputs ---------------------------------------------------------------------------------


def _label_rows(
    root: Any,
    records: Sequence[Any],
    votes: str | Path | None,
    rho: str,
    keep_unheard: bool = False,
) -> tuple[dict[str, dict], tuple[str, ...]]:
    """The label row (label, answer, uncertainty, rho* and its source) of every record, and
    the notes on the votes left out or not checkable (:func:`dnia.labels.tally_votes`).

    The votes are ``votes`` (a CSV) if given, else the root's own
    (``ROOT/votes/``, :mod:`dnia.annotate.evidence`).
    """
    from dnia.clips_table import clip_rows  # deferred: pyarrow, soundfile

    evidence, dists = label_inputs(
        root.path, votes, rho, records=records, keep_unheard=keep_unheard
    )
    counts = evidence.counts() if evidence else None
    origin = evidence.origin if evidence else votes
    rows = clip_rows(records, votes=counts, votes_file=origin, distributions=dists)
    return {row["clip_id"]: row for row in rows}, (evidence.notes if evidence else ())


def _progress(total: int, desc: str, enabled: bool | None):
    return progress_bar(total=total, desc=desc, unit="prompt", enabled=enabled, leave=True)


def _score(run: Run, todo: Sequence[Todo], results: ResultsFile, earlier: Earlier) -> None:
    """Score ``todo`` (the items of every mode) clip by clip, each chunk appended (and offered
    for reuse) before the next; an item with the prompt of one scored in the same chunk
    takes its log-probabilities."""
    scoring = run.scoring
    bar = _progress(len(todo), "scoring", run.progress)
    try:
        for chunk in by_clips(run, todo):
            unique: dict[tuple[str, ...], Todo] = {}
            for t in chunk:
                unique.setdefault(t.key(scoring), t)
            firsts = list(unique.values())
            scores, fields = _scores(run, firsts)
            if len(scores) != len(firsts):
                raise DniaError(
                    f"{scoring.spec}: returned {len(scores)} scores for {len(firsts)} prompts"
                )
            scored = {id(t): lp for t, lp in zip(firsts, scores)}
            sampled = {id(t): f for t, f in zip(firsts, fields)}
            rows = []
            for t in chunk:
                src = unique[t.key(scoring)]
                copied = src is not t
                rows.append(
                    scoring.row(
                        t.item,
                        scored[id(src)],
                        t.inputs,
                        t.prompt_hash,
                        src.item.mode if copied else None,
                        sampled[id(src)],
                    )
                )
                t.outcome.reused += copied
                t.outcome.stale_reused += copied and t.stale
                t.outcome.scored += not copied
            results.append(rows)
            for row in rows:
                earlier.add(row, scoring)
            bar.update(len(rows))
    finally:
        bar.close()


def _scores(run: Run, firsts: Sequence[Todo]) -> tuple[list[list[float]], list[dict | None]]:
    """The five log-probabilities of each item (per letter shown) and its extra row fields:
    the scorer's (``--scoring logprobs``), or the smoothed answer counts of ``sample:K``
    (:func:`dnia.eval.sampling.sample_scores`, each item with its own seed)."""
    items = [t.item for t in firsts]
    if run.sampling is None:
        return run.scoring.scorer.score(items), [None] * len(items)
    seeds = [
        item_seed(run.sampling.seed, t.prompt_hash, t.inputs.get("audio_sha256")) for t in firsts
    ]
    scores, fields = sample_scores(run.scoring.scorer, items, seeds, run.sampling)
    return scores, list(fields)


@dataclass
class _Prepared:
    """One mode, ready to score: its outcome so far, its items to score and the run
    record's ``clip_id -> item hash``."""

    mode: Mode
    outcome: ModeOutcome
    todo: list[Todo]
    done: dict[str, dict[str, str]]


def _prepare_mode(run: Run, mode: Mode, results: ResultsFile, earlier: Earlier) -> _Prepared:
    """One mode's paraphrases, reasonings and prompts, its rows served or copied from
    earlier rows, and what is left to score."""
    t0 = time.perf_counter()
    outcome = ModeOutcome(mode.name)
    texts = run.cues.of(mode)
    # 1. attack paraphrases
    paraphrases = attack_paraphrases(run, mode, texts, outcome)
    # 2. reasonings
    found = mode_reasonings(run, mode, texts, paraphrases, outcome)
    reasonings = {c: x.text for c, x in found.items()} if found is not None else None
    # 3. prompts
    items = build_prompts(
        run.records,
        [mode],
        cue_texts=texts,
        reasonings=reasonings,
        attack=paraphrases,
        audio=run.audio,
        rotations=run.rotations,
    )
    outcome.items = len(items)
    # 4. what is served, copied or left to score
    todo, copies, done = plan_mode(run, mode, items, found, paraphrases, results, earlier, outcome)
    results.append(copies)
    outcome.reused = len(copies)
    outcome.seconds = time.perf_counter() - t0
    return _Prepared(mode, outcome, todo, done)


def _run_modes(
    run: Run, modes: Sequence[Mode], results: ResultsFile, earlier: Earlier
) -> list[ModeOutcome]:
    """Every mode prepared, then all their items scored as one workload, then the run record."""
    prepared = [_prepare_mode(run, mode, results, earlier) for mode in modes]
    todo = [t for p in prepared for t in p.todo]
    t0 = time.perf_counter()
    _score(run, todo, results, earlier)
    seconds = time.perf_counter() - t0
    for p in prepared:
        p.outcome.seconds += seconds * len(p.todo) / max(len(todo), 1)
        record_mode(
            run.out,
            run.info,
            scorer_key=run.scoring.key,
            spec=run.scoring.spec,
            mode=p.mode.name,
            items=p.done.get(IDENTITY, {}),
            permute=run.permute,
            rotations={r: p.done.get(r, {}) for r in run.rotations if r != IDENTITY},
        )
    return [p.outcome for p in prepared]


def _select(
    root: str | Path,
    modes: str | Sequence[str | Mode],
    out: str | Path,
    limit: int | None,
    limit_total: int | None,
    chunk_size: int,
    votes: tuple[str | Path | None, str, bool],
    cue_wording: str | None,
    choices_from: str = "release",
    shard: Shard | None = None,
) -> tuple[Any, list[Mode], list[Any], dict[str, dict], list[str]]:
    """Check the options and read the root: ``(root, modes, records kept, label rows,
    the clip ids kept before the shard)``.

    ``--limit``/``--limit-total`` select first, then ``shard`` takes its part of those
    clips.  With ``choices_from="generated"`` the records carry the choices of
    ``ROOT/derived/options.parquet`` (:func:`dnia.eval.options.table.with_generated_choices`).
    """
    if choices_from not in CHOICES_FROM:
        raise DniaError(f"choices_from {choices_from!r}: expected one of {', '.join(CHOICES_FROM)}")
    select_clips([], limit=limit, limit_total=limit_total)  # bad limits fail before any reading
    if chunk_size < 1:
        raise DniaError(f"chunk size must be positive, got {chunk_size}")
    check_rho(votes[1])
    parsed = parse_modes(modes)
    if cue_wording is not None:
        parsed = list(dict.fromkeys(m.with_wording(cue_wording) for m in parsed))
    r = open_root(root)
    records = r.records()
    if not records:
        raise DniaError(f"{r.annotation_path}: no clips to evaluate")
    labels, notes = _label_rows(r, records, *votes)  # all rows: votes may name clips past --limit
    records = select_clips(records, limit=limit, limit_total=limit_total)
    selection = [rec.clip_id for rec in records]
    records = select_shard(records, shard)
    check_ready(r.annotation_path, records, labels, need_choices=choices_from == "release")
    for note in notes:  # after the refusals: a refused run's error stays one line
        print(note, file=sys.stderr)
    if choices_from == "generated":
        records = with_generated_choices(r, records)
    read_record(out)  # a damaged run record stops the run before anything is loaded or scored
    read_record(out, shard)
    return r, parsed, records, labels, selection


def _load_models(
    model: str | Any,
    generator: str | Any | None,
    modes: Sequence[Mode],
    records: Sequence[Any],
    scorer_options: Mapping[str, Any] | None,
    generator_options: Mapping[str, Any] | None,
) -> tuple[Any, str, Any, list[Any]]:
    """``(scorer, spec, generator or None, the objects this run loaded and must close)``."""
    if isinstance(model, str):
        scorer = load_scorer(model, records=records, **dict(scorer_options or {}))
        spec = model
    else:
        scorer, spec = model, getattr(model, "spec", "") or type(model).__name__
    owned = [scorer] if isinstance(model, str) else []
    gen = None
    if any(m.needs_model_output for m in modes):
        gen = _generator(generator, spec, modes, generator_options)
        if gen is not generator:
            owned.append(gen)
    return scorer, spec, gen, owned


def _close(objects: Sequence[Any]) -> None:
    for obj in objects:
        close = getattr(obj, "close", None)
        if callable(close):
            close()


def run_eval(
    root: str | Path,
    model: str | Any,
    modes: str | Sequence[str | Mode],
    *,
    out: str | Path,
    settings: EvalSettings | None = None,
    **keywords: Any,
) -> RunOutcome:
    """Evaluate a model on a DNIA root in some modes; results in ``out/results/``.

    Parameters
    ----------
    root:
        A DNIA root (audio is needed only by the freshness check of cue modes).
    model:
        A scorer spec (``hf:smollm2``, ``openai:MODEL``, ``baseline:always-A``)
        or a :class:`dnia.eval.scorers.base.Scorer`.
    modes:
        Mode names or :class:`Mode` objects (:mod:`dnia.prompting.modes`).
    out:
        The output folder (results, and the report written by the CLI).
    settings, keywords:
        The rest (:class:`dnia.eval.run.settings.EvalSettings`: generator,
        ``limit``, ``votes``, ``rho``, ``cache_dir``, ...), as a settings
        object, as keywords, or both (the keywords win).

    Raises
    ------
    DniaError
        For a bad root, mode, spec or option, missing cue tables, or a
        scorer that gives no usable log-probabilities.
    TypeError
        For a keyword that is no field of :class:`EvalSettings`.
    """
    s = (settings or EvalSettings()).with_keywords(keywords)
    check_permute(s.permute)
    sampling = parse_scoring(s.scoring, s.sample_temperature, s.sample_seed)
    shard = parse_shard(s.shard)
    r, parsed, records, labels, selection = _select(
        root,
        modes,
        out,
        s.limit,
        s.limit_total,
        s.chunk_size,
        (s.votes, s.rho, s.keep_unheard),
        s.cue_wording,
        s.choices_from,
        shard,
    )
    check_hears_audio(model, parsed)
    inputs = Inputs(
        records, labels, CueTexts.load(r, records, parsed), clip_audio(r, records, parsed)
    )
    scorer, spec, gen, owned = _load_models(
        model, s.generator, parsed, records, s.scorer_options, s.generator_options
    )
    scoring = Scoring.of(scorer, spec)
    run = Run.start(
        out,
        r,
        inputs,
        scoring,
        gen,
        s.cache_dir,
        s.max_new_tokens,
        s.chunk_size,
        s.progress,
        s.permute,
        sampling,
        shard,
        selection,
    )
    path = results_path(out, scoring.identity, shard)
    try:
        with ResultsFile(path) as results:
            earlier = _serve_siblings(results, scoring)
            outcomes = _run_modes(run, parsed, results, earlier)
    finally:
        _close(owned)
    return RunOutcome(path, scoring.identity, outcomes, len(records))


def _serve_siblings(results: ResultsFile, scoring: Scoring) -> Earlier:
    """The earlier rows of the scorer: its file's and those of its other files (unsharded
    and every shard's, read as they are now: a line another shard is still writing is left
    out), whose items are served as this file's are (their keys joined to ``results.keys``)."""
    others = [row for p in scorer_files(results.path)[1:] for row in read_rows(p)]
    results.keys |= {row_key(row) for row in others}
    return Earlier.of([*results.rows, *others], scoring)


def _generator(
    generator: str | Any | None,
    spec: str,
    modes: Sequence[Mode],
    options: Mapping[str, Any] | None,
) -> Any:
    if generator is not None and not isinstance(generator, str):
        return generator
    gspec = generator or spec
    backend, _ = parse_spec(gspec)
    if backend not in GENERATORS:
        needing = ", ".join(m.name for m in modes if m.needs_model_output)
        raise DniaError(
            f"mode(s) {needing} need a generator for the reasoning or the LLM attack, and "
            f"{gspec} cannot write text: give --generator hf:PATH_OR_NAME or openai:MODEL"
        )
    return load_generator(gspec, **dict(options or {}))
