"""``dnia export --format hf`` read back by ``datasets`` in a process where dnia cannot be imported."""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import textwrap
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from dnia import load_dataset
from dnia.export import export
from dnia.fsutil import sha256_file
from tests.loader.derived import write_derived

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")

#: Run in the child: refuse any import of dnia (the editable install must not leak in),
#: then load with the datasets library only and pickle what it returns.
CHILD = textwrap.dedent(
    """
    import pickle, sys

    class RefuseDnia:
        def find_spec(self, name, path=None, target=None):
            if name == "dnia" or name.startswith("dnia."):
                raise ImportError("dnia is not importable in this process")
            return None

    sys.meta_path.insert(0, RefuseDnia())
    import datasets

    target, out, configs = sys.argv[1], sys.argv[2], sys.argv[3].split(",")
    result = {"config_names": datasets.get_dataset_config_names(target)}
    for name in configs:
        dd = datasets.load_dataset(target) if name == "-" else datasets.load_dataset(target, name)
        result[name] = {
            split: {"rows": ds.to_list(), "features": ds.features.to_dict()}
            for split, ds in dd.items()
        }
    try:
        import dnia  # noqa: F401
        result["dnia_importable"] = True
    except ImportError:
        result["dnia_importable"] = False
    result["dnia_in_modules"] = any(m == "dnia" or m.startswith("dnia.") for m in sys.modules)
    with open(out, "wb") as fh:
        pickle.dump(result, fh)
    """
)


def _load_without_dnia(target: str, configs: list[str], cwd: Path, tmp: Path) -> dict:
    out = tmp / f"child-{len(list(tmp.glob('child-*')))}.pkl"
    env = dict(os.environ)
    env.update(HF_HUB_OFFLINE="1", HF_DATASETS_OFFLINE="1", HF_HOME=str(tmp / "hf-home"))
    env.pop("PYTHONPATH", None)
    proc = subprocess.run(
        [sys.executable, "-c", CHILD, target, str(out), ",".join(configs)],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert proc.returncode == 0, proc.stderr[-3000:]
    with out.open("rb") as fh:
        return pickle.load(fh)


def test_hf_export_loads_without_dnia_bit_exact(early_copy: Path, tmp_path: Path) -> None:
    write_derived(early_copy)
    out = tmp_path / "export"
    result = export(early_copy, "hf", out)
    assert (out / "README.md").is_file()
    assert not list(out.rglob("*.py")), "an hf export holds no code"
    assert "data/clips/train-00000-of-00001.parquet" in result.files

    got = _load_without_dnia(str(out), ["-", "words", "cues", "prompts"], tmp_path, tmp_path)
    assert got["dnia_importable"] is False and got["dnia_in_modules"] is False
    assert got["config_names"][0] == "clips"
    assert set(got["config_names"]) == {"clips", "words", "segments", "frames", "cues", "prompts"}

    mine = load_dataset(early_copy, split="train", embed_audio=True)
    theirs = got["-"]["train"]
    assert theirs["features"] == mine.features.to_dict()
    assert theirs["features"]["audio"] == {"decode": False, "_type": "Audio"}
    assert len(theirs["rows"]) == mine.num_rows == 6
    audio_rows = 0
    for a, b in zip(mine.to_list(), theirs["rows"]):
        assert a == b  # every column, the audio struct included
        if b["audio"] is not None:
            audio_rows += 1
            original = early_copy / "audio" / b["audio_name"]
            assert b["audio"]["bytes"] == original.read_bytes()
            assert b["audio_sha256"] == sha256_file(original)
    assert audio_rows == 3
    for name in ("words", "cues", "prompts"):
        assert got[name]["train"]["rows"] == load_dataset(early_copy, name, split="train").to_list()


def test_a_dnia_folder_in_the_working_directory_makes_bare_dnia_load(
    early_copy: Path, tmp_path: Path
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    export(early_copy, "hf", work / "dnia")
    got = _load_without_dnia("dnia", ["-"], work, tmp_path)
    assert [r["clip_id"] for r in got["-"]["train"]["rows"]] == load_dataset(
        early_copy, split="train"
    )["clip_id"]


def test_card_front_matter_and_figures(shared_dnia: Path, tmp_path: Path) -> None:
    root = tmp_path / "full"
    root.mkdir()
    (root / "annotation.csv").write_bytes((shared_dnia / "annotation.csv").read_bytes())
    out = tmp_path / "card"
    export(root, "hf", out)
    text = (out / "README.md").read_text(encoding="utf-8")
    assert text.startswith("---\n")
    meta = yaml.safe_load(text.split("---\n")[1])
    assert meta["license"] == "apache-2.0"
    # dataset_info: every config's features and rows, what datasets checks on load.
    infos = {i["config_name"]: i for i in meta["dataset_info"]}
    assert set(infos) == {c["config_name"] for c in meta["configs"]}
    assert infos["clips"]["splits"] == [
        {"name": "train", "num_bytes": infos["clips"]["dataset_size"], "num_examples": 500}
    ]
    configs = {c["config_name"]: c for c in meta["configs"]}
    assert configs["clips"]["default"] is True
    assert configs["clips"]["data_files"] == [
        {"split": "train", "path": "data/clips/train-*.parquet"}
    ]
    for c in configs.values():
        for f in c["data_files"]:
            assert len(list(out.glob(f["path"]))) == 1
    # The paper's Table "Human Choices Distribution", computed from the data.
    assert "| Total | 66 | 154 | 95 | 96 | 89 | 500 |" in text
    assert "| LU | 40 | 90 | 52 | 53 | 50 | 285 |" in text
    assert "| VU | 26 | 64 | 43 | 43 | 39 | 215 |" in text
    assert "none of the 500 clips has audio" in text
    for section in (
        "## Dataset description",
        "## Uses",
        "Out-of-scope use",
        "## Dataset structure",
        "## Dataset creation",
        "Annotation process",
        "## Bias, risks and limitations",
        "## Privacy",
        "## Citation",
        "## License",
    ):
        assert section in text, section
    assert "do not attempt to identify" in text
    assert (
        "@article{sun2024beyondtext" in text and "Transactions on Machine Learning Research" in text
    )
    assert 'load_dataset("dnia")' in text
    assert "$" not in text.replace("$$", ""), "an unfilled placeholder"
    # The audio-less root gives an audio column of nulls in Parquet, still an Audio feature.
    schema = pq.read_schema(out / "data/clips/train-00000-of-00001.parquet")
    assert b"huggingface" in schema.metadata


def test_card_cue_figures_from_the_tables(early_copy: Path, tmp_path: Path) -> None:
    written = write_derived(early_copy)
    export(early_copy, "hf", tmp_path / "out")
    text = (tmp_path / "out" / "README.md").read_text(encoding="utf-8")
    n = len(written["cues"])
    assert f"{n} of {n} clips have a large loudness change, 0 of {n} a large pitch change" in text
    missing = sum(1 for w in written["words"] if w["status"] == "missing")
    aligned = len(written["words"]) - missing
    assert (
        f"Words: {len(written['words'])} ({aligned} aligned, 0 interpolated, {missing} missing)"
        in text
    )
    assert "3 of 6 clips have audio" in text


def test_large_splits_are_sharded_and_load_in_order(
    early_copy: Path, tmp_path: Path, monkeypatch
) -> None:
    import datasets

    import dnia.export.hf

    monkeypatch.setattr(dnia.export.hf, "MAX_SHARD_BYTES", 1_000_000)  # < one clip's WAV
    out = tmp_path / "sharded"
    result = export(early_copy, "hf", out)
    shards = sorted(f for f in result.files if f.startswith("data/clips/"))
    assert len(shards) == 6 and shards[0].endswith("train-00000-of-00006.parquet")
    ds = datasets.load_dataset(str(out), split="train")
    assert ds.to_list() == load_dataset(early_copy, split="train", embed_audio=True).to_list()
