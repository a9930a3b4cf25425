"""Every column of every table describes itself (issue 12, item 7): a description, with its
unit where it has one, declared once in :mod:`dnia.schema` and carried by the Parquet files
the toolkit writes, the tables ``load_dataset`` returns, an hf export and docs/tables.md."""

from __future__ import annotations

import re
import shutil
import warnings
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from dnia import load_dataset
from dnia.cli import main
from dnia.export import export
from dnia.paths import sample_root
from dnia.schema import DESCRIPTION_KEY, EXTRA_FIELDS, SCHEMAS, UNIT_KEY
from dnia.tables import describe, field_doc

REPO = Path(__file__).resolve().parents[2]
DERIVED = ("words", "segments", "frames", "cues")

#: Columns whose values have a unit, and that unit: what a reader needs to use them.
UNITS = {
    ("clips", "duration_s"): "s",
    ("clips", "sample_rate"): "Hz",
    ("clips", "peak_dbfs"): "dBFS",
    ("words", "start"): "s",
    ("words", "end"): "s",
    ("segments", "duration_s"): "s",
    ("frames", "t"): "s",
    ("frames", "pitch_hz"): "Hz",
    ("frames", "loudness"): "linear RMS amplitude",
    ("cues", "loudness_time"): "s",
    ("cues", "pitch_delta"): "Hz",
    ("cues", "pitch_threshold_hz"): "Hz",
    ("cues", "edge_exclusion_s"): "s",
}


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    cache = tmp_path_factory.mktemp("dnia-cache")
    monkeypatch.setenv("DNIA_CACHE_DIR", str(cache))
    monkeypatch.setenv("HF_DATASETS_CACHE", str(cache / "hf"))


def _undescribed(schema: pa.Schema) -> list[str]:
    return [
        f.name for f in schema if not (f.metadata or {}).get(DESCRIPTION_KEY, b"").decode().strip()
    ]


def _assert_as_declared(path: Path, name: str) -> None:
    """Every field of the Parquet file ``path`` carries the schema's description and unit."""
    schema = pq.read_schema(path)
    assert not _undescribed(schema), f"{path}: no description for {_undescribed(schema)}"
    for f in schema:
        assert f.metadata == SCHEMAS[name].field(f.name).metadata, (path, f.name)


def test_every_field_of_every_table_has_a_description_and_its_unit() -> None:
    for name, schema in SCHEMAS.items():
        assert not _undescribed(schema), (name, _undescribed(schema))
        for doc in describe(name):
            assert len(doc.description) > 15, (name, doc)
    for (table, column), unit in UNITS.items():
        assert SCHEMAS[table].field(column).metadata[UNIT_KEY] == unit.encode(), (table, column)
    t = field_doc(SCHEMAS["frames"].field("t")).description
    assert "[t-1, t]" in t and "end of the one-second" in t.lower()
    status = field_doc(SCHEMAS["words"].field("status")).description
    assert all(f"'{s}'" in status for s in ("aligned", "interpolated", "missing"))


def test_the_shipped_sample_tables_carry_the_descriptions() -> None:
    # Regenerate with scripts/make_sample_derived.py (or 'dnia precompute-cues dnia/sample',
    # which rewrites only what changed) after changing a description.
    for name in DERIVED:
        _assert_as_declared(sample_root() / "derived" / f"{name}.parquet", name)


def test_precompute_and_split_write_described_parquet(tmp_path: Path) -> None:
    root = tmp_path / "sample"
    shutil.copytree(sample_root(), root)
    # The tables as a toolkit without field descriptions wrote them (same rows, provenance).
    for name in DERIVED:
        path = root / "derived" / f"{name}.parquet"
        table = pq.read_table(path)
        bare = pa.schema([f.remove_metadata() for f in table.schema], table.schema.metadata)
        pq.write_table(table.cast(bare), path)
        assert _undescribed(pq.read_schema(path)) == bare.names
    runner = CliRunner()
    got = runner.invoke(main, ["precompute-cues", str(root)])
    assert got.exit_code == 0, got.output
    got = runner.invoke(main, ["split", str(root), "--seed", "1"])
    assert got.exit_code == 0, got.output
    for name in (*DERIVED, "splits"):
        _assert_as_declared(root / "derived" / f"{name}.parquet", name)


def test_load_dataset_tables_and_info_describe_every_column() -> None:
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        for config in ("clips", "frames", "prompts"):
            ds = load_dataset("dnia-sample", config, split="train")
            schema = ds.data.schema
            assert not _undescribed(schema), (config, _undescribed(schema))
            for f in schema:
                assert f"- {f.name}" in ds.info.description, (config, f.name)
            if config == "clips":
                assert {"audio", "cue_text"} <= set(schema.names)
                assert schema.field("audio").metadata == EXTRA_FIELDS["audio"].metadata
            if config == "frames":
                assert schema.field("t").metadata == SCHEMAS["frames"].field("t").metadata
                assert "- t (s): End of the one-second segment [t-1, t]" in ds.info.description


def test_an_hf_export_s_parquet_files_describe_every_column(tmp_path: Path) -> None:
    out = tmp_path / "hf"
    export(sample_root(), "hf", out)
    files = sorted(out.glob("data/*/*.parquet"))
    assert {p.parent.name for p in files} >= {"clips", *DERIVED, "prompts"}
    for path in files:
        schema = pq.read_schema(path)
        assert not _undescribed(schema), (path, _undescribed(schema))
        assert b"huggingface" in schema.metadata  # the datasets features are still there
    frames = pq.read_schema(next(p for p in files if p.parent.name == "frames"))
    assert frames.field("pitch_hz").metadata[UNIT_KEY] == b"Hz"


def test_docs_tables_md_gives_each_description_and_unit() -> None:
    text = (REPO / "docs" / "tables.md").read_text(encoding="utf-8")
    assert "| column | type | nullable | unit | description |" in text
    for name in SCHEMAS:
        for doc in describe(name):
            cell = doc.description.replace("|", "\\|")
            assert f"| `{doc.name}` | `{doc.type}` |" in text
            assert cell in text, (name, doc.name)
    # Every document it points to is in the repository.
    for ref in re.findall(r"[\w./-]+\.md\b", text):
        assert (REPO / ref).is_file() or (REPO / "docs" / ref).is_file(), ref
