"""Where the clips of an ``hf`` export come from: the DNIA release, the sample, or other.

Told from the data (:func:`identify`): the checksum of each clip's annotation
row (:meth:`dnia.sources.ClipRecord.content_sha256`) against the release
manifest that ships with the toolkit (``data_manifest.csv``, column
``annotation_sha256``) and against the embedded sample's rows, and each clip's
audio sha256 against the sample's synthetic clips.  :mod:`dnia.export.card`
writes the card this decides; its docstring gives the rules.
"""

from __future__ import annotations

import csv
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from functools import lru_cache

import pyarrow as pa

from dnia.errors import DniaError, few
from dnia.export.built import uncertainty_names
from dnia.fsutil import sha256_file
from dnia.paths import sample_root
from dnia.root import open_root
from dnia.sources import ClipRecord

#: The origins an export can have (:func:`identify`), each with ``cards/origin_<kind>.md``.
RELEASE, SAMPLE, OTHER = "release", "sample", "other"
ORIGINS: tuple[str, ...] = (RELEASE, SAMPLE, OTHER)

#: What each cue kind of the sample's ground truth is, in words.
CUE_WORDS: dict[str, str] = {
    "loudness": "a loudness drop",
    "pitch": "a pitch rise",
    "duration": "a slowed phrase",
}


@dataclass(frozen=True)
class Origin:
    """What an export holds, told from its clips (:func:`identify`).

    Attributes
    ----------
    kind:
        :data:`RELEASE`, :data:`SAMPLE` or :data:`OTHER`.
    n_clips:
        Clips in the export.
    release_rows:
        Clips whose annotation row matches the pinned release's row of that clip.
    release_total:
        Rows of the pinned release annotation (0 where its manifest is missing).
    sample_rows:
        Clips whose annotation row matches the embedded sample's row of that clip.
    sample_total:
        Clips of the embedded sample.
    synthetic_audio:
        Clip ids whose audio bytes (sha256) are one of the embedded sample's
        synthetic clips.
    """

    kind: str
    n_clips: int
    release_rows: int
    release_total: int
    sample_rows: int
    sample_total: int
    synthetic_audio: tuple[str, ...] = field(default=())


def row_sha256(clips: pa.Table) -> dict[str, str]:
    """Clip id -> the checksum of its annotation row, from a ``clips`` table.

    The same checksum as :meth:`dnia.sources.ClipRecord.content_sha256` of the
    annotation row the clip was read from (the release manifest's
    ``annotation_sha256``).
    """

    kinds = uncertainty_names(clips.column("uncertainty").to_pylist())
    out = {}
    for i, row in enumerate(
        clips.select(["clip_id", "audio_name", "transcription", "choices", "answer"]).to_pylist()
    ):
        record = ClipRecord(
            clip_id=row["clip_id"],
            audio_name=row["audio_name"],
            uncertainty=kinds[i] or "",
            transcription=row["transcription"] or "",
            choices=tuple(row["choices"]),
            answer=row["answer"] or "",
            row=0,
        )
        out[row["clip_id"]] = record.content_sha256()
    return out


@lru_cache(maxsize=1)
def _release_manifest() -> tuple[dict[str, str], dict[str, str]]:
    """The pinned release's annotation row checksums and audio sha256 (where known), by clip id.

    Both are empty where the release manifest is not installed.
    """
    from dnia.manifest import read, release_manifest_path  # deferred: soundfile

    path = release_manifest_path()
    if not path.is_file():
        return {}, {}
    rows = read(path)
    return (
        {cid: m.annotation_sha256 for cid, m in rows.items() if m.annotation_sha256},
        {cid: m.sha256 for cid, m in rows.items() if m.sha256},
    )


@lru_cache(maxsize=1)
def _sample_facts() -> tuple[dict[str, str], dict[str, str]]:
    """The embedded sample's row checksums and audio sha256, by clip id."""

    root = open_root(sample_root())
    rows, audio = {}, {}
    for rec in root.records():
        rows[rec.clip_id] = rec.content_sha256()
        path = root.audio_path(rec)
        if path.is_file():
            audio[rec.clip_id] = sha256_file(path)
    return rows, audio


def identify(clips: pa.Table) -> Origin:
    """Where the clips of an export come from (see the module docstring)."""
    mine = row_sha256(clips)
    release, _ = _release_manifest()
    sample_rows, sample_audio = _sample_facts()
    n = len(mine)
    in_release = sum(1 for c, h in mine.items() if release.get(c) == h)
    in_sample = sum(1 for c, h in mine.items() if sample_rows.get(c) == h)
    synthetic_shas = set(sample_audio.values())
    synthetic = tuple(
        c
        for c, sha in zip(
            clips.column("clip_id").to_pylist(), clips.column("audio_sha256").to_pylist()
        )
        if sha is not None and sha in synthetic_shas
    )
    if n and in_sample == n:
        kind = SAMPLE
    elif n and in_release == n and not synthetic:
        kind = RELEASE
    else:
        kind = OTHER
    return Origin(
        kind=kind,
        n_clips=n,
        release_rows=in_release,
        release_total=len(release),
        sample_rows=in_sample,
        sample_total=len(sample_rows),
        synthetic_audio=synthetic,
    )


def sample_ground_truth(clip_ids: Sequence[str]) -> list[dict[str, str]]:
    """The rows of the embedded sample's ``ground_truth.csv`` of ``clip_ids``, in file order."""

    path = sample_root() / "ground_truth.csv"
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError as exc:
        raise DniaError(f"{path}: cannot read the sample's ground truth ({exc})") from None
    wanted = set(clip_ids)
    return [r for r in rows if r.get("clip_id") in wanted]


def release_audio_text(clips: pa.Table) -> str:
    """What the audio of a release export is, checked against the release manifest's sha256."""
    _, known = _release_manifest()
    shas = dict(zip(clips.column("clip_id").to_pylist(), clips.column("audio_sha256").to_pylist()))
    present = {c: s for c, s in shas.items() if s is not None}
    checked = [c for c in present if c in known]
    if not present:
        return "None of them has audio in this export."
    if not checked:
        return (
            f"{len(present)} of them have audio, the WAV files the root held (the release "
            "manifest records no audio checksum for them, so dnia cannot check them against "
            "the release)."
        )
    same = sum(1 for c in checked if present[c] == known[c])
    return (
        f"{len(present)} of them have audio; of the {len(checked)} whose release checksum is "
        f"known, {same} are byte-identical to the release's files and {len(checked) - same} "
        "differ (changed after download, by dnia normalise or otherwise)."
    )


def match_text(origin: Origin) -> str:
    """How many rows match the release and the sample, and which audio is synthetic."""
    n = origin.n_clips
    text = (
        f"{origin.release_rows} of its {n} annotation rows match the pinned DNIA release's "
        f"and {origin.sample_rows} the synthetic sample's"
    )
    if origin.synthetic_audio:
        ids = origin.synthetic_audio
        shown = few(ids)
        clips_word = "clip" if len(ids) == 1 else "clips"
        text += (
            f"; the audio of {len(ids)} {clips_word} ({shown}) is the sample's synthetic "
            "espeak-ng speech, not human recordings"
        )
    return text


def cue_list(truth: Sequence[Mapping[str, str]]) -> str:
    """The vocal cues put into the sample, by kind, with each phrase's span in seconds."""
    by_kind: dict[str, list[str]] = defaultdict(list)
    for r in truth:
        cue = r.get("cue", "none")
        if cue and cue != "none":
            by_kind[cue].append(
                f"{r['clip_id']} ({float(r['start_s']):.2f}-{float(r['end_s']):.2f} s)"
            )
    if not by_kind:
        return "none in these clips"
    return "; ".join(
        f"{CUE_WORDS.get(kind, kind)} in {', '.join(spans)}" for kind, spans in by_kind.items()
    )


def votes_text(clips: pa.Table) -> str:
    """Which rows carry vote counts (a listening study's) and which do not."""
    votes = clips.column("votes").to_pylist()
    n = len(votes)
    have = sum(1 for v in votes if v is not None)
    if not have:
        return f"`votes` is null on all {n} rows, and the answers were chosen by no listener"
    return (
        f"`votes` holds listeners' vote counts on {have} of {n} rows (from the root's "
        "`votes/` or a votes file given to the export; agreement figures under Figures)"
    )


def join_words(items: Sequence[str]) -> str:
    items = list(items)
    if len(items) <= 1:
        return "".join(items)
    return ", ".join(items[:-1]) + " and " + items[-1]
