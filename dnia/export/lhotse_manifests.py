"""``dnia export --format lhotse``: recordings and supervisions manifests.

Per split (``train`` without a splits table)::

    OUT/dnia_recordings_<split>.jsonl.gz     one Recording per clip with audio
    OUT/dnia_supervisions_<split>.jsonl.gz   one SupervisionSegment per clip

written in lhotse's own JSON form (what ``Recording.to_dict`` and
``SupervisionSegment.to_dict`` give), so ``lhotse.load_manifest`` reads them;
lhotse itself is not needed to write them.  The clips' files are copied into
``OUT/audio/`` and a recording points at its copy by a path relative to OUT
(``audio/LU_001.wav``, every channel), so the export travels: lhotse resolves
a relative path against the current directory, so load it with
``lhotse.load_manifest(OUT / "dnia_recordings_train.jsonl.gz").with_path_prefix(OUT)``
from anywhere, after moving or sharing OUT too.  A supervision covers the
whole clip: ``text`` is the release transcription, ``language`` English, no
speaker (DNIA's speakers must not be identified), ``custom`` holds
``uncertainty``, ``choices``, ``answer``, ``label``, ``label_distribution``,
``label_source``, ``split`` and ``cue_text``, and ``alignment["word"]`` the
word alignment of the ``words`` table (``[word, start, duration, score]``,
seconds): words without times (``status`` missing) are left out and counted
in ``custom["words_without_times"]``.  Clips without audio have no recording
and are left out of both manifests; when no clip has audio there is nothing
to export (:class:`~dnia.errors.NothingToDoError`, exit 1) and nothing is
written.
"""

from __future__ import annotations

import gzip
import json
import os
import shutil
from collections import defaultdict
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa

from dnia.errors import NothingToDoError
from dnia.export.built import concat_splits, derived_available, load_built, uncertainty_names
from dnia.export.folder import ExportResult, check_out, staged_folder
from dnia.root import Root, open_root

LANGUAGE = "English"

#: The folder of the export that holds the clips' copies (recordings point there, relatively).
AUDIO_SUBDIR = "audio"


def recording(clip_id: str, path: Path, sample_rate: int, channels: int, duration_s: float) -> dict:
    """A lhotse Recording dict for one clip's file (``path`` as lhotse will open it; times in
    seconds)."""
    num_samples = round(duration_s * sample_rate)
    chans = list(range(channels))
    return {
        "id": clip_id,
        "sources": [{"type": "file", "channels": chans, "source": path.as_posix()}],
        "sampling_rate": int(sample_rate),
        "num_samples": int(num_samples),
        "duration": num_samples / sample_rate,
        "channel_ids": chans,
    }


def word_alignment(words: Iterable[Mapping[str, Any]]) -> tuple[list[list[Any]], int]:
    """``[word, start, duration, score]`` items of the timed words, in order, and the untimed count."""
    items, untimed = [], 0
    for w in sorted(words, key=lambda w: w["word_index"]):
        if w["start"] is None or w["end"] is None:
            untimed += 1
            continue
        items.append([w["word"], w["start"], max(0.0, w["end"] - w["start"]), w["score"]])
    return items, untimed


def _write_jsonl_gz(path: Path, rows: Iterable[dict]) -> None:
    with path.open("wb") as raw, gzip.GzipFile(fileobj=raw, mode="wb", mtime=0, filename="") as gz:
        for row in rows:
            gz.write((json.dumps(row, ensure_ascii=False) + "\n").encode("utf-8"))


def export_lhotse(
    root: str | os.PathLike,
    out: str | os.PathLike,
    *,
    force: bool = False,
    votes_path: str | os.PathLike | None = None,
    keep_unheard: bool = False,
    rho: str = "votes",
    jobs: int | None = 1,
    **_: Any,
) -> ExportResult:
    """Write lhotse recordings and supervisions manifests for the DNIA root ``root``."""
    rootp = Path(open_root(root).path).resolve()
    outp = check_out(out, rootp, force=force, reads=[votes_path])
    names = ["clips"] + (["words"] if "words" in derived_available(rootp) else [])
    built = load_built(
        rootp, names, votes_path=votes_path, keep_unheard=keep_unheard, rho=rho, jobs=jobs
    )
    result = ExportResult(out=outp, format="lhotse", notes=[t for _, t in built["clips"].messages])
    words_by_clip: dict[str, list[dict]] | None = None
    if "words" in built:
        words_by_clip = defaultdict(list)
        for w in concat_splits(built["words"]).to_pylist():
            words_by_clip[w["clip_id"]].append(w)
    else:
        result.notes.append(
            f"{Root(rootp).derived('words')} not found: supervisions carry no word alignment; "
            f"compute it with 'dnia precompute-cues {rootp}'"
        )
    _require_audio(rootp, built["clips"].splits.values())
    audio_dir = Root(rootp).audio_dir
    skipped = 0
    untimed_total = 0
    with staged_folder(outp) as tmp:
        for split, table in built["clips"].splits.items():
            recs, sups, untimed = _manifests(table, audio_dir, words_by_clip, tmp)
            skipped += table.num_rows - len(recs)
            untimed_total += untimed
            for kind, rows in (("recordings", recs), ("supervisions", sups)):
                name = f"dnia_{kind}_{split}.jsonl.gz"
                _write_jsonl_gz(tmp / name, rows)
                result.files.append(name)
                result.counts[f"{kind}/{split}"] = len(rows)
    if skipped:
        result.notes.append(f"{skipped} clips without audio are left out of the manifests")
    if untimed_total:
        result.notes.append(
            f"{untimed_total} words without times (status missing) are left out of the alignments"
        )
    return result


def _require_audio(rootp: Path, clips: Iterable[pa.Table]) -> None:
    """Raise :class:`NothingToDoError` when no clip has audio (a manifest lists recordings)."""
    clips = list(clips)
    if not any(a is not None for table in clips for a in table.column("audio").to_pylist()):
        n = sum(table.num_rows for table in clips)
        raise NothingToDoError(
            f"{Root(rootp).audio_dir}: nothing to export: no clip has audio (none of the {n} "
            f"clips of {Root(rootp).annotation_path} has its file there); lhotse manifests list "
            "recordings, so copy the release's WAV files there or run 'dnia download'"
        )


def _manifests(
    table: pa.Table,
    audio_dir: Path,
    words_by_clip: Mapping[str, list[dict]] | None,
    copy_to: Path,
) -> tuple[list[dict], list[dict], int]:
    """The recordings and supervisions of one split's clips with audio, and the untimed words.

    Each clip's file is copied to ``copy_to / AUDIO_SUBDIR`` and its recording points
    there by a path relative to the export.  ``words_by_clip`` is None without a
    ``words`` table (no alignments then).
    """
    cols = table.to_pydict()
    kinds = uncertainty_names(cols["uncertainty"])
    recs, sups, untimed_total = [], [], 0
    for i, cid in enumerate(cols["clip_id"]):
        sr, ch, dur = cols["sample_rate"][i], cols["channels"][i], cols["duration_s"][i]
        if cols["audio"][i] is None or not sr or not ch or dur is None:
            continue
        name = cols["audio_name"][i]
        (copy_to / AUDIO_SUBDIR).mkdir(exist_ok=True)
        shutil.copyfile(audio_dir / name, copy_to / AUDIO_SUBDIR / name)
        rec = recording(cid, Path(AUDIO_SUBDIR) / name, sr, ch, dur)
        sup = _supervision(cols, i, kinds[i], rec)
        if words_by_clip is not None:
            items, untimed = word_alignment(words_by_clip.get(cid, []))
            sup["custom"]["words_without_times"] = untimed
            untimed_total += untimed
            sup["alignment"] = {"word": items}
        recs.append(rec)
        sups.append(sup)
    return recs, sups, untimed_total


def _supervision(cols: Mapping[str, list[Any]], i: int, kind: str | None, rec: dict) -> dict:
    """The lhotse SupervisionSegment dict of row ``i`` (the whole recording ``rec``)."""
    cid = cols["clip_id"][i]
    custom = {
        "uncertainty": kind,
        "choices": cols["choices"][i],
        "answer": cols["answer"][i],
        "label": cols["label"][i],
        "label_distribution": cols["label_distribution"][i],
        "label_source": cols["label_source"][i],
        "split": cols["split"][i],
        "cue_text": cols["cue_text"][i] if "cue_text" in cols else None,
    }
    return {
        "id": cid,
        "recording_id": cid,
        "start": 0.0,
        "duration": rec["duration"],
        "channel": rec["channel_ids"][0] if cols["channels"][i] == 1 else rec["channel_ids"],
        "text": cols["transcription"][i],
        "language": LANGUAGE,
        "custom": custom,
    }
