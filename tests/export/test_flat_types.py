"""The jsonl and csv exports write the same tables with the same columns, and pandas and
polars read them with the schema's types through ``schema.json``, all-null columns and
nullable integers included (issue 12, item 10)."""

from __future__ import annotations

import json
from pathlib import Path

import pandas as pd
import pyarrow as pa
import pytest

from dnia.export import export
from dnia.export.flat import flat_schema
from dnia.paths import sample_root
from dnia.schema import SCHEMAS
from dnia.vocabulary import LETTERS

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")

TABLES = ("clips", "words", "segments", "frames", "cues")

#: What each Arrow type of the schema must come out as (written here, not read from dnia).
PANDAS = {
    pa.string(): "string",
    pa.int8(): "Int8",
    pa.int16(): "Int16",
    pa.int32(): "Int32",
    pa.int64(): "Int64",
    pa.float64(): "float64",
    pa.bool_(): "boolean",
}
POLARS = {
    pa.string(): "String",
    pa.int8(): "Int8",
    pa.int16(): "Int16",
    pa.int32(): "Int32",
    pa.int64(): "Int64",
    pa.float64(): "Float64",
    pa.bool_(): "Boolean",
}


def _expected_columns(name: str) -> list[tuple[str, pa.DataType]]:
    """The flat columns of ``name`` as the schema gives them: lists spread over A..E."""
    out: list[tuple[str, pa.DataType]] = []
    for f in SCHEMAS[name]:
        if pa.types.is_list(f.type):
            prefix = {"choices": "choice", "label_distribution": "p", "votes": "votes"}[f.name]
            out += [(f"{prefix}_{x}", f.type.value_type) for x in LETTERS]
        else:
            out.append((f.name, f.type))
    if name == "clips":
        out += [("cue_text", pa.string()), ("audio_path", pa.string())]
    return out


@pytest.fixture(scope="module")
def exports(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """csv and jsonl exports of the sample: no splits table and no votes, so ``split`` and
    ``votes_A``..``votes_E`` are null in every row."""
    mp = pytest.MonkeyPatch()
    base = tmp_path_factory.mktemp("flat")
    mp.setenv("DNIA_CACHE_DIR", str(base / "cache"))
    try:
        out = {fmt: base / fmt for fmt in ("csv", "jsonl")}
        for fmt, path in out.items():
            export(sample_root(), fmt, path)
        yield out
    finally:
        mp.undo()


def _meta(folder: Path, name: str) -> dict:
    return json.loads((folder / "schema.json").read_text(encoding="utf-8"))["tables"][name]


def _pandas(folder: Path, name: str, fmt: str) -> pd.DataFrame:
    meta = _meta(folder, name)
    if fmt == "csv":
        return pd.read_csv(
            folder / meta["file"],
            dtype=meta["pandas"],
            keep_default_na=False,
            na_values=[""],
        )
    return pd.read_json(folder / meta["file"], lines=True, dtype=meta["pandas"], precise_float=True)


def test_both_formats_write_the_same_tables_and_columns(exports: dict[str, Path]) -> None:
    for fmt, folder in exports.items():
        assert sorted(p.name for p in folder.iterdir() if p.name != ".dnia-output.json") == sorted(
            [*(f"{t}.{fmt}" for t in TABLES), "schema.json"]
        )
    for name in TABLES:
        expected = _expected_columns(name)
        assert flat_schema(name).names == [c for c, _ in expected]
        for fmt, folder in exports.items():
            meta = _meta(folder, name)
            assert meta["file"] == f"{name}.{fmt}"
            assert [(c["name"], c["type"]) for c in meta["columns"]] == [
                (c, str(t)) for c, t in expected
            ]
            assert all(c["description"] for c in meta["columns"]), (fmt, name)
    first = (exports["jsonl"] / "clips.jsonl").read_text(encoding="utf-8").splitlines()[0]
    record = json.loads(first)
    assert list(record) == [c for c, _ in _expected_columns("clips")]
    assert record["peak_dbfs"] is not None and record["votes_A"] is None


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_pandas_reads_the_schema_types(exports: dict[str, Path], fmt: str) -> None:
    folder = exports[fmt]
    for name in TABLES:
        df = _pandas(folder, name, fmt)
        expected = _expected_columns(name)
        assert list(df.columns) == [c for c, _ in expected], (fmt, name)
        assert {c: str(t) for c, t in df.dtypes.items()} == {c: PANDAS[t] for c, t in expected}, (
            fmt,
            name,
        )
    clips = _pandas(folder, "clips", fmt)
    assert clips["split"].isna().all() and str(clips["split"].dtype) == "string"
    assert clips["votes_C"].isna().all() and str(clips["votes_C"].dtype) == "Int32"
    assert list(clips["answer"]) == [LETTERS[v] for v in clips["label"]]
    assert set(clips["uncertainty"]) == {"LU", "VU"}


def test_pandas_sees_the_same_frames_in_both_formats(exports: dict[str, Path]) -> None:
    for name in TABLES:
        a = _pandas(exports["csv"], name, "csv")
        b = _pandas(exports["jsonl"], name, "jsonl")
        pd.testing.assert_frame_equal(a, b, check_exact=True)


@pytest.mark.parametrize("fmt", ["csv", "jsonl"])
def test_polars_reads_the_schema_types(exports: dict[str, Path], fmt: str) -> None:
    pl = pytest.importorskip("polars", reason="polars is in the dev extra: pip install -e '.[dev]'")
    folder = exports[fmt]
    frames = {}
    for name in TABLES:
        meta = _meta(folder, name)
        schema = {c: getattr(pl, t) for c, t in meta["polars"].items()}
        path = folder / meta["file"]
        if fmt == "csv":
            df = pl.read_csv(path, schema=schema)
        else:
            df = pl.read_ndjson(path, infer_schema_length=None).cast(schema)
        expected = _expected_columns(name)
        assert df.columns == [c for c, _ in expected], (fmt, name)
        assert [str(t) for t in df.dtypes] == [POLARS[t] for _, t in expected], (fmt, name)
        frames[name] = df
    clips = frames["clips"]
    assert clips["split"].null_count() == clips.height and clips["split"].dtype == pl.String
    assert clips["votes_A"].dtype == pl.Int32 and clips["label"].dtype == pl.Int8
    assert clips["cue_text"].str.contains("\n").all()  # line breaks kept inside a cell
