"""Alignments as rows of the words table, with provenance, through the store."""

from __future__ import annotations

import pytest

from dnia.align import AlignedWord, Aligner, Alignment, words_provenance, words_table_rows
from dnia.store import read_table, write_table
from dnia.tables import table_from_rows


class _FixedAligner(Aligner):
    name = "fixed"

    def align(self, audio, sample_rate, text):  # pragma: no cover - not called
        raise AssertionError

    def provenance(self):
        return {"backend": "fixed", "model": "m", "model_revision": "r1", "parameters": {"x": 1}}


def _alignment() -> Alignment:
    return Alignment(
        words=[
            AlignedWord("go", 0.0, 0.5, 0.9),
            AlignedWord("100", None, None, None, "missing"),
            AlignedWord("left.", 1.0, 1.5, None, "interpolated"),
        ],
        backend="fixed",
        model="m",
        backend_version="0",
        duration_s=2.0,
    )


def test_rows_round_trip_through_the_store(tmp_path):
    rows = words_table_rows("LU_001", _alignment())
    assert [r["word_index"] for r in rows] == [0, 1, 2]
    assert rows[1]["start"] is None and rows[1]["status"] == "missing"
    assert all(r["segment_index"] is None for r in rows)
    table = table_from_rows("words", rows)
    prov = words_provenance(_FixedAligner(), {"LU_001": "ab" * 32})
    assert prov["table"] == "words" and prov["backend"] == "fixed"
    assert prov["audio_sha256"] == {"LU_001": "ab" * 32}
    write_table(tmp_path / "words.parquet", table, prov)
    back, back_prov = read_table(tmp_path / "words.parquet", "words")
    assert back.to_pylist() == rows
    assert back_prov == prov


@pytest.mark.parametrize(
    ("word", "message"),
    [
        (AlignedWord("a", None, None, None, "aligned"), "status 'aligned'"),
        (AlignedWord("a", 0.0, 1.0, None, "missing"), "status 'missing'"),
        (AlignedWord("a", 0.0, None, None, "missing"), "start=0.0"),
        (AlignedWord("a", 0.0, 1.0, None, "guessed"), "unknown status"),
        (AlignedWord("a", 0.0, float("inf"), None, "aligned"), "end is inf"),
    ],
)
def test_inconsistent_words_are_refused(word, message):
    al = Alignment([word], "t", "m", "0")
    with pytest.raises(ValueError, match=message):
        words_table_rows("VU_003", al)


def test_clip_id_is_required():
    with pytest.raises(ValueError, match="clip_id"):
        words_table_rows("", _alignment())
