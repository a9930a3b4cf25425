"""``dnia validate``: check a DNIA root in one pass, collect every problem, change nothing.

Checks (the ``check`` names of the findings):

annotation
    ``annotation.encoding`` (not UTF-8), ``annotation.columns`` (header),
    ``annotation.empty`` (a header and no clip rows), ``annotation.row``
    (field count, unreadable CSV), ``annotation.field_size`` (a field over
    128 KiB; the rows after it are still checked), ``annotation.type``
    (not LU/VU), ``annotation.label`` (not A-E), ``annotation.options`` (not
    five options A-E), ``annotation.duplicate_id`` (naming both rows; every
    other command refuses such an annotation), ``annotation.type_prefix``
    (LU/VU disagreeing with the file name's prefix; a warning where a name
    has none, except on new recordings), ``annotation.fallback``
    (option E is not the ask-another-person fallback),
    ``annotation.transcription`` (empty).  On a root of new recordings
    (``dnia ingest --recordings``) what a clip does not have yet is a
    warning, one per clip and field, saying which command fills it:
    ``annotation.missing_transcription`` (``dnia transcribe --fill``),
    ``annotation.missing_choices`` (``dnia options``),
    ``annotation.missing_type`` (the organiser fills the ``type`` column),
    ``annotation.missing_label`` (listeners' votes, ``dnia annotate``).
    ``annotation.review`` (a warning): the ``review`` column of a clip is
    not empty, e.g. ``dnia ingest --recordings --force`` replaced its
    recording under fields a person filled; clear the cell once checked.
audio
    ``audio.missing``, ``audio.unreadable`` (also an empty file),
    ``audio.truncated``, ``audio.container`` (the bytes are another format
    than the extension says: an MP3 named ``.wav``), ``audio.channels`` (not mono), ``audio.sample_rate`` (more than one rate in
    the root, or not the manifest's), ``audio.duration`` (outside 10-30 s, a
    warning), ``audio.headroom`` (sample peak off the -2 dBFS the release
    claims by more than 0.1 dB; a warning on new recordings), ``audio.clipping`` (runs of full-scale
    samples), ``audio.silent``, ``audio.nonfinite`` (NaN or Inf in a float
    file), ``audio.extra`` (a file in ``audio/`` no row names, a warning).
manifest
    ``manifest.missing`` (listed in the manifest, absent from the
    annotation), ``manifest.extra`` (in the annotation, not in the manifest),
    ``manifest.checksum`` (audio sha256 differs), ``manifest.annotation``
    (the annotation row's checksum differs; a warning on new recordings,
    whose type column the organiser fills by hand), ``manifest.unreadable`` (the
    root's own manifest is malformed).  A ``manifest`` argument that names no
    readable file is a usage error (:class:`~dnia.errors.DniaError`, exit 2),
    raised before anything is read.
release
    ``release.counts``: a root of 500 clips (the full release) must have the
    paper's counts: 285 LU, 215 VU; labels A 66, B 154, C 95, D 96, E 89.

Severity is ``error`` except where marked a warning above.

The module is over 500 lines because validation is one read-only pass over the
annotation, the audio and the manifest that collects every finding into one
report; each group of checks is a function of its own.
"""

from __future__ import annotations

from collections import Counter
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dnia import manifest as manifest_mod
from dnia.audio.facts import AudioFacts, container_mismatch
from dnia.audio.normalise_clip import TARGET_PEAK_DBFS
from dnia.errors import DniaError
from dnia.findings import Report
from dnia.root import REVIEW_COLUMN, Root, open_root
from dnia.sources import (
    Annotation,
    ClipRecord,
    RowProblem,
    duplicate_problems,
    is_fallback_option,
)
from dnia.vocabulary import LETTERS

#: How far (dB) a peak may be from the release's headroom (:data:`TARGET_PEAK_DBFS`) and pass.
HEADROOM_TOLERANCE_DB = 0.1
#: The paper's clip durations, seconds; outside is a warning.
DURATION_RANGE_S = (10.0, 30.0)
#: The release's sample rate, reported in the summary for comparison.
RELEASE_SAMPLE_RATE = 48000

#: The paper's Table "Human Choices Distribution" and its LU/VU counts.
RELEASE_SIZE = 500
RELEASE_TYPE_COUNTS = {"LU": 285, "VU": 215}
RELEASE_LABEL_COUNTS = {"A": 66, "B": 154, "C": 95, "D": 96, "E": 89}


def _problem_check(p: RowProblem) -> str:
    if p.check:
        return p.check
    if "not UTF-8" in p.message:
        return "annotation.encoding"
    if p.field is None:
        return "annotation.columns" if p.row in (1, None) else "annotation.row"
    return {
        "choices": "annotation.options",
        "annotation": "annotation.label",
        "type": "annotation.type",
        "audio_name": "annotation.audio_name",
    }.get(p.field, "annotation.row")


#: What fills each field a clip of new recordings lacks (``annotation.missing_*`` findings).
FILLED_BY: dict[str, str] = {
    "transcription": "run 'dnia transcribe ROOT --fill'",
    "choices": "run 'dnia options ROOT --generator SPEC'",
    "type": "fill the 'type' column (LU or VU) of the annotation by hand",
    "label": "collect listeners' votes with 'dnia annotate' (the majority becomes the label)",
}


def check_missing(report: Report, records: Sequence[ClipRecord], file: str) -> None:
    """One warning per clip of new recordings and field it does not have yet."""
    for r in records:
        for name in r.missing:
            report.warning(
                f"annotation.missing_{name}",
                f"{file} row {r.row} ({r.clip_id}): no {name} yet; {FILLED_BY[name]}",
                clip_id=r.clip_id,
                file=file,
                row=r.row,
            )


def check_records(
    report: Report, records: Sequence[ClipRecord], file: str, *, recordings: bool = False
) -> None:
    """Annotation checks that look at parsed records.

    ``recordings``: the annotation is one ``dnia ingest --recordings`` created,
    where a field not filled yet is a warning (:func:`check_missing`), not an error.
    """
    for p in duplicate_problems(records, file):
        report.error("annotation.duplicate_id", str(p), clip_id=p.clip_id, file=file, row=p.row)
    if recordings:
        check_missing(report, records, file)
    for r in records:
        where = dict(clip_id=r.clip_id, file=file, row=r.row)
        if r.extra.get(REVIEW_COLUMN, "").strip():
            report.warning(
                "annotation.review",
                f"{file} row {r.row} ({r.clip_id}) field '{REVIEW_COLUMN}': "
                f"{r.extra[REVIEW_COLUMN].strip()}",
                **where,
            )
        prefix = r.clip_id.split("_", 1)[0].upper()
        if r.uncertainty is None:
            pass  # reported by check_missing
        elif prefix in ("LU", "VU") and prefix != r.uncertainty:
            report.error(
                "annotation.type_prefix",
                f"{file} row {r.row}: type {r.uncertainty} disagrees with the file name "
                f"{r.audio_name} (prefix {prefix}); expected them to agree",
                **where,
            )
        elif prefix not in ("LU", "VU") and not recordings:  # new recordings have any names
            report.warning(
                "annotation.type_prefix",
                f"{file} row {r.row}: file name {r.audio_name} has no LU_/VU_ prefix to check "
                f"type {r.uncertainty} against",
                **where,
            )
        if r.choices and not is_fallback_option(r.choices[4]):
            report.error(
                "annotation.fallback",
                f"{file} row {r.row} field 'choices': option E is {r.choices[4]!r}; expected "
                "'Ask another person near you for direction'",
                **where,
            )
        if not r.transcription.strip() and not recordings:
            report.error(
                "annotation.transcription",
                f"{file} row {r.row} field 'transcription': empty; expected the spoken instruction",
                **where,
            )


def check_audio(
    report: Report,
    record: ClipRecord,
    facts: AudioFacts,
    rel: str,
    *,
    target_db: float = TARGET_PEAK_DBFS,
    recordings: bool = False,
) -> None:
    """Checks of one clip's audio facts (``recordings``: a root of new recordings)."""
    where = dict(clip_id=record.clip_id, file=rel, row=record.row)
    for check, message in facts.problems:
        report.error(check, f"{rel}: {message}", **where)
    mismatch = container_mismatch(facts.format, rel)
    if mismatch:
        report.error("audio.container", f"{rel}: {mismatch}", **where)
    if not facts.readable or not facts.frames:
        return  # nothing decodable to measure: the problems above say why
    if facts.channels != 1:
        report.error(
            "audio.channels",
            f"{rel}: {facts.channels} channels; expected mono (1 channel)",
            **where,
        )
    if facts.nonfinite:
        report.error(
            "audio.nonfinite",
            f"{rel}: {facts.nonfinite} NaN or Inf samples; expected finite samples",
            **where,
        )
    if facts.silent:
        level = "all zero" if facts.peak_dbfs is None else f"peak {facts.peak_dbfs:.1f} dBFS"
        report.error("audio.silent", f"{rel}: all-silent ({level}); expected speech", **where)
    else:
        if facts.clipped_samples:
            report.error(
                "audio.clipping",
                f"{rel}: {facts.clipped_samples} clipped samples in {facts.clipped_runs} runs at "
                "full scale; clipping in the source cannot be undone",
                **where,
            )
        peak = facts.peak_dbfs
        if peak is not None and abs(peak - target_db) > HEADROOM_TOLERANCE_DB:
            # New recordings claim no level: off the release's -2 dBFS is a hint, not an error.
            (report.warning if recordings else report.error)(
                "audio.headroom",
                f"{rel}: sample peak {peak:.2f} dBFS; "
                + (
                    f"the release's clips peak at {target_db:.1f} dBFS"
                    if recordings
                    else f"the release claims {target_db:.1f} dBFS"
                )
                + f" (tolerance {HEADROOM_TOLERANCE_DB} dB); fix a copy with 'dnia normalise'",
                **where,
            )
    lo, hi = DURATION_RANGE_S
    truncated = any(check == "audio.truncated" for check, _ in facts.problems)
    if facts.duration_s is not None and not truncated and not lo <= facts.duration_s <= hi:
        report.warning(
            "audio.duration",
            f"{rel}: {facts.duration_s:.2f} s; the paper's clips last {lo:g}-{hi:g} s",
            **where,
        )


def _check_sample_rates(
    report: Report,
    records: Sequence[ClipRecord],
    facts: dict[str, AudioFacts | None],
    rel: dict[str, str],
    expected: int | None,
    expected_from: str,
) -> int | None:
    rates = Counter(f.sample_rate for f in facts.values() if f is not None and f.sample_rate)
    if not rates:
        return expected
    common = expected or rates.most_common(1)[0][0]
    for r in records:
        f = facts.get(r.clip_id)
        if f is not None and f.sample_rate and f.sample_rate != common:
            why = expected_from if expected else f"{rates[common]} of {sum(rates.values())} clips"
            report.error(
                "audio.sample_rate",
                f"{rel[r.clip_id]}: {f.sample_rate} Hz; expected {common} Hz ({why})",
                clip_id=r.clip_id,
                file=rel[r.clip_id],
                row=r.row,
            )
    return common


def _manifest_rate(rows: dict[str, manifest_mod.ManifestRow]) -> int | None:
    rates = Counter(r.sample_rate for r in rows.values() if r.sample_rate)
    return rates.most_common(1)[0][0] if len(rates) == 1 else None


def check_manifest(
    report: Report,
    records: Sequence[ClipRecord],
    facts: dict[str, AudioFacts | None],
    rows: dict[str, manifest_mod.ManifestRow],
    mfile: str,
    *,
    recordings: bool = False,
) -> None:
    """Compare the annotation and audio with a manifest (``recordings``: a root of new recordings)."""
    by_id = {r.clip_id: r for r in records}
    for cid in sorted(set(rows) - set(by_id)):
        report.error(
            "manifest.missing",
            f"{cid} is listed in {mfile} but absent from the annotation",
            clip_id=cid,
            file=mfile,
        )
    for r in records:
        m = rows.get(r.clip_id)
        if m is None:
            report.error(
                "manifest.extra",
                f"{r.clip_id} is in the annotation but not listed in {mfile}",
                clip_id=r.clip_id,
                file=mfile,
                row=r.row,
            )
            continue
        if m.annotation_sha256 and m.annotation_sha256 != r.content_sha256():
            # New recordings' annotation is edited by hand (the type column): a hint.
            (report.warning if recordings else report.error)(
                "manifest.annotation",
                f"{r.clip_id}: the annotation row differs from the one {mfile} describes "
                + (
                    f"(edited since; 'dnia manifest ROOT' writes {mfile} anew)"
                    if recordings
                    else "(checksum mismatch): another release or an edited copy"
                ),
                clip_id=r.clip_id,
                file=mfile,
                row=r.row,
            )
        f = facts.get(r.clip_id)
        if m.sha256 and f is not None and f.sha256 and f.sha256 != m.sha256:
            report.error(
                "manifest.checksum",
                f"audio/{r.audio_name}: sha256 {f.sha256[:12]}... differs from {mfile}'s "
                f"{m.sha256[:12]}...; the file changed or is another recording",
                clip_id=r.clip_id,
                file=f"audio/{r.audio_name}",
                row=r.row,
            )


def check_release_counts(report: Report, records: Sequence[ClipRecord]) -> None:
    """For a full-release root (500 clips): the paper's LU/VU and label counts."""
    types = Counter(r.uncertainty for r in records)
    labels = Counter(r.answer for r in records)
    for t, n in RELEASE_TYPE_COUNTS.items():
        if types[t] != n:
            report.error(
                "release.counts",
                f"{types[t]} {t} clips; the full release (the paper's table) has {n}",
            )
    for letter, n in RELEASE_LABEL_COUNTS.items():
        if labels[letter] != n:
            report.error(
                "release.counts",
                f"{labels[letter]} clips labelled {letter}; the full release (the paper's "
                f"Table 'Human Choices Distribution') has {n}",
            )


def validate_root(
    path: str | Path,
    *,
    manifest: str | Path | None = None,
    strict: bool = False,
    jobs: int | None = None,
    target_db: float = TARGET_PEAK_DBFS,
) -> Report:
    """Validate a DNIA root; see the module docstring for every check.

    Parameters
    ----------
    path:
        The root folder.
    manifest:
        A manifest to compare with; default the root's own
        ``data_manifest.csv`` where it exists.
    strict:
        Warnings fail the report too.
    jobs:
        Processes measuring audio; ``None`` one per core.
    target_db:
        The peak the headroom check expects, dBFS.

    Raises
    ------
    RootError
        When the root is missing or has no readable annotation (exit code 2).
    DniaError
        When ``manifest`` names no readable file (exit code 2).
    """
    root = open_root(path)
    if manifest:
        _check_readable(Path(manifest))
    report = Report(strict=strict)
    ann = root.parse()
    records = ann.records
    _check_annotation(report, root, ann)
    facts, rel = _measure(root, records, jobs)
    _check_clips_audio(report, records, facts, rel, target_db, root.owns_annotation)
    _check_extra_audio(report, root, ann)
    mrows, mfile = _read_manifest(report, root, manifest)
    if mrows is not None:
        check_manifest(report, records, facts, mrows, mfile, recordings=root.owns_annotation)
    expected_rate = _manifest_rate(mrows) if mrows else None
    rate = _check_sample_rates(
        report, records, facts, rel, expected_rate, f"the sample rate of {mfile}"
    )
    if len(records) == RELEASE_SIZE:
        check_release_counts(report, records)
    report.summary = _summary(root, ann.layout, records, facts, rate, mfile if mrows else None)
    return report


def _check_annotation(report: Report, root: Root, ann: Annotation) -> None:
    """The annotation's parse problems, an empty annotation, and the checks of its records."""
    afile = root.annotation_path.name
    for p in ann.problems:
        report.error(
            _problem_check(p),
            str(p).replace(str(root.annotation_path), afile),
            file=afile,
            row=p.row,
            clip_id=p.clip_id,
        )
    if not ann.records and not ann.problems:
        report.error(
            "annotation.empty",
            f"{afile}: no clips (a header and no rows); expected one row per clip",
            file=afile,
        )
    check_records(report, ann.records, afile, recordings=root.owns_annotation)


def _check_clips_audio(
    report: Report,
    records: Sequence[ClipRecord],
    facts: dict[str, AudioFacts | None],
    rel: dict[str, str],
    target_db: float,
    recordings: bool = False,
) -> None:
    """Each record's audio: missing, or the checks of :func:`check_audio`."""
    for r in records:
        f = facts.get(r.clip_id)
        if f is None:
            report.error(
                "audio.missing",
                f"{rel[r.clip_id]}: missing; the annotation row {r.row} names it",
                clip_id=r.clip_id,
                file=rel[r.clip_id],
                row=r.row,
            )
        else:
            check_audio(report, r, f, rel[r.clip_id], target_db=target_db, recordings=recordings)


def _check_extra_audio(report: Report, root: Root, ann: Annotation) -> None:
    """Audio files no annotation row names.

    Files named by a row, including rows that failed to parse (their file is
    not 'extra': the row is what is wrong).  Without a readable header every
    file would look extra, so the check is skipped then.
    """
    named = {r.audio_name for r in ann.records}
    named_stems = {p.clip_id for p in ann.problems if p.clip_id}
    header_ok = not any(_problem_check(p) == "annotation.columns" for p in ann.problems)
    for p in root.audio_files() if header_ok else []:
        if p.name not in named and p.stem not in named_stems:
            report.warning(
                "audio.extra",
                f"audio/{p.name}: no annotation row names this file",
                file=f"audio/{p.name}",
            )


def _read_manifest(
    report: Report, root: Root, manifest: str | Path | None
) -> tuple[dict[str, manifest_mod.ManifestRow] | None, str]:
    """The manifest's rows (``manifest``, else the root's own where it exists) and its name.

    The rows are None where there is no manifest or it cannot be read (an error finding).
    """
    mpath = Path(manifest) if manifest else root.manifest_path
    mfile = str(manifest) if manifest else root.manifest_path.name
    if manifest or mpath.is_file():
        try:
            return manifest_mod.read(mpath), mfile
        except DniaError as exc:
            report.error("manifest.unreadable", str(exc), file=mfile)
    return None, mfile


def _check_readable(path: Path) -> None:
    """Raise a usage error unless ``path`` is a file that can be opened for reading."""
    if not path.exists():
        raise DniaError(f"--manifest {path}: no such file; expected a data_manifest.csv")
    if path.is_dir():
        raise DniaError(f"--manifest {path}: a folder; expected a data_manifest.csv file")
    try:
        with path.open("rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise DniaError(f"--manifest {path}: cannot read ({exc.strerror or exc})") from None


def _measure(
    root: Root, records: Sequence[ClipRecord], jobs: int | None
) -> tuple[dict[str, AudioFacts | None], dict[str, str]]:
    rel = {r.clip_id: f"{root.audio_dir.name}/{r.audio_name}" for r in records}
    unique: dict[str, ClipRecord] = {}
    for r in records:
        unique.setdefault(r.clip_id, r)
    facts = manifest_mod.measure_root(root, list(unique.values()), jobs=jobs)
    return facts, rel


def _summary(
    root: Root,
    layout: str,
    records: Sequence[ClipRecord],
    facts: dict[str, AudioFacts | None],
    rate: int | None,
    manifest: str | None,
) -> dict[str, Any]:
    present = [f for f in facts.values() if f is not None and f.readable]
    peaks = [f.peak_dbfs for f in present if f.peak_dbfs is not None]
    durations = [f.duration_s for f in present if f.duration_s is not None]
    return {
        "root": str(root.path),
        "layout": layout,
        "clips": len(records),
        "uncertainty": dict(sorted(Counter(r.uncertainty or "none" for r in records).items())),
        "labels": {k: Counter(r.answer for r in records).get(k, 0) for k in LETTERS},
        "audio_present": sum(1 for f in facts.values() if f is not None),
        "audio_missing": sum(1 for f in facts.values() if f is None),
        "sample_rate": rate,
        "total_duration_s": round(sum(durations), 3),
        "peak_dbfs_min": round(min(peaks), 3) if peaks else None,
        "peak_dbfs_max": round(max(peaks), 3) if peaks else None,
        "manifest": manifest,
    }


def render_summary(summary: dict[str, Any]) -> str:
    """The summary as a few readable lines."""
    s = summary
    types = ", ".join(f"{k} {v}" for k, v in s["uncertainty"].items()) or "none"
    labels = ", ".join(f"{k} {v}" for k, v in s["labels"].items())
    lines = [
        f"root       {s['root']} ({s['layout']} layout)",
        f"clips      {s['clips']} ({types}); labels {labels}",
        f"audio      {s['audio_present']} present, {s['audio_missing']} missing"
        + (f", {s['sample_rate']} Hz" if s.get("sample_rate") else "")
        + (f", {s['total_duration_s']:.1f} s in all" if s["audio_present"] else ""),
    ]
    if s.get("peak_dbfs_min") is not None:
        lines.append(f"peaks      {s['peak_dbfs_min']:.2f} to {s['peak_dbfs_max']:.2f} dBFS")
    if s.get("manifest"):
        lines.append(f"manifest   {s['manifest']}")
    return "\n".join(lines)
