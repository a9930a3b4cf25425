"""``dnia precompute-cues``: align and compute the cues of every clip of a root.

Writes ``ROOT/derived/{words,segments,frames,cues}.parquet``
(:data:`dnia.schema.SCHEMAS`) with :func:`dnia.store.write_table`.

Incremental
    The two expensive steps of a clip are cached in the tables themselves:
    its word alignment (``words``) and its per-second series (``frames``).
    A clip's words are reused when its audio sha256, its transcription and
    the aligner request (backend, model, alignment model, compute type; the
    device is not part of it) are those recorded in ``words``' provenance; its
    frames when its audio sha256 and the feature settings are those recorded
    in ``frames``'.  ``segments`` and ``cues`` are recomputed from those every
    run (milliseconds), so new thresholds need no audio and no aligner.
    ``force`` recomputes everything.
Resumable
    Tables are written atomically every :data:`dnia.stages.CHECKPOINT_S` seconds and at
    the end (also when interrupted): a killed run leaves every table complete
    and consistent with its provenance, and the next run computes only what
    is missing.
Failures
    A clip that fails (unreadable or empty audio, an aligner error) is
    reported with its reason and left out of the tables; the others go on.
Warnings
    A clip whose audio is truncated (its header declares more samples than
    the file holds) or all-silent (peak below
    :data:`dnia.audio.facts.SILENT_BELOW_DBFS`) gets its cues, and a note
    naming the clip and its file says what is wrong, on every run (the
    frames' provenance keeps them for clips that are not read again).  A clip
    none of whose words the aligner could time (pocketsphinx on audio it
    cannot align, faster-whisper words of near-zero probability) gets a
    warning naming it on every run, and its ``cue_text`` no ``Duration:``
    lines (its ``segments`` rows say ``timing`` ``spread``) unless
    ``allow_estimated_durations``.  A clip whose
    audio is absent is reported and skipped (rows computed earlier for it
    with the same parameters are kept: nothing says they are stale).
Audio
    Multi-channel audio is averaged to mono, and the report says so.

The module holds the run's plan (what to reuse, what a worker computes) and
its collector; what an earlier run left is read by :mod:`dnia.cues.previous`,
the work on one clip is :mod:`dnia.cues.worker`, the writing
:mod:`dnia.cues.writer`, the outcomes :mod:`dnia.cues.report`, and the
skeleton of the run (workers, checkpoints, a dead worker) :mod:`dnia.stages`.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from concurrent.futures import Executor
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from dnia.align.registry import ALIGNER_TABLE, DEFAULT_ALIGNER, forget_aligners
from dnia.cues.clip import CueSettings
from dnia.cues.previous import Previous, nothing_to_compute, previous_run
from dnia.cues.report import ClipOutcome, ClipStatus, Outcomes, PrecomputeReport
from dnia.cues.segments import has_aligned_word
from dnia.cues.worker import ClipTask, aligner_for, run_clip
from dnia.cues.writer import TABLES, ClipInputs, assemble, text_sha256, write_tables
from dnia.errors import NothingToDoError
from dnia.fsutil import clean_temporaries, sha256_file
from dnia.parallel import resolve_jobs
from dnia.root import Root, open_root
from dnia.sources import ClipRecord
from dnia.stages import CHECKPOINT_S, one_line, run_stage

__all__ = [
    "TABLES",
    "ClipOutcome",
    "ClipStatus",
    "PrecomputeReport",
    "align_request",
    "aligner_prov_fields",
    "precompute",
    "text_sha256",
    "unaligned_note",
]

#: Aligner options that do not change an alignment's result (not part of the cache key).
_NON_KEY_OPTIONS = frozenset({"device", "threads"})


def _backend_rules(aligner: str) -> dict[str, Any]:
    """A backend's rules that change its words without being an option (part of the key).

    Its class's :attr:`~dnia.align.base.Aligner.cache_rules` (faster-whisper's
    :data:`~dnia.align.faster_whisper_backend.MIN_WORD_SCORE`), so words
    computed before a rule existed are aligned again; none when the name is
    unknown or its module cannot be imported (making the aligner says why).
    """
    entry = ALIGNER_TABLE.get(aligner)
    if entry is None:
        return {}
    try:
        return dict(entry.load().cache_rules)
    except ImportError:
        return {}


def align_request(aligner: str, options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The cache key of a words table: the aligner's name, rules and result-changing options."""
    opts = {k: v for k, v in sorted((options or {}).items()) if v is not None}
    return {
        "aligner": aligner,
        **_backend_rules(aligner),
        **{k: v for k, v in opts.items() if k not in _NON_KEY_OPTIONS},
    }


# --------------------------------------------------------------------------- plan


@dataclass
class _Plan:
    """What to reuse and what to compute, clip by clip."""

    #: Clips complete from the previous run (up to date, or kept without audio).
    ready: dict[str, ClipInputs] = field(default_factory=dict)
    #: What is reused of the clips with a task (their words or their frames).
    partial: dict[str, ClipInputs] = field(default_factory=dict)
    tasks: list[ClipTask] = field(default_factory=list)

    @property
    def empty(self) -> bool:
        """Nothing to compute and nothing to keep."""
        return not self.tasks and not self.ready and not self.partial


def _plan(
    root: Root,
    records: Sequence[ClipRecord],
    prev: Previous,
    template: ClipTask,
    outcomes: Outcomes,
) -> _Plan:
    """Decide, clip by clip, what is reused and what a worker computes.

    ``template`` is a task with the aligner and settings of the run, the
    other fields of which each clip's task fills.
    """
    plan = _Plan()
    for rec in records:
        cid = rec.clip_id
        path = root.audio_path(rec)
        if not rec.transcription:  # new recordings not transcribed yet
            outcomes.report(
                cid, "failed", f"no transcription yet; run 'dnia transcribe {root.path} --fill'"
            )
            continue
        if not path.is_file():
            if (
                prev.has_words(rec)
                and prev.has_frames(cid)
                and prev.words.shas.get(cid) == prev.frames.shas.get(cid)
            ):
                plan.ready[cid] = prev.inputs(rec, prev.words.shas.get(cid))
                outcomes.report(cid, "kept", f"no audio at {path}; rows computed earlier kept")
            else:
                outcomes.report(cid, "no-audio", f"no audio at {path}")
            continue
        try:
            sha = sha256_file(path)
        except OSError as exc:
            outcomes.report(cid, "failed", f"{path}: cannot read ({exc.strerror or exc})")
            continue
        reuse_w = prev.has_words(rec) and prev.words.shas.get(cid) == sha
        reuse_f = prev.has_frames(cid) and prev.frames.shas.get(cid) == sha
        if reuse_w and reuse_f:
            plan.ready[cid] = prev.inputs(rec, sha, warnings=True)
            outcomes.report(cid, "up-to-date")
            continue
        plan.tasks.append(
            replace(
                template,
                clip_id=cid,
                path=str(path),
                text=rec.transcription,
                align=not reuse_w,
                measure=not reuse_f,
            )
        )
        if reuse_w or reuse_f:
            plan.partial[cid] = prev.inputs(rec, sha, words=reuse_w, frames=reuse_f)
    return plan


def _run_options(options: Mapping[str, Any], n_jobs: int) -> dict[str, Any]:
    """The aligner options of the workers: the cores shared between them."""
    if n_jobs > 1 and "threads" not in options:
        # Share the cores between the workers rather than oversubscribe them.
        return {**options, "threads": max(1, resolve_jobs(0) // n_jobs)}
    return dict(options)


# --------------------------------------------------------------------------- run


@dataclass
class _Collector:
    """The clips ready so far (the stage's rows) and the writing of their tables."""

    root: Root
    order: list[str]
    by_id: dict[str, ClipRecord]
    settings: CueSettings
    request: dict[str, Any]
    features_key: dict[str, Any]
    #: The aligner's own provenance: from this run's first aligned clip, else the old table's.
    aligner_prov: dict[str, Any]
    plan: _Plan
    outcomes: Outcomes
    written: list[Path] = field(default_factory=list)

    def checkpoint(self) -> None:
        """Write the tables of the clips ready so far."""
        ready = self.plan.ready
        self.written[:] = write_tables(
            self.root,
            [c for c in self.order if c in ready],
            ready,
            self.settings,
            self.request,
            self.features_key,
            self.aligner_prov,
        )

    def add(self, res: dict[str, Any]) -> None:
        """Take one worker's result (:func:`dnia.cues.worker.run_clip`)."""
        cid = res["clip_id"]
        base = self.plan.partial.pop(cid, None)
        if "error" in res:
            self.outcomes.report(cid, "failed", res["error"])
            return
        d = ClipInputs(
            self.by_id[cid],
            res["sha256"],
            res["duration_s"],
            res["sample_rate"],
            res.get("words", base.words if base else []),
            res.get("frames", base.frames if base else []),
            list(res.get("warnings") or []),
        )
        if base is not None and base.sha256 != d.sha256:
            # The audio changed while we worked: what was reused is stale.
            self.outcomes.report(cid, "failed", "the audio changed during the run; run again")
            return
        if "aligner" in res:
            self.aligner_prov = aligner_prov_fields(res["aligner"])
        try:
            assemble(d, self.settings)
        except Exception as exc:
            self.outcomes.report(cid, "failed", one_line(exc))
            return
        self.plan.ready[cid] = d
        self.outcomes.report(cid, "computed", _computed_detail(res))


def _computed_detail(res: Mapping[str, Any]) -> str:
    """What was done to a computed clip ("aligned and measured; notes")."""
    what = [w for w, key in (("aligned", "words"), ("measured", "frames")) if key in res]
    detail = " and ".join(what)
    if res.get("notes"):
        detail += "; " + "; ".join(res["notes"])
    return detail


def _warnings(root: Root, collector: _Collector, aligner: str, notes: list[str]) -> list[str]:
    """Add each written clip's audio warnings and no-aligned-word warning to ``notes``.

    Returns the clips none of whose words the aligner timed.
    """
    unaligned: list[str] = []
    settings = collector.settings
    for cid in collector.order:
        d = collector.plan.ready.get(cid)
        if d is None:
            continue
        if collector.outcomes[cid].status != "kept":
            notes.extend(f"{cid}: warning: {root.audio_path(d.record)}: {w}" for w in d.warnings)
        if d.words and not has_aligned_word(d.words):
            unaligned.append(cid)
            notes.append(f"{cid}: warning: {unaligned_note(aligner, len(d.words), settings)}")
    return unaligned


def precompute(
    root: str | Path | Root,
    *,
    aligner: str = DEFAULT_ALIGNER,
    aligner_options: Mapping[str, Any] | None = None,
    settings: CueSettings | None = None,
    jobs: int | None = 1,
    executor: Executor | None = None,
    force: bool = False,
    show_progress: bool | None = None,
    checkpoint_s: float = CHECKPOINT_S,
    on_outcome: Callable[[ClipOutcome], None] | None = None,
) -> PrecomputeReport:
    """Compute the four cue tables of ``root`` (see the module docstring).

    Parameters
    ----------
    root:
        A DNIA root (its ``annotation.csv`` and ``audio/``).
    aligner, aligner_options:
        The backend name for :func:`dnia.align.get_aligner` and its options
        (``model``, ``align_model``, ``device``, ``compute_type``; ``None``
        values are left out).
    settings:
        Thresholds and feature settings (the paper's defaults).
    jobs:
        Worker processes (0: one per core); each loads the aligner once.
    executor:
        A :class:`concurrent.futures.Executor` to run the clips on instead
        (``jobs`` then only shares the cores out between the aligners' threads).
    force:
        Recompute every clip.
    show_progress:
        Progress bar (default: when stderr is a terminal).
    checkpoint_s:
        Seconds between intermediate writes.
    on_outcome:
        Called with each clip's outcome as it is known.

    Raises
    ------
    RootError, AnnotationError
        The root or its annotation cannot be read.
    NothingToDoError
        No clip has audio and none has rows computed earlier to keep, or
        no clip has a transcription yet (new recordings) (exit 1); no table
        is written.
    """
    settings = settings or CueSettings()
    root = root if isinstance(root, Root) else open_root(root)
    records = root.records()
    options = {k: v for k, v in (aligner_options or {}).items() if v is not None}
    n_jobs = resolve_jobs(jobs)
    run_options = tuple(sorted(_run_options(options, n_jobs).items()))
    request = align_request(aligner, options)
    features_key = settings.features.as_dict()
    notes: list[str] = []
    clean_temporaries(root.derived_dir)
    prev = previous_run(root, records, request, features_key, force, notes)
    outcomes = Outcomes(on_outcome)
    template = ClipTask("", "", "", False, False, aligner, run_options, settings)
    plan = _plan(root, records, prev, template, outcomes)
    _check_something_to_do(root, records, plan, outcomes)
    _probe_aligner(plan.tasks, aligner, run_options, n_jobs, options.get("device"))
    collector = _Collector(
        root,
        [r.clip_id for r in records],
        {r.clip_id: r for r in records},
        settings,
        request,
        features_key,
        aligner_prov_fields(prev.words.provenance) if prev.words_ok else {},
        plan,
        outcomes,
    )
    run_stage(
        run_clip,
        plan.tasks,
        rows=collector.add,
        write=collector.checkpoint,
        desc="precompute-cues",
        jobs=n_jobs,
        executor=executor,
        checkpoint_s=checkpoint_s,
        show_progress=show_progress,
    )
    unaligned = _warnings(root, collector, aligner, notes)
    return PrecomputeReport(
        root.path,
        [outcomes[c] for c in collector.order if c in outcomes],
        notes,
        collector.written,
        unaligned,
    )


def _check_something_to_do(
    root: Root, records: Sequence[ClipRecord], plan: _Plan, outcomes: Outcomes
) -> None:
    """Refuse a run that would write empty tables (before any table is written).

    Raises
    ------
    NothingToDoError
        Every clip is without audio and has no rows to keep, or no clip has a
        transcription yet (new recordings).
    """
    if plan.empty and all(o.status == "no-audio" for o in outcomes.values()):
        raise nothing_to_compute(root, records)
    if plan.empty and not any(r.transcription for r in records):
        # New recordings none of which is transcribed yet: empty tables would say nothing.
        raise NothingToDoError(
            f"{root.annotation_path}: nothing to compute: no clip has a transcription yet; "
            f"no table was written; run 'dnia transcribe {root.path} --fill' first"
        )


def _probe_aligner(
    tasks: Sequence[ClipTask],
    aligner: str,
    run_options: tuple[tuple[str, Any], ...],
    n_jobs: int,
    device: str | None,
) -> None:
    """Make the aligner here first, when a clip is to be aligned.

    A bad option or a missing model is then one clear error, not one failure
    per clip.  One process reuses it; workers make their own (not probed with
    CUDA and several workers: a CUDA context does not survive the fork that
    starts them).
    """
    if any(t.align for t in tasks) and not (n_jobs > 1 and device == "cuda"):
        aligner_for(aligner, run_options)
        if n_jobs > 1:
            forget_aligners()


def unaligned_note(aligner: str, n_words: int, settings: CueSettings) -> str:
    """What the warning of a clip with no aligned word says (after ``CLIP: warning:``)."""
    what = (
        "its Duration lines are estimates, spread by word count (--allow-estimated-durations)"
        if settings.allow_estimated_durations
        else "its cue block has no Duration lines (--allow-estimated-durations gives "
        "estimates spread by word count)"
    )
    return (
        f"the {aligner} aligner timed none of its {n_words} words; {what}; "
        "segments.timing is 'spread'"
    )


_OWN_FIELDS = frozenset(
    {"table", "toolkit_version", "audio_sha256", "cue_stage", "durations_s", "text_sha256"}
)


def aligner_prov_fields(provenance: Mapping[str, Any]) -> dict[str, Any]:
    """The aligner's own fields of a provenance (backend, model, version, parameters)."""
    return {k: v for k, v in provenance.items() if k not in _OWN_FIELDS}
