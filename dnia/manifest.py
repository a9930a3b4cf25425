"""Manifests: one row per clip saying what a copy of DNIA holds.

A root's ``data_manifest.csv`` (``dnia manifest ROOT``) records, for every
clip of the annotation, the checksum of its annotation row and the audio
facts of the file present (sha256, bytes, duration, sample rate, channels,
subtype, frames, peak dBFS); the audio columns are empty where the audio is
absent.  The repository's top-level ``data_manifest.csv`` has the same
columns and describes the full release (500 clips) from its annotation alone;
it ships inside the package as ``dnia/release/data_manifest.csv``.

The annotation checksum is :meth:`dnia.sources.ClipRecord.content_sha256`,
so it does not depend on the CSV layout, quoting or line ends.  File names do
not identify recordings across releases (the early and the full release both
have a different ``LU_001.wav``); checksums do.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

from dnia.audio.facts import AudioFacts, measure
from dnia.errors import DniaError
from dnia.fsutil import atomic_write_text
from dnia.parallel import map_ordered
from dnia.root import Root
from dnia.schema import MANIFEST_COLUMNS
from dnia.sources import ClipRecord


@dataclass(frozen=True)
class ManifestRow:
    """One clip of a manifest; audio fields are ``None`` where the audio is absent."""

    clip_id: str
    audio_name: str
    uncertainty: str
    annotation_sha256: str | None = None
    sha256: str | None = None
    bytes: int | None = None
    duration_s: float | None = None
    sample_rate: int | None = None
    channels: int | None = None
    subtype: str | None = None
    frames: int | None = None
    peak_dbfs: float | None = None

    def to_csv_row(self) -> list[str]:
        def fmt(name: str) -> str:
            v = getattr(self, name)
            if v is None:
                return ""
            if name == "duration_s":
                return f"{v:.6f}"
            if name == "peak_dbfs":
                return f"{v:.3f}"
            return str(v)

        return [fmt(c) for c in MANIFEST_COLUMNS]


def row_for(record: ClipRecord, facts: AudioFacts | None) -> ManifestRow:
    """The manifest row of a clip from its record and, if present, its audio facts."""
    audio = {}
    if facts is not None and facts.readable:
        audio = dict(
            sha256=facts.sha256,
            bytes=facts.bytes,
            duration_s=facts.duration_s,
            sample_rate=facts.sample_rate,
            channels=facts.channels,
            subtype=facts.subtype,
            frames=facts.frames,
            peak_dbfs=facts.peak_dbfs,
        )
    elif facts is not None:
        audio = dict(sha256=facts.sha256 or None, bytes=facts.bytes)
    return ManifestRow(
        clip_id=record.clip_id,
        audio_name=record.audio_name,
        uncertainty=record.uncertainty,
        annotation_sha256=record.content_sha256(),
        **audio,
    )


def render(rows: Iterable[ManifestRow]) -> str:
    """Manifest rows as CSV text (LF line ends, columns of :data:`MANIFEST_COLUMNS`)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(MANIFEST_COLUMNS)
    for r in rows:
        w.writerow(r.to_csv_row())
    return buf.getvalue()


def write(path: str | Path, rows: Iterable[ManifestRow]) -> None:
    """Write a manifest atomically."""
    atomic_write_text(path, render(rows))


def _opt(cast, value: str):
    value = value.strip()
    return cast(value) if value else None


def read(path: str | Path) -> dict[str, ManifestRow]:
    """Read a manifest into rows by ``clip_id``.

    Raises
    ------
    DniaError
        Naming the file and row for a missing column, a duplicate clip id or
        a value of the wrong type.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except (OSError, UnicodeDecodeError) as exc:
        raise DniaError(f"{path}: cannot read the manifest ({exc})") from None
    reader = csv.DictReader(io.StringIO(text, newline=""))
    fields = reader.fieldnames or []
    needed = ("clip_id", "audio_name")
    missing = [c for c in needed if c not in fields]
    if missing:
        raise DniaError(
            f"{path} row 1: missing column(s) {', '.join(missing)}; "
            f"expected the columns {','.join(MANIFEST_COLUMNS)}"
        )
    rows: dict[str, ManifestRow] = {}
    casts = {
        "bytes": int,
        "sample_rate": int,
        "channels": int,
        "frames": int,
        "duration_s": float,
        "peak_dbfs": float,
    }
    for n, raw in enumerate(reader, start=2):
        values = {}
        for c in MANIFEST_COLUMNS:
            v = raw.get(c) or ""
            try:
                values[c] = _opt(casts.get(c, str), v)
            except ValueError:
                raise DniaError(f"{path} row {n} field '{c}': {v!r} is not a number") from None
        cid = values["clip_id"]
        if not cid:
            raise DniaError(f"{path} row {n} field 'clip_id': empty")
        if cid in rows:
            raise DniaError(f"{path} row {n} field 'clip_id': {cid} appears twice")
        values["uncertainty"] = values["uncertainty"] or ""
        rows[cid] = ManifestRow(**values)
    return rows


def release_manifest_path() -> Path:
    """The manifest of the full release that ships with the package.

    In a wheel it is ``dnia/release/data_manifest.csv``; in a source checkout
    (an editable install) it is the repository's top-level ``data_manifest.csv``.
    """
    packaged = Path(str(resources.files("dnia") / "release" / "data_manifest.csv"))
    if packaged.is_file():
        return packaged
    return Path(__file__).resolve().parent.parent / "data_manifest.csv"


def _measure_path(path: Path) -> AudioFacts | None:
    return measure(path) if path.is_file() else None


def measure_root(
    root: Root, records: Sequence[ClipRecord], *, jobs: int | None = 1
) -> dict[str, AudioFacts | None]:
    """Measure the audio of every record present (None where absent), by clip id."""
    paths = [root.audio_path(r) for r in records]
    facts = map_ordered(_measure_path, paths, jobs=jobs, desc="measuring")
    return {r.clip_id: f for r, f in zip(records, facts)}


def build(
    root: Root,
    records: Sequence[ClipRecord],
    facts: Mapping[str, AudioFacts | None] | None = None,
    *,
    jobs: int | None = 1,
) -> list[ManifestRow]:
    """Manifest rows of a root: every record, with the facts of its audio where present."""
    if facts is None:
        facts = measure_root(root, records, jobs=jobs)
    return [row_for(r, facts.get(r.clip_id)) for r in records]
