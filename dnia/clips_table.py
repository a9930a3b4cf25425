"""Build the ``clips`` table (docs/tables.md) from a DNIA root.

One row per annotation record: its LU/VU tag, transcription, five choices,
answer letter and label index, the human label distribution rho* with its
``label_source`` (see :mod:`dnia.labels`), the vote counts where a votes CSV
was given, the facts of its audio where present, and its split where
``derived/splits.parquet`` exists.

A record without an answer (a new recording not labelled yet) gets a null
``answer`` and ``label``; its ``label_distribution`` comes from its votes
where a votes CSV has some, else it and ``label_source`` are null too.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia.audio.facts import AudioFacts
from dnia.errors import AnnotationError, few
from dnia.labels import EPS, distribution_from_votes, majority_source, read_votes, smoothed_one_hot
from dnia.manifest import measure_root
from dnia.root import open_root
from dnia.sources import ClipRecord
from dnia.store import read_table
from dnia.tables import table_from_rows
from dnia.vocabulary import LETTERS


def clip_rows(
    records: Sequence[ClipRecord],
    *,
    facts: Mapping[str, AudioFacts | None] | None = None,
    votes: Mapping[str, Sequence[int]] | None = None,
    splits: Mapping[str, str] | None = None,
    eps: float = EPS,
    votes_file: str | Path | None = None,
    distributions: Mapping[str, tuple[list[float], str]] | None = None,
) -> list[dict]:
    """Rows of the clips table.

    Parameters
    ----------
    records:
        The annotation's records.
    facts:
        Audio facts by clip id (``None`` where the audio is absent).
    votes:
        Vote counts over A..E by clip id (from :func:`dnia.labels.read_votes`).
        A clip without votes falls back to its majority label.
    splits:
        Split name by clip id.
    eps:
        Smoothing mass for the label distribution.
    votes_file:
        Where ``votes`` came from, for error messages.
    distributions:
        rho* and its ``label_source`` by clip id, made from the votes by
        another rule (the Dawid-Skene posterior of :mod:`dnia.annotate.evidence`);
        it replaces the counts rule for the clips it names.

    Raises
    ------
    AnnotationError
        When ``votes`` names a clip the annotation does not have.
    """
    facts = facts or {}
    votes = votes or {}
    splits = splits or {}
    distributions = distributions or {}
    _check_votes_known(records, votes, votes_file)
    rows = [_clip_row(r, facts.get(r.clip_id), votes.get(r.clip_id), splits, eps) for r in records]
    for row in rows:
        if row["clip_id"] in distributions:
            row["label_distribution"], row["label_source"] = distributions[row["clip_id"]]
    return rows


def _check_votes_known(
    records: Sequence[ClipRecord],
    votes: Mapping[str, Sequence[int]],
    votes_file: str | Path | None,
) -> None:
    """Raise :class:`AnnotationError` when ``votes`` names a clip the annotation lacks."""
    known = {r.clip_id for r in records}
    unknown = sorted(set(votes) - known)
    if unknown:
        where = f"{votes_file}: " if votes_file else "votes: "
        raise AnnotationError(
            f"{where}clip id(s) {', '.join(unknown[:5])} are not in the annotation",
            file=str(votes_file) if votes_file else None,
        )


def _clip_row(
    r: ClipRecord,
    f: AudioFacts | None,
    counts: Sequence[int] | None,
    splits: Mapping[str, str],
    eps: float,
) -> dict:
    """The clips-table row of one record, its audio facts ``f`` and vote ``counts``.

    A clip without a label (new recordings) takes the majority of its votes;
    a tie between the most-voted options leaves it without one.
    """
    answer = r.answer or majority_of(counts)
    label = label_index(answer)
    dist: list[float] | None = None
    source: str | None = None
    if counts is not None:
        dist, source = distribution_from_votes(counts, eps)
    elif label is not None:
        dist, source = smoothed_one_hot(label, eps), majority_source(eps)
    audio = f if f is not None and f.readable else None
    return {
        "clip_id": r.clip_id,
        "audio_name": r.audio_name,
        "uncertainty": r.uncertainty,
        "transcription": r.transcription,
        "choices": list(r.choices),
        "answer": answer,
        "label": label,
        "label_distribution": dist,
        "label_source": source,
        "votes": list(counts) if counts is not None else None,
        "audio_sha256": audio.sha256 if audio else None,
        "duration_s": audio.duration_s if audio else None,
        "sample_rate": audio.sample_rate if audio else None,
        "channels": audio.channels if audio else None,
        "peak_dbfs": audio.peak_dbfs if audio else None,
        "split": splits.get(r.clip_id),
    }


def majority_of(counts: Sequence[int] | None) -> str | None:
    """The letter most votes chose; None without votes or when two options tie for most."""
    if not counts or max(counts) <= 0:
        return None
    top = max(counts)
    if list(counts).count(top) > 1:
        return None
    return LETTERS[list(counts).index(top)]


#: What supplies each thing a scored clip needs (``dnia eval``, the lm-eval export).
SUPPLIED_BY: dict[str, str] = {
    "transcription": "dnia transcribe ROOT --fill",
    "type": "the type column of the annotation (LU or VU)",
    "label": "listeners' votes (dnia annotate), or the annotation column (A-E)",
    "choices": "dnia options ROOT --generator SPEC",
}


def lacking(record: Any, label_row: Mapping[str, Any], *, need_choices: bool = True) -> list[str]:
    """What of :data:`SUPPLIED_BY` ``record`` does not have; ``label_row`` holds its ``label``.

    A release's clips lack nothing; clips of new recordings (``dnia ingest
    --recordings``) lack all four until filled in.
    """
    out = []
    if not record.transcription:
        out.append("transcription")
    if record.uncertainty is None:
        out.append("type")
    if label_row.get("label") is None:
        out.append("label")
    if need_choices and not record.choices:
        out.append("choices")
    return out


def lacking_line(
    missing: Mapping[str, Sequence[str]], supplied_by: Mapping[str, str] = SUPPLIED_BY
) -> str:
    """One line naming, per thing ``missing`` (clip ids by thing), the first clips and its source."""
    parts = []
    for what, ids in missing.items():
        parts.append(f"{len(ids)} clips have no {what} ({few(ids, 3)}; from {supplied_by[what]})")
    return "; ".join(parts)


def label_index(answer: str | None) -> int | None:
    """The label index 0-4 of an answer letter ``"A"``..``"E"``; ``None`` for no answer."""
    if not answer:
        return None
    return LETTERS.index(answer)


def clips_table(records: Sequence[ClipRecord], **kwargs) -> pa.Table:
    """The clips table as Arrow (schema :data:`dnia.schema.CLIPS`); see :func:`clip_rows`."""
    return table_from_rows("clips", clip_rows(records, **kwargs))


def read_splits(path: str | Path) -> dict[str, str]:
    """Split name by clip id from a ``splits`` table (``derived/splits.parquet``)."""
    table, _ = read_table(path, "splits")
    return dict(zip(table.column("clip_id").to_pylist(), table.column("split").to_pylist()))


def build_clips_table(
    root: str | Path,
    *,
    votes_path: str | Path | None = None,
    jobs: int | None = 1,
    eps: float = EPS,
) -> pa.Table:
    """The clips table of a DNIA root: annotation, audio facts, votes and splits.

    Reads ``annotation.csv`` (strictly), measures every clip present in
    ``audio/``, reads ``votes_path`` (``clip_id,annotator,choice``) if given
    and ``derived/splits.parquet`` if it exists.
    """
    r = open_root(root)
    records = r.records()
    facts = measure_root(r, records, jobs=jobs)
    votes = read_votes(votes_path) if votes_path else None
    split_path = r.derived("splits")
    splits = read_splits(split_path) if split_path.is_file() else None
    return clips_table(
        records, facts=facts, votes=votes, splits=splits, eps=eps, votes_file=votes_path
    )
