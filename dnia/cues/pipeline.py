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
    Tables are written atomically every :data:`CHECKPOINT_S` seconds and at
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
"""

from __future__ import annotations

import hashlib
import io
import math
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from dnia.audio.facts import SILENT_BELOW_DBFS, soundfile_reason, wav_damage
from dnia.cues.clip import CueSettings, clip_cues, series_from_rows, series_rows
from dnia.cues.features import PITCH_TRACKER, measure
from dnia.cues.segments import has_aligned_word
from dnia.errors import DependencyError, DniaError, NothingToDoError
from dnia.fsutil import clean_temporaries, sha256_file
from dnia.parallel import WorkerDied, map_ordered, resolve_jobs
from dnia.root import Root, open_root
from dnia.schema import table_from_rows
from dnia.sources import ClipRecord
from dnia.store import make_provenance, read_table, table_bytes, with_provenance, write_table

#: The tables this stage writes, in the order they are written.
TABLES: tuple[str, ...] = ("words", "frames", "segments", "cues")

#: Seconds between checkpoints of a long run.
CHECKPOINT_S = 20.0

#: Aligner options that do not change an alignment's result (not part of the cache key).
_NON_KEY_OPTIONS = frozenset({"device", "threads"})


def _backend_rules(aligner: str) -> dict[str, Any]:
    """A backend's rules that change its words without being an option (part of the key).

    So words computed before a rule existed are aligned again: faster-whisper's
    :data:`~dnia.align.faster_whisper_backend.MIN_WORD_SCORE`.
    """
    if aligner == "faster-whisper":
        from dnia.align.faster_whisper_backend import MIN_WORD_SCORE

        return {"min_word_score": MIN_WORD_SCORE}
    return {}


def align_request(aligner: str, options: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """The cache key of a words table: the aligner's name, rules and result-changing options."""
    opts = {k: v for k, v in sorted((options or {}).items()) if v is not None}
    return {
        "aligner": aligner,
        **_backend_rules(aligner),
        **{k: v for k, v in opts.items() if k not in _NON_KEY_OPTIONS},
    }


def text_sha256(text: str) -> str:
    """The checksum of a transcription (a changed text is re-aligned)."""
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# --------------------------------------------------------------------------- worker


@dataclass(frozen=True)
class _Task:
    clip_id: str
    path: str
    text: str
    align: bool
    measure: bool
    aligner: str
    aligner_options: tuple[tuple[str, Any], ...]
    settings: CueSettings


_ALIGNERS: dict[tuple, Any] = {}


def _aligner(name: str, options: tuple[tuple[str, Any], ...]) -> Any:
    """One aligner per process and request (the model loads once per worker)."""
    key = (name, options)
    if key not in _ALIGNERS:
        from dnia.align import get_aligner

        _ALIGNERS.clear()
        try:
            _ALIGNERS[key] = get_aligner(name, **dict(options))
        except ImportError as exc:  # a backend module or its package is not installed
            raise DependencyError(
                f"the {name} aligner is not available here ({exc}); "
                "pip install dnia[asr], or choose another --aligner"
            ) from None
    return _ALIGNERS[key]


def _one_line(exc: BaseException) -> str:
    msg = " ".join(str(exc).split())
    if isinstance(exc, DniaError):
        return msg
    return f"{type(exc).__name__}: {msg}" if msg else type(exc).__name__


@dataclass
class MonoAudio:
    """A clip as precompute-cues reads it (see :func:`load_mono`)."""

    samples: Any  # float32 ndarray, shape (frames,), full scale [-1, 1)
    sample_rate: int  # Hz
    sha256: str  # of the file's bytes
    notes: list[str]  # what was done to the audio (a downmix)
    warnings: list[str]  # what is wrong with it (truncated, all-silent), without the path


def load_mono(path: str | Path) -> MonoAudio:
    """Read a clip: float32 mono samples, rate, checksum, notes and warnings.

    Multi-channel audio is averaged to mono and a note says so.  A truncated
    file (a WAV data chunk, or a header's frame count, promising more than
    the file holds) and an all-silent one (peak below
    :data:`~dnia.audio.facts.SILENT_BELOW_DBFS` dBFS) are read and get a
    warning.

    Raises
    ------
    DniaError
        Naming the file: it cannot be read, is empty (0 bytes), cannot be
        decoded or holds no samples.
    """
    import soundfile as sf

    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise DniaError(f"{path}: cannot read ({exc.strerror or exc})") from None
    if not data:
        raise DniaError(f"{path} is empty (0 bytes); expected audio")
    sha = hashlib.sha256(data).hexdigest()
    try:
        with sf.SoundFile(io.BytesIO(data)) as f:
            declared = f.frames
            x = f.read(dtype="float32", always_2d=True)
            sr = f.samplerate
    except (sf.LibsndfileError, RuntimeError, ValueError) as exc:
        raise DniaError(f"{path}: cannot decode audio ({soundfile_reason(exc)})") from None
    notes: list[str] = []
    if x.shape[1] > 1:
        notes.append(f"{x.shape[1]} channels averaged to mono")
        mono = x.mean(axis=1, dtype="float64").astype("float32")
    else:
        mono = x[:, 0].copy()
    if mono.size == 0:
        raise DniaError(f"{path}: the audio has no samples")
    warnings: list[str] = []
    present = f"the cues cover the {x.shape[0] / sr:.2f} s present"
    damage = wav_damage(data)
    if damage:
        warnings.append(f"{damage}; {present}")
    elif x.shape[0] < declared:
        warnings.append(
            f"truncated: the header declares {declared} frames but {x.shape[0]} decode; {present}"
        )
    peak = float(abs(x).max())
    if peak == 0.0 or 20.0 * math.log10(peak) < SILENT_BELOW_DBFS:
        level = "all zero" if peak == 0.0 else f"peak {20.0 * math.log10(peak):.1f} dBFS"
        warnings.append(f"all-silent ({level}); its cues describe no speech")
    return MonoAudio(mono, int(sr), sha, notes, warnings)


def read_mono(path: str | Path) -> tuple[Any, int, str, list[str]]:
    """Read a clip: float32 mono samples, rate, sha256 of the file, notes.

    See :func:`load_mono` (which also returns the warnings).
    """
    a = load_mono(path)
    return a.samples, a.sample_rate, a.sha256, a.notes


def _run(task: _Task) -> dict[str, Any]:
    out: dict[str, Any] = {"clip_id": task.clip_id}
    try:
        audio = load_mono(task.path)
        x, sr, notes = audio.samples, audio.sample_rate, audio.notes
        out.update(
            sha256=audio.sha256,
            sample_rate=sr,
            duration_s=x.size / sr,
            notes=notes,
            warnings=audio.warnings,
        )
        if task.align:
            from dnia.align import words_table_rows

            aligner = _aligner(task.aligner, task.aligner_options)
            alignment = aligner.align(x, sr, task.text)
            out["words"] = words_table_rows(task.clip_id, alignment)
            out["aligner"] = dict(aligner.provenance())
            notes.extend(alignment.notes)
        if task.measure:
            out["frames"] = series_rows(task.clip_id, measure(x, sr, task.settings.features))
    except Exception as exc:  # one clip's failure must not stop the others
        return {"clip_id": task.clip_id, "error": _one_line(exc)}
    return out


# --------------------------------------------------------------------------- state


@dataclass
class _Stage:
    """Rows and provenance of one table from a previous run."""

    rows: dict[str, list[dict[str, Any]]] = field(default_factory=dict)
    provenance: dict[str, Any] = field(default_factory=dict)

    @property
    def shas(self) -> dict[str, str]:
        return self.provenance.get("audio_sha256") or {}

    def key(self, name: str) -> Any:
        return (self.provenance.get("cue_stage") or {}).get(name)


def _load(root: Root, name: str, notes: list[str]) -> _Stage:
    path = root.derived(name)
    if not path.is_file():
        return _Stage()
    try:
        table, prov = read_table(path, name)
    except DniaError as exc:
        notes.append(f"{path}: unreadable, recomputing it ({exc})")
        return _Stage()
    rows: dict[str, list[dict[str, Any]]] = {}
    for r in table.to_pylist():
        rows.setdefault(r["clip_id"], []).append(r)
    return _Stage(rows, prov)


@dataclass
class ClipOutcome:
    """What happened to one clip in a run."""

    clip_id: str
    status: str  # computed | up-to-date | failed | no-audio | kept
    detail: str = ""


@dataclass
class PrecomputeReport:
    """The result of :func:`precompute`."""

    root: Path
    outcomes: list[ClipOutcome]
    notes: list[str]
    written: list[Path]
    #: Clips in the tables none of whose words the aligner timed (each has a warning in notes).
    unaligned: list[str] = field(default_factory=list)

    def by_status(self, status: str) -> list[ClipOutcome]:
        return [o for o in self.outcomes if o.status == status]

    @property
    def failed(self) -> list[ClipOutcome]:
        return self.by_status("failed")

    @property
    def exit_code(self) -> int:
        return 1 if self.failed else 0

    def summary(self) -> str:
        counts = {s: len(self.by_status(s)) for s in ("computed", "up-to-date", "kept")}
        n = sum(counts.values())
        return (
            f"{self.root / 'derived'}: {n} clips in the cue tables "
            f"({counts['computed']} computed, {counts['up-to-date']} up to date"
            + (f", {counts['kept']} kept without audio" if counts["kept"] else "")
            + f"); {len(self.by_status('no-audio'))} without audio; {len(self.failed)} failed"
            + (
                f"; {len(self.unaligned)} with no aligned word (see the warnings)"
                if self.unaligned
                else ""
            )
        )


# --------------------------------------------------------------------------- runner


@dataclass
class _Done:
    """A clip's inputs for the cheap stages."""

    record: ClipRecord
    sha256: str | None
    duration_s: float
    sample_rate: int | None
    words: list[dict[str, Any]]
    frames: list[dict[str, Any]]
    warnings: list[str] = field(default_factory=list)


def precompute(
    root: str | Path | Root,
    *,
    aligner: str = "faster-whisper",
    aligner_options: Mapping[str, Any] | None = None,
    settings: CueSettings | None = None,
    jobs: int | None = 1,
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
        No clip has audio and none has rows computed earlier to keep
        (exit 1); no table is written.
    """
    settings = settings or CueSettings()
    root = root if isinstance(root, Root) else open_root(root)
    records = root.records()
    options = {k: v for k, v in (aligner_options or {}).items() if v is not None}
    n_jobs = resolve_jobs(jobs)
    if n_jobs > 1 and "threads" not in options:
        # Share the cores between the workers rather than oversubscribe them.
        options_run = {**options, "threads": max(1, resolve_jobs(0) // n_jobs)}
    else:
        options_run = options
    request = align_request(aligner, options)
    features_key = settings.features.as_dict()
    notes: list[str] = []
    clean_temporaries(root.derived_dir)
    prev = {name: (_Stage() if force else _load(root, name, notes)) for name in TABLES}
    pw, pf = prev["words"], prev["frames"]
    if not pw.rows and not pf.rows and not any(root.audio_path(r).is_file() for r in records):
        raise _nothing_to_compute(root, records)
    words_ok = pw.key("align") == request
    frames_ok = pf.key("features") == features_key
    prev_text = pw.provenance.get("text_sha256") or {}
    prev_dur = {
        **(pf.provenance.get("durations_s") or {}),
        **(pw.provenance.get("durations_s") or {}),
    }
    prev_rates = pf.provenance.get("sample_rates") or {}
    prev_warnings = pf.provenance.get("audio_warnings") or {}

    outcomes: dict[str, ClipOutcome] = {}
    done: dict[str, _Done] = {}
    tasks: list[_Task] = []
    order = [r.clip_id for r in records]

    def report(o: ClipOutcome) -> None:
        outcomes[o.clip_id] = o
        if on_outcome is not None:
            on_outcome(o)

    for rec in records:
        cid = rec.clip_id
        path = root.audio_path(rec)
        tsha = text_sha256(rec.transcription)
        if not path.is_file():
            reuse_w = words_ok and cid in pw.rows and prev_text.get(cid) == tsha
            reuse_f = frames_ok and cid in pf.rows and cid in prev_dur
            if reuse_w and reuse_f and pw.shas.get(cid) == pf.shas.get(cid):
                done[cid] = _Done(
                    rec,
                    pw.shas.get(cid),
                    prev_dur[cid],
                    prev_rates.get(cid),
                    pw.rows[cid],
                    pf.rows[cid],
                )
                report(ClipOutcome(cid, "kept", f"no audio at {path}; rows computed earlier kept"))
            else:
                report(ClipOutcome(cid, "no-audio", f"no audio at {path}"))
            continue
        try:
            sha = sha256_file(path)
        except OSError as exc:
            report(ClipOutcome(cid, "failed", f"{path}: cannot read ({exc.strerror or exc})"))
            continue
        reuse_w = (
            words_ok and cid in pw.rows and pw.shas.get(cid) == sha and prev_text.get(cid) == tsha
        )
        reuse_f = frames_ok and cid in pf.rows and pf.shas.get(cid) == sha and cid in prev_dur
        if reuse_w and reuse_f:
            done[cid] = _Done(
                rec,
                sha,
                prev_dur[cid],
                prev_rates.get(cid),
                pw.rows[cid],
                pf.rows[cid],
                list(prev_warnings.get(cid) or []),
            )
            report(ClipOutcome(cid, "up-to-date"))
            continue
        tasks.append(
            _Task(
                clip_id=cid,
                path=str(path),
                text=rec.transcription,
                align=not reuse_w,
                measure=not reuse_f,
                aligner=aligner,
                aligner_options=tuple(sorted(options_run.items())),
                settings=settings,
            )
        )
        if reuse_w or reuse_f:
            done[cid] = _Done(
                rec,
                sha,
                prev_dur.get(cid, 0.0),
                prev_rates.get(cid),
                pw.rows[cid] if reuse_w else [],
                pf.rows[cid] if reuse_f else [],
            )

    if not tasks and not done and all(o.status == "no-audio" for o in outcomes.values()):
        # Every clip is without audio and has no rows to keep.
        raise _nothing_to_compute(root, records)
    by_id = {r.clip_id: r for r in records}
    # The aligner's own provenance: from this run's first aligned clip, else the old table's.
    aligner_prov = aligner_prov_fields(pw.provenance) if words_ok else {}
    ready: dict[str, _Done] = {cid: d for cid, d in done.items() if cid in outcomes}
    partial = {cid: d for cid, d in done.items() if cid not in outcomes}
    written: list[Path] = []
    state = {"last": time.monotonic()}

    def checkpoint() -> None:
        written[:] = _write_all(
            root,
            [c for c in order if c in ready],
            ready,
            settings,
            request,
            features_key,
            aligner_prov,
        )
        state["last"] = time.monotonic()

    if any(t.align for t in tasks) and not (n_jobs > 1 and options.get("device") == "cuda"):
        # Make the aligner here first: a bad option or a missing model is one clear
        # error, not one failure per clip.  One process reuses it; workers make their
        # own (not probed with CUDA and several workers: a CUDA context does not
        # survive the fork that starts them).
        _aligner(aligner, tasks[0].aligner_options)
        if n_jobs > 1:
            _ALIGNERS.clear()
    try:
        for res in map_ordered(
            _run,
            tasks,
            jobs=n_jobs,
            desc="precompute-cues",
            show_progress=show_progress,
            label=lambda t: t.clip_id,
        ):
            cid = res["clip_id"]
            if "error" in res:
                partial.pop(cid, None)
                report(ClipOutcome(cid, "failed", res["error"]))
                continue
            base = partial.pop(cid, None)
            d = _Done(
                by_id[cid],
                res["sha256"],
                res["duration_s"],
                res["sample_rate"],
                res.get("words", base.words if base else []),
                res.get("frames", base.frames if base else []),
                list(res.get("warnings") or []),
            )
            if base is not None and base.sha256 != d.sha256:
                # The audio changed while we worked: what was reused is stale.
                report(ClipOutcome(cid, "failed", "the audio changed during the run; run again"))
                continue
            if "aligner" in res:
                aligner_prov = aligner_prov_fields(res["aligner"])
            try:
                _assemble(d, settings)
            except Exception as exc:
                report(ClipOutcome(cid, "failed", _one_line(exc)))
                continue
            ready[cid] = d
            what = [
                w
                for w, flag in (("aligned", "words" in res), ("measured", "frames" in res))
                if flag
            ]
            detail = " and ".join(what)
            if res.get("notes"):
                detail += "; " + "; ".join(res["notes"])
            report(ClipOutcome(cid, "computed", detail))
            if time.monotonic() - state["last"] >= checkpoint_s:
                checkpoint()
    except WorkerDied as exc:
        raise WorkerDied(
            f"{exc}; the clips finished so far are saved and a new run resumes from them"
        ) from None
    finally:
        checkpoint()
    unaligned: list[str] = []
    for cid in order:
        d = ready.get(cid)
        if d is not None and outcomes[cid].status != "kept":
            notes.extend(f"{cid}: warning: {root.audio_path(d.record)}: {w}" for w in d.warnings)
        if d is not None and d.words and not has_aligned_word(d.words):
            unaligned.append(cid)
            notes.append(f"{cid}: warning: {unaligned_note(aligner, len(d.words), settings)}")
    return PrecomputeReport(
        root.path, [outcomes[c] for c in order if c in outcomes], notes, written, unaligned
    )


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


def _nothing_to_compute(root: Root, records: Sequence[ClipRecord]) -> NothingToDoError:
    return NothingToDoError(
        f"{root.audio_dir}: nothing to compute: no clip has audio (none of the {len(records)} "
        f"clips of {root.annotation_path} has its file there); no table was written; copy the "
        "release's WAV files there or run 'dnia download'"
    )


def _assemble(d: _Done, settings: CueSettings):
    series = series_from_rows(d.frames, d.duration_s)
    return clip_cues(d.record.clip_id, d.record.transcription, d.words, series, settings)


def _write_all(
    root: Root,
    order: Sequence[str],
    ready: Mapping[str, _Done],
    settings: CueSettings,
    request: Mapping[str, Any],
    features_key: Mapping[str, Any],
    aligner_prov: Mapping[str, Any],
) -> list[Path]:
    """Write the four tables for the clips in ``order`` (skipping unchanged files)."""
    import parselmouth

    rows: dict[str, list[dict[str, Any]]] = {name: [] for name in TABLES}
    shas: dict[str, str] = {}
    durations: dict[str, float] = {}
    rates: dict[str, int] = {}
    texts: dict[str, str] = {}
    warnings: dict[str, list[str]] = {}
    for cid in order:
        d = ready[cid]
        cc = _assemble(d, settings)
        rows["words"].extend(cc.words_rows(sorted(d.words, key=lambda r: r["word_index"])))
        rows["frames"].extend(cc.frames_rows())
        rows["segments"].extend(cc.segments_rows())
        rows["cues"].append(cc.cues_row())
        if d.sha256 is not None:
            shas[cid] = d.sha256
        durations[cid] = d.duration_s
        if d.sample_rate is not None:
            rates[cid] = d.sample_rate
        texts[cid] = text_sha256(d.record.transcription)
        if d.warnings:
            warnings[cid] = list(d.warnings)
    stage = {
        "align": dict(request),
        "features": dict(features_key),
        "detection": settings.detection_parameters(),
        "text": settings.text_parameters(),
    }
    # Each table records the parameters it depends on, so a new threshold rewrites
    # only the cues and a new aligner leaves the frames alone.
    depends = {
        "words": ("align",),
        "frames": ("features",),
        "segments": ("align", "detection"),
        "cues": ("align", "features", "detection", "text"),
    }
    aligner_summary = {"aligner": dict(aligner_prov)}
    tracker = {
        "pitch_tracker": PITCH_TRACKER,
        "parselmouth_version": parselmouth.__version__,
        "praat_version": parselmouth.PRAAT_VERSION,
    }
    common = {"audio_sha256": shas, "durations_s": durations}

    def staged(name: str) -> dict[str, Any]:
        return {"cue_stage": {k: stage[k] for k in depends[name]}, **common}

    provs = {
        "words": make_provenance("words", **aligner_prov, **staged("words"), text_sha256=texts),
        "frames": make_provenance(
            "frames",
            **tracker,
            parameters=dict(features_key),
            sample_rates=rates,
            loudness="mean frame RMS per second (linear amplitude, samples in [-1, 1))",
            pitch="mean voiced F0 per second, Hz; null with less than min_voiced_s voiced",
            # What is wrong with a clip's audio (truncated, all-silent), kept so
            # that a later run that reuses its rows warns again; absent when none.
            **({"audio_warnings": warnings} if warnings else {}),
            **staged("frames"),
        ),
        "segments": make_provenance(
            "segments",
            **aligner_summary,
            parameters={"long_ratio": settings.long_ratio},
            rule="sub-instructions of dnia.cues.split_sub_instructions; boundary = end of "
            "the last timed word; first starts at 0, last ends at the clip's end",
            timing="aligned: both ends from words the aligner timed (or the clip's edges); "
            "interpolated: an end estimated from the neighbouring words; spread: the aligner "
            "timed no word of the clip, every boundary spread by word count",
            **staged("segments"),
        ),
        "cues": make_provenance(
            "cues",
            **aligner_summary,
            **tracker,
            parameters={
                **settings.detection_parameters(),
                **settings.text_parameters(),
                "features": dict(features_key),
            },
            # How cue_text names the loudness change (paper | directional).
            cue_wording=settings.cue_wording,
            **staged("cues"),
        ),
    }
    written = []
    for name in TABLES:
        path = root.derived(name)
        table = with_provenance(table_from_rows(name, rows[name]), provs[name])
        if path.is_file() and path.read_bytes() == table_bytes(table):
            continue
        write_table(path, table, provs[name], name=name)
        written.append(path)
    return written


_OWN_FIELDS = frozenset(
    {"table", "toolkit_version", "audio_sha256", "cue_stage", "durations_s", "text_sha256"}
)


def aligner_prov_fields(provenance: Mapping[str, Any]) -> dict[str, Any]:
    """The aligner's own fields of a provenance (backend, model, version, parameters)."""
    return {k: v for k, v in provenance.items() if k not in _OWN_FIELDS}
