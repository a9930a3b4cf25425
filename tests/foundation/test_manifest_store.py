"""Manifests, atomic writes and the Parquet store with provenance."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pytest
from click.testing import CliRunner

from dnia import manifest, store
from dnia.cli import main
from dnia.errors import DniaError, StaleTableError
from dnia.fsutil import TMP_PREFIX, atomic_open, atomic_write_bytes, clean_temporaries, sha256_file
from dnia.root import open_root
from dnia.tables import table_from_rows
from tests.synth import make_root, row


def test_manifest_command_records_audio_facts(tmp_path: Path) -> None:
    root = make_root(tmp_path / "r", [row("LU_001"), row("VU_001")])
    (root / "audio" / "VU_001.wav").unlink()
    result = CliRunner().invoke(main, ["manifest", str(root), "--jobs", "1"])
    assert result.exit_code == 0, result.output
    rows = manifest.read(root / "data_manifest.csv")
    lu = rows["LU_001"]
    assert lu.sha256 == sha256_file(root / "audio" / "LU_001.wav")
    assert lu.bytes == (root / "audio" / "LU_001.wav").stat().st_size
    assert (lu.sample_rate, lu.channels, lu.subtype, lu.frames) == (48000, 1, "PCM_16", 576000)
    assert lu.duration_s == pytest.approx(12.0)
    assert lu.peak_dbfs == pytest.approx(-2.0, abs=0.01)
    assert lu.annotation_sha256 == open_root(root).records()[0].content_sha256()
    vu = rows["VU_001"]
    assert vu.sha256 is None and vu.sample_rate is None and vu.annotation_sha256


def test_manifest_is_deterministic(tmp_path: Path) -> None:
    root = make_root(tmp_path / "r", [row("LU_001")])
    r = open_root(root)
    a = manifest.render(manifest.build(r, r.records()))
    b = manifest.render(manifest.build(r, r.records(), jobs=2))
    assert a == b


def test_manifest_reader_rejects_bad_files(tmp_path: Path) -> None:
    p = tmp_path / "m.csv"
    p.write_text("clip_id,audio_name,bytes\nLU_001,LU_001.wav,many\n")
    with pytest.raises(DniaError, match=r"row 2 field 'bytes': 'many' is not a number"):
        manifest.read(p)
    p.write_text("clip_id,audio_name\nLU_001,a.wav\nLU_001,b.wav\n")
    with pytest.raises(DniaError, match="appears twice"):
        manifest.read(p)
    p.write_text("id,name\n")
    with pytest.raises(DniaError, match="missing column"):
        manifest.read(p)


def test_manifest_command_on_broken_annotation_exits_2(tmp_path: Path) -> None:
    root = make_root(tmp_path / "r", [row("LU_001", annotation="Q")], audio={})
    result = CliRunner().invoke(main, ["manifest", str(root)])
    assert result.exit_code == 2
    assert "row 2 (LU_001) field 'annotation'" in result.output
    assert not (root / "data_manifest.csv").exists()


def test_atomic_open_leaves_the_old_file_on_failure(tmp_path: Path) -> None:
    target = tmp_path / "f.bin"
    target.write_bytes(b"old")
    with pytest.raises(RuntimeError), atomic_open(target) as fh:
        fh.write(b"new but incomplete")
        raise RuntimeError("killed")
    assert target.read_bytes() == b"old"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(TMP_PREFIX)]
    atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"new"


def test_clean_temporaries_removes_leftovers(tmp_path: Path) -> None:
    left = tmp_path / f"{TMP_PREFIX}x.wav.abc"
    left.write_bytes(b"partial")
    keep = tmp_path / "x.wav"
    keep.write_bytes(b"x")
    assert clean_temporaries(tmp_path) == [left]
    assert keep.exists() and not left.exists()


def _words(clip: str = "LU_001") -> pa.Table:
    return table_from_rows(
        "words",
        [
            {
                "clip_id": clip,
                "word_index": 0,
                "word": "Go",
                "start": 0.1,
                "end": 0.3,
                "status": "aligned",
            },
            {
                "clip_id": clip,
                "word_index": 1,
                "word": "42",
                "start": None,
                "end": None,
                "status": "missing",
            },
        ],
    )


def test_store_round_trips_provenance_and_is_deterministic(tmp_path: Path) -> None:
    prov = store.make_provenance("words", backend="test", audio_sha256={"LU_001": "ab" * 32})
    a, b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    store.write_table(a, _words(), prov)
    store.write_table(b, _words(), prov)
    assert a.read_bytes() == b.read_bytes()
    table, back = store.read_table(a)
    assert back == prov and back["toolkit_version"]
    assert table.column("start").to_pylist() == [0.1, None]
    assert store.read_provenance(a) == prov


def test_store_refuses_a_table_of_the_wrong_shape(tmp_path: Path) -> None:
    bad = pa.table({"clip_id": ["LU_001"], "nonsense": [1]})
    with pytest.raises(ValueError, match="unknown column"):
        store.write_table(tmp_path / "w.parquet", bad, store.make_provenance("words"))


def test_stale_tables_are_detected(tmp_path: Path) -> None:
    p = tmp_path / "words.parquet"
    store.write_table(p, _words(), store.make_provenance("words", audio_sha256={"LU_001": "aa"}))
    assert store.check_fresh(p, {"LU_001": "aa"})["table"] == "words"
    assert store.check_fresh(p, {"LU_001": None})  # audio absent: not stale
    with pytest.raises(StaleTableError, match="LU_001"):
        store.check_fresh(p, {"LU_001": "bb"})


def test_unreadable_parquet_is_a_clear_error(tmp_path: Path) -> None:
    p = tmp_path / "x.parquet"
    p.write_bytes(b"not parquet")
    with pytest.raises(DniaError, match="not a readable Parquet file"):
        store.read_table(p)
