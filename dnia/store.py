"""The store: derived Parquet tables with provenance in their schema metadata.

Every derived file (``ROOT/derived/<name>.parquet``) carries, under the
schema metadata key ``dnia``, a JSON object::

    {"table": "words", "toolkit_version": "0.1.0",
     "backend": "faster-whisper", "model": "tiny.en", "model_revision": null,
     "parameters": {...},                 # thresholds, sample rate, ...
     "audio_sha256": {"LU_001": "ab12..."},  # the audio each clip was computed from
     ...}

so a stale table (the audio changed since) is detected, not trusted.  Writes
are atomic and deterministic: the same table and provenance give the same
bytes (no timestamps are stored).
"""

from __future__ import annotations

import io
import json
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from dnia import __version__
from dnia.errors import DniaError, StaleTableError, few
from dnia.fsutil import atomic_write_bytes
from dnia.schema import SCHEMAS
from dnia.tables import conform

PROVENANCE_KEY = b"dnia"


def make_provenance(table: str, **fields: Any) -> dict[str, Any]:
    """A provenance dict for ``table`` with the toolkit version filled in."""
    prov: dict[str, Any] = {"table": table, "toolkit_version": __version__}
    prov.update(fields)
    return prov


def with_provenance(table: pa.Table, provenance: Mapping[str, Any]) -> pa.Table:
    """``table`` with ``provenance`` stored in its schema metadata (sorted JSON)."""
    meta = dict(table.schema.metadata or {})
    meta[PROVENANCE_KEY] = json.dumps(provenance, sort_keys=True, ensure_ascii=False).encode()
    return table.replace_schema_metadata(meta)


def table_bytes(table: pa.Table) -> bytes:
    """Serialise a table as Parquet (zstd, statistics on) deterministically."""
    buf = io.BytesIO()
    pq.write_table(table, buf, compression="zstd", write_statistics=True)
    return buf.getvalue()


def write_table(
    path: str | Path, table: pa.Table, provenance: Mapping[str, Any], *, name: str | None = None
) -> None:
    """Write ``table`` atomically as Parquet with ``provenance``.

    ``name`` (default ``provenance["table"]``) selects the schema the table
    is conformed to, so a writer cannot store a table of the wrong shape.
    """
    name = name or provenance.get("table")
    if name in SCHEMAS:
        table = conform(name, table)
    atomic_write_bytes(path, table_bytes(with_provenance(table, provenance)))


def read_provenance(path: str | Path) -> dict[str, Any]:
    """The provenance of a Parquet file, reading only its footer."""
    try:
        schema = pq.read_schema(path)
    except (OSError, pa.ArrowException) as exc:
        raise DniaError(f"{path}: not a readable Parquet file ({exc})") from None
    raw = (schema.metadata or {}).get(PROVENANCE_KEY)
    if raw is None:
        return {}
    try:
        return json.loads(raw)
    except ValueError:
        raise DniaError(f"{path}: its dnia provenance metadata is not valid JSON") from None


def read_table(path: str | Path, name: str | None = None) -> tuple[pa.Table, dict[str, Any]]:
    """Read a derived table and its provenance, checked against schema ``name``."""
    path = Path(path)
    try:
        table = pq.read_table(path)
    except (OSError, pa.ArrowException) as exc:
        raise DniaError(f"{path}: not a readable Parquet file ({exc})") from None
    raw = (table.schema.metadata or {}).get(PROVENANCE_KEY)
    prov = json.loads(raw) if raw else {}
    name = name or prov.get("table")
    if name in SCHEMAS:
        try:
            table = conform(name, table)
        except (ValueError, pa.ArrowException) as exc:
            raise DniaError(f"{path}: not a {name} table ({exc})") from None
    return table, prov


def stale_clips(provenance: Mapping[str, Any], current: Mapping[str, str | None]) -> list[str]:
    """Clips whose recorded audio sha256 differs from ``current`` (clip id -> sha256).

    A clip recorded in the table whose audio is now absent is not stale (the
    annotation-only case); one whose checksum changed is.
    """
    recorded = provenance.get("audio_sha256") or {}
    return sorted(
        cid for cid, sha in recorded.items() if current.get(cid) is not None and current[cid] != sha
    )


def check_fresh(path: str | Path, current: Mapping[str, str | None]) -> dict[str, Any]:
    """Read the provenance of ``path`` and raise :class:`StaleTableError` if any clip is stale."""
    prov = read_provenance(path)
    stale = stale_clips(prov, current)
    if stale:
        raise StaleTableError(
            f"{path}: computed from other audio than ROOT/audio now holds for {few(stale)}; "
            "recompute with 'dnia precompute-cues ROOT' (or --force)"
        )
    return prov
