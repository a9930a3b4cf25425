"""An alignment as rows of the ``words`` table, and the table's provenance.

``words_table_rows`` gives one dict per release word with exactly the columns
of :data:`dnia.schema.WORDS` (``segment_index`` left None: the cue stage sets
it); ``words_provenance`` gives the dict :func:`dnia.store.write_table`
stores in the Parquet metadata.  Together::

    rows = [r for cid, al in alignments.items() for r in words_table_rows(cid, al)]
    write_table(root.derived("words"), table_from_rows("words", rows),
                words_provenance(aligner, {cid: sha for ...}))
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from dnia.align.base import Aligner, Alignment
from dnia.schema import WORD_STATUSES
from dnia.store import make_provenance


def words_table_rows(clip_id: str, alignment: Alignment) -> list[dict[str, Any]]:
    """Rows of the ``words`` table for one clip, ``word_index`` 0..n-1 in order.

    Raises
    ------
    ValueError
        An empty ``clip_id``, an unknown status, a non-finite time, a word
        marked aligned without a time, or one marked missing with a time.
    """
    if not isinstance(clip_id, str) or not clip_id:
        raise ValueError(f"clip_id must be a non-empty string, got {clip_id!r}")
    rows: list[dict[str, Any]] = []
    for i, w in enumerate(alignment.words):
        if w.status not in WORD_STATUSES:
            raise ValueError(f"{clip_id} word {i} {w.word!r}: unknown status {w.status!r}")
        timed = w.start is not None and w.end is not None
        if (w.status == "missing") == timed or (not timed and (w.start, w.end) != (None, None)):
            raise ValueError(
                f"{clip_id} word {i} {w.word!r}: status {w.status!r} with start={w.start}, "
                f"end={w.end}"
            )
        for name, v in (("start", w.start), ("end", w.end), ("score", w.score)):
            if v is not None and not math.isfinite(v):
                raise ValueError(f"{clip_id} word {i} {w.word!r}: {name} is {v}")
        rows.append(
            {
                "clip_id": clip_id,
                "word_index": i,
                "word": w.word,
                "start": None if w.start is None else float(w.start),
                "end": None if w.end is None else float(w.end),
                "score": None if w.score is None else float(w.score),
                "status": w.status,
                "segment_index": None,
            }
        )
    return rows


def words_provenance(aligner: Aligner, audio_sha256: Mapping[str, str]) -> dict[str, Any]:
    """Provenance of a ``words`` table computed by ``aligner``.

    Holds ``backend``, ``model``, ``model_revision``, ``model_path``,
    ``backend_version`` (the package version), ``parameters`` (mode, device,
    compute type, sample rate, ...) and ``audio_sha256`` (clip id -> the
    sha256 of the audio each clip was aligned from), plus the table name and
    toolkit version (:func:`dnia.store.make_provenance`).
    """
    fields = dict(aligner.provenance())
    fields["audio_sha256"] = {str(k): str(v) for k, v in sorted(audio_sha256.items())}
    return make_provenance("words", **fields)
