"""Derived tables with known content, written the way ``dnia precompute-cues`` and
``dnia split`` write them (schemas of :mod:`dnia.schema`, provenance with the
sha256 of the audio they were computed from), so the loader and the exports can
be tested without running an aligner."""

from __future__ import annotations

import shutil
from collections.abc import Mapping, Sequence
from pathlib import Path

import soundfile as sf

from dnia.fsutil import sha256_file
from dnia.root import open_root
from dnia.store import make_provenance, write_table
from dnia.tables import table_from_rows


def audio_shas(root: Path) -> dict[str, str]:
    """sha256 of every clip of ``root`` whose audio is present."""
    r = open_root(root)
    return {
        rec.clip_id: sha256_file(r.audio_path(rec))
        for rec in r.records()
        if r.audio_path(rec).is_file()
    }


def cue_text_for(segments: Sequence[Mapping]) -> str:
    """A cue block in the paper's format for ``segments`` (loudness at 4 s, no pitch change)."""
    lines = ["Large loudness decrease: at time = 4.000 second", "Large pitch change: No Change"]
    for s in segments:
        lines.append(
            f'Duration: "{s["text"]}" => [{s["start"]:.3f}, {s["end"]:.3f}] '
            f"({s['duration_s']:.2f} seconds);"
        )
    return "\n".join(lines)


def write_derived(root: Path, *, missing_every: int = 7) -> dict[str, list[dict]]:
    """Write words, segments, frames and cues tables for every clip of ``root`` with audio.

    Words are the transcription's words spread evenly over the clip; every
    ``missing_every``-th word has no times (status ``missing``), as several
    whisperx releases give none to numbers.  Two sub-instructions per clip.
    Returns the rows written, by table name.
    """
    r = open_root(root)
    shas = audio_shas(root)
    rows: dict[str, list[dict]] = {"words": [], "segments": [], "frames": [], "cues": []}
    for rec in r.records():
        if rec.clip_id not in shas:
            continue
        info = sf.info(str(r.audio_path(rec)))
        dur = info.frames / info.samplerate
        words = rec.transcription.split()
        step = dur / max(1, len(words))
        half = len(words) // 2
        for i, w in enumerate(words):
            missing = missing_every and i % missing_every == missing_every - 1
            rows["words"].append(
                {
                    "clip_id": rec.clip_id,
                    "word_index": i,
                    "word": w,
                    "start": None if missing else round(i * step, 3),
                    "end": None if missing else round((i + 0.8) * step, 3),
                    "score": None if missing else 0.5 + (i % 5) / 10,
                    "status": "missing" if missing else "aligned",
                    "segment_index": 0 if i < half else 1,
                }
            )
        segs = []
        for k, (a, b) in enumerate(((0, half), (half, len(words)))):
            start, end = round(a * step, 3), round(min(dur, b * step), 3)
            segs.append(
                {
                    "clip_id": rec.clip_id,
                    "segment_index": k,
                    "text": " ".join(words[a:b]),
                    "start": start,
                    "end": end,
                    "duration_s": round(end - start, 3),
                    "is_long": k == 1,
                }
            )
        rows["segments"] += segs
        for t in range(1, int(dur) + 1):
            rows["frames"].append(
                {
                    "clip_id": rec.clip_id,
                    "t": float(t),
                    "loudness": 0.1 - 0.001 * t,
                    "pitch_hz": None if t % 4 == 0 else 120.0 + t,
                }
            )
        rows["cues"].append(
            {
                "clip_id": rec.clip_id,
                "loudness_time": 4.0,
                "loudness_delta": -0.04,
                "loudness_direction": "decrease",
                "pitch_time": None,
                "pitch_delta": None,
                "pitch_direction": None,
                "loudness_threshold": 0.03,
                "pitch_threshold_hz": 300.0,
                "edge_exclusion_s": 3.0,
                "cue_text": cue_text_for(segs),
            }
        )
    for name, table_rows in rows.items():
        prov = make_provenance(name, backend="test", audio_sha256=shas)
        write_table(r.derived(name), table_from_rows(name, table_rows), prov)
    return rows


def write_splits(root: Path, assign: Mapping[str, str], seed: int = 0) -> None:
    """Write ``derived/splits.parquet`` giving each clip id its split."""
    r = open_root(root)
    rows = [{"clip_id": c, "split": s, "seed": seed, "strategy": "test"} for c, s in assign.items()]
    write_table(r.derived("splits"), table_from_rows("splits", rows), make_provenance("splits"))


def copy_root(src: Path, dst: Path) -> Path:
    """A writable copy of a root (the real release files are read only)."""
    shutil.copytree(src, dst)
    return dst
