"""Configs, splits, where the data come from, and the sample."""

from __future__ import annotations

from pathlib import Path

import datasets
import pytest

from dnia import list_configs, load_dataset
from dnia.loader import CONFIGS, LONE_SPLIT, MissingDerivedWarning
from dnia.paths import download_dir, sample_root
from dnia.schema import SCHEMAS
from tests.loader.derived import write_derived, write_splits
from tests.synth import make_root, row, speech_like, write_audio

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")


def _root(tmp_path: Path, n: int = 3) -> Path:
    rows = [row(f"LU_{i:03d}", annotation="BCDE"[i % 4]) for i in range(1, n + 1)]
    rows += [row(f"VU_{i:03d}", annotation="ABCD"[i % 4]) for i in range(1, n + 1)]
    audio = {
        r["audio_name"]: speech_like(6.0, 16000, peak_dbfs=-2.0, seed=i) for i, r in enumerate(rows)
    }
    return make_root(tmp_path / "root", rows, audio=audio, sr=16000)


def test_list_configs_default_first() -> None:
    assert (
        list_configs()
        == list(CONFIGS)
        == ["clips", "words", "segments", "frames", "cues", "prompts"]
    )


def test_every_config_with_derived_tables_and_splits(tmp_path: Path) -> None:
    root = _root(tmp_path)
    written = write_derived(root)
    assign = {"LU_001": "train", "LU_002": "train", "LU_003": "test"}
    assign |= {"VU_001": "train", "VU_002": "validation", "VU_003": "test"}
    write_splits(root, assign)

    clips = load_dataset(root)
    assert list(clips) == ["train", "validation", "test"]
    for split, ds in clips.items():
        assert sorted(ds["clip_id"]) == sorted(c for c, s in assign.items() if s == split)
        assert set(ds["split"]) == {split}
    assert clips["train"].features["cue_text"] == datasets.Value("string")
    cue_of = {r["clip_id"]: r["cue_text"] for r in written["cues"]}
    for ds in clips.values():
        for cid, text in zip(ds["clip_id"], ds["cue_text"]):
            assert text == cue_of[cid]

    for name in ("words", "segments", "frames", "cues"):
        dd = load_dataset(root, name)
        assert list(dd) == ["train", "validation", "test"]
        assert list(dd["train"].features) == SCHEMAS[name].names
        total = sum(ds.num_rows for ds in dd.values())
        assert total == len(written[name])
        for split, ds in dd.items():
            assert {assign[c] for c in ds["clip_id"]} <= {split}
    words = load_dataset(root, "words", split="test")
    assert isinstance(words, datasets.Dataset)
    expected = [w for w in written["words"] if assign[w["clip_id"]] == "test"]
    assert words.to_list() == expected


def test_prompts_config_modes_and_prompt_text(tmp_path: Path) -> None:
    from dnia.prompting.prompts import JOIN, SCORING_SYSTEM_PROMPT, build_prompts
    from dnia.root import open_root

    root = _root(tmp_path, n=2)
    with pytest.warns(MissingDerivedWarning):
        plain = load_dataset(root, "prompts", split=LONE_SPLIT)
    assert set(plain["mode"]) == {"transcript"}
    assert plain.num_rows == 4
    written = write_derived(root)
    ds = load_dataset(root, "prompts", split=LONE_SPLIT)
    modes = list(dict.fromkeys(ds["mode"]))
    assert modes[0] == "transcript" and "cues-noreason" in modes and len(modes) == 8
    records = open_root(root).records()
    cue_texts = {r["clip_id"]: r["cue_text"] for r in written["cues"]}
    expected = build_prompts(records, modes, cue_texts=cue_texts)
    assert ds["prompt"] == [item.prompt for item in expected]
    for r in ds:
        assert (
            r["prompt"] == r["system"] + JOIN + r["user"] and r["system"] == SCORING_SYSTEM_PROMPT
        )
        assert r["prompt"].endswith("Answer:")
    only = load_dataset(root, "prompts", split=LONE_SPLIT, prompt_modes=["cues-noreason[pitch]"])
    assert set(only["mode"]) == {"cues-noreason[pitch]"}
    assert all("Duration:" not in p for p in only["user"])


def test_data_dir_then_env_then_download_dir(tmp_path: Path, monkeypatch) -> None:
    a = make_root(tmp_path / "a", [row("LU_001")], audio={})
    b = make_root(tmp_path / "b", [row("LU_001"), row("VU_001")], audio={})
    c = download_dir()
    make_root(c, [row("LU_001"), row("LU_002"), row("VU_001")], audio={})
    assert load_dataset("dnia", split="train").num_rows == 3
    monkeypatch.setenv("DNIA_DATA_DIR", str(b))
    assert load_dataset("dnia", split="train").num_rows == 2
    assert load_dataset("dnia", data_dir=a, split="train").num_rows == 1
    assert load_dataset(str(a), split="train").num_rows == 1


def test_sample_loads_from_the_package() -> None:
    ds = load_dataset("dnia-sample", split="train")
    assert ds.num_rows == 10
    assert all(r["audio"] is not None for r in ds)
    assert {Path(r["audio"]["path"]).parent for r in ds} == {(sample_root() / "audio").resolve()}


def test_datasets_operations_work_on_the_result(tmp_path: Path) -> None:
    root = _root(tmp_path)
    ds = load_dataset(root, split="train")
    assert ds.cache_files, "expected a memory-mapped Arrow file"
    lu = ds.filter(lambda r: r["uncertainty"] == 0)
    assert lu.num_rows == 3
    mapped = ds.map(lambda r: {"n_words": len(r["transcription"].split())})
    assert mapped["n_words"] == [len(t.split()) for t in ds["transcription"]]
    assert ds.with_format("pandas")[:2]["clip_id"].tolist() == ds["clip_id"][:2]
    streamed = load_dataset(root, split="train", streaming=True)
    assert isinstance(streamed, datasets.IterableDataset)
    assert [r["clip_id"] for r in streamed] == ds["clip_id"]
    in_memory = load_dataset(root, split="train", keep_in_memory=True)
    assert in_memory.to_list() == ds.to_list()


def test_multichannel_audio_is_not_downmixed(tmp_path: Path) -> None:
    import numpy as np

    from dnia.audio import decode

    root = make_root(tmp_path / "st", [row("LU_001")], audio={})
    left = speech_like(3.0, 16000, seed=1)
    stereo = np.stack([left, -0.5 * left], axis=1)
    write_audio(root / "audio" / "LU_001.wav", stereo, 16000)
    ds = load_dataset(root, split="train")
    assert ds[0]["channels"] == 2
    out = decode(ds[0])
    assert out["array"].shape == (2, 48000)
    np.testing.assert_allclose(out["array"][1], -0.5 * out["array"][0], atol=2 / 32768)


def test_split_specs_like_datasets(tmp_path: Path) -> None:
    root = _root(tmp_path)
    full = load_dataset(root, split="train")["clip_id"]
    assert load_dataset(root, split="train[:2]")["clip_id"] == full[:2]
    assert load_dataset(root, split="train[-2:]")["clip_id"] == full[-2:]
    assert load_dataset(root, split="train[50%:]")["clip_id"] == full[3:]
    both = load_dataset(root, split="train[:1]+train[-1:]")
    assert both["clip_id"] == [full[0], full[-1]] and str(both.split) == "train[:1]+train[-1:]"
    assert load_dataset(root, split=datasets.Split.TRAIN)["clip_id"] == full
