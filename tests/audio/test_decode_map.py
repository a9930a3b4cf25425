"""``ds.map(dnia.audio.decode)``: float32 samples and the rate in columns of their own,
the ``datasets`` way, with neither torchcodec nor FFmpeg (issue 12, item 2)."""

from __future__ import annotations

import importlib.abc
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

import dnia
import dnia.audio
from dnia.errors import AudioError
from dnia.loader import MissingAudioWarning
from dnia.paths import sample_root


@pytest.fixture(autouse=True)
def _private_cache(tmp_path_factory: pytest.TempPathFactory, monkeypatch: pytest.MonkeyPatch):
    """A fresh dnia and datasets cache, so map's cache files land nowhere shared."""
    cache = tmp_path_factory.mktemp("dnia-cache")
    monkeypatch.setenv("DNIA_CACHE_DIR", str(cache))
    monkeypatch.setenv("HF_DATASETS_CACHE", str(cache / "hf"))


class _NoTorchcodec(importlib.abc.MetaPathFinder):
    """An import finder under which torchcodec is not installed."""

    def find_spec(self, name, path=None, target=None):
        if name == "torchcodec" or name.startswith("torchcodec."):
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None


@pytest.fixture(autouse=True)
def _no_torchcodec(monkeypatch: pytest.MonkeyPatch):
    """Make torchcodec unimportable, as on a machine where it cannot load (no FFmpeg)."""
    import datasets  # noqa: F401  (its config looks for torchcodec once, at import)

    for name in [m for m in sys.modules if m == "torchcodec" or m.startswith("torchcodec.")]:
        monkeypatch.delitem(sys.modules, name)
    monkeypatch.setattr(sys, "meta_path", [_NoTorchcodec(), *sys.meta_path])


def reference(path: str) -> tuple[np.ndarray, int]:
    samples, sr = sf.read(path, dtype="float32")
    return samples, sr


def assert_decoded_like_the_files(ds) -> None:
    """Every row's ``array``/``sampling_rate`` equal soundfile's reading of its file."""
    assert ds.num_rows == 10
    rows = ds.with_format("numpy", columns=["array", "sampling_rate"])
    for i, row in enumerate(ds):
        # The audio column is untouched: still the undecoded struct.
        assert row["audio"]["bytes"] is None
        assert Path(row["audio"]["path"]).name == row["audio_name"]
        ref, sr = reference(row["audio"]["path"])
        got = rows[i]
        assert got["array"].dtype == np.float32
        np.testing.assert_array_equal(got["array"], ref)
        assert int(got["sampling_rate"]) == sr == row["sample_rate"]


def test_map_adds_array_and_sampling_rate_columns() -> None:
    ds = dnia.load_dataset("dnia-sample", split="train")
    out = ds.map(dnia.audio.decode)
    assert str(out.features["array"]) == "List(Value('float32'))"
    assert str(out.features["sampling_rate"]) == "Value('int64')"
    assert out.features["audio"] == ds.features["audio"]  # still Audio(decode=False)
    assert_decoded_like_the_files(out)


def test_batched_map_with_two_processes_gives_the_same_columns() -> None:
    ds = dnia.load_dataset("dnia-sample", split="train")
    one = ds.map(dnia.audio.decode)
    out = ds.map(dnia.audio.decode, batched=True, batch_size=3, num_proc=2)
    assert out.features == one.features
    assert_decoded_like_the_files(out)
    assert out["array"] == one["array"]


def test_with_transform_decodes_on_access() -> None:
    ds = dnia.load_dataset("dnia-sample", split="train").with_transform(dnia.audio.decode)
    batch = ds[:3]
    assert len(batch["array"]) == len(batch["sampling_rate"]) == 3
    for arr, sr, audio in zip(batch["array"], batch["sampling_rate"], batch["audio"]):
        ref, ref_sr = reference(audio["path"])
        assert isinstance(arr, np.ndarray) and arr.dtype == np.float32
        np.testing.assert_array_equal(arr, ref)
        assert sr == ref_sr
    row = ds[4]
    np.testing.assert_array_equal(row["array"], reference(row["audio"]["path"])[0])
    assert set(row) >= {"clip_id", "label", "audio", "array", "sampling_rate"}


def test_one_row_gets_the_same_columns() -> None:
    ds = dnia.load_dataset("dnia-sample", split="train")
    row = dnia.audio.decode(ds[0])
    ref, sr = reference(ds[0]["audio"]["path"])
    np.testing.assert_array_equal(row["array"], ref)
    assert row["array"].dtype == np.float32
    assert row["sampling_rate"] == sr
    assert row["audio"] == ds[0]["audio"]


@pytest.mark.filterwarnings("ignore::dnia.loader.MissingDerivedWarning")
def test_a_clip_without_audio_gets_none(tmp_path: Path) -> None:
    root = tmp_path / "sample"
    root.mkdir()
    shutil.copy(sample_root() / "annotation.csv", root / "annotation.csv")
    shutil.copytree(sample_root() / "audio", root / "audio")
    (root / "audio" / "VU_002.wav").unlink()
    with pytest.warns(MissingAudioWarning):
        ds = dnia.load_dataset(root, split="train")
    out = ds.map(dnia.audio.decode, batched=True)
    by_id = dict(zip(out["clip_id"], zip(out["array"], out["sampling_rate"])))
    assert by_id["VU_002"] == (None, None)
    present = {k: v for k, v in by_id.items() if k != "VU_002"}
    assert len(present) == 9
    assert all(len(a) > 0 and r == 16000 for a, r in present.values())  # the sample is 16 kHz


def test_a_dataset_without_the_column_is_a_clear_error() -> None:
    ds = dnia.load_dataset("dnia-sample", split="train").remove_columns("audio")
    with pytest.raises(AudioError, match="no 'audio' column to decode"):
        ds.map(dnia.audio.decode)
