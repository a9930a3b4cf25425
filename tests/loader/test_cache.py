"""The Arrow cache: warm opens reuse it, any changed input rebuilds it, nothing stale is served."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

import dnia.audio.facts
import dnia.loader
from dnia import load_dataset
from dnia.fsutil import sha256_file
from tests.loader.derived import write_derived
from tests.synth import annotation_csv, make_root, row, speech_like, write_audio

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")


@pytest.fixture
def counters(monkeypatch):
    """Count builds of a config and measurements of an audio file."""
    calls = {"build": 0, "measure": 0}
    build, measure = dnia.loader.build_config, dnia.audio.facts.measure

    def counting_build(*a, **k):
        calls["build"] += 1
        return build(*a, **k)

    def counting_measure(*a, **k):
        calls["measure"] += 1
        return measure(*a, **k)

    monkeypatch.setattr(dnia.loader, "build_config", counting_build)
    monkeypatch.setattr(dnia.audio.facts, "measure", counting_measure)
    return calls


def _root(tmp_path: Path) -> Path:
    rows = [row("LU_001"), row("LU_002", annotation="C"), row("VU_001", annotation="A")]
    audio = {r["audio_name"]: speech_like(4.0, 16000, seed=i) for i, r in enumerate(rows)}
    return make_root(tmp_path / "root", rows, audio=audio, sr=16000)


def test_warm_open_reuses_the_cache(tmp_path: Path, counters) -> None:
    root = _root(tmp_path)
    cold = load_dataset(root, split="train")
    assert counters == {"build": 1, "measure": 3}
    warm = load_dataset(root, split="train")
    assert counters == {"build": 1, "measure": 3}
    assert warm.to_list() == cold.to_list()
    assert warm.cache_files == cold.cache_files
    # Another config of the same root measures nothing again.
    load_dataset(root, "prompts")
    assert counters == {"build": 2, "measure": 3}


def test_a_changed_audio_file_is_rebuilt_even_with_its_old_mtime(tmp_path: Path, counters) -> None:
    root = _root(tmp_path)
    before = load_dataset(root, split="train")
    path = root / "audio" / "LU_002.wav"
    st = path.stat()
    write_audio(path, speech_like(4.0, 16000, seed=99), 16000)  # same size, other samples
    os.utime(path, ns=(st.st_atime_ns, st.st_mtime_ns))
    assert path.stat().st_size == st.st_size and path.stat().st_mtime_ns == st.st_mtime_ns
    after = load_dataset(root, split="train")
    assert counters["build"] == 2
    assert counters["measure"] == 4  # only the changed file was measured again
    i = after["clip_id"].index("LU_002")
    assert after[i]["audio_sha256"] == sha256_file(path) != before[i]["audio_sha256"]


def test_changed_annotation_and_new_derived_tables_are_picked_up(tmp_path: Path) -> None:
    root = _root(tmp_path)
    assert load_dataset(root, split="train")["answer"] == ["B", "C", "A"]
    rows = [row("LU_001", annotation="E"), row("LU_002", annotation="C"), row("VU_001")]
    (root / "annotation.csv").write_bytes(annotation_csv(rows))
    ds = load_dataset(root, split="train")
    assert ds["answer"] == ["E", "C", "B"]
    assert "cue_text" not in ds.column_names
    write_derived(root)
    assert load_dataset(root, split="train")["cue_text"][0].startswith("Large loudness")


def test_force_redownload_rebuilds_and_old_entries_are_removed(
    tmp_path: Path, counters, _private_cache: Path
) -> None:
    root = _root(tmp_path)
    load_dataset(root)
    load_dataset(root, download_mode="force_redownload")
    assert counters["build"] == 2
    (root / "annotation.csv").write_bytes(annotation_csv([row("LU_001")]))
    load_dataset(root)
    entries = [p for p in (_private_cache / "datasets").glob("*/clips-*") if p.is_dir()]
    assert len(entries) == 1


def test_removed_audio_is_not_served_from_the_cache(tmp_path: Path) -> None:
    root = _root(tmp_path)
    assert load_dataset(root, split="train")[0]["audio"] is not None
    (root / "audio" / "LU_001.wav").unlink()
    with pytest.warns(dnia.loader.MissingAudioWarning, match="LU_001"):
        ds = load_dataset(root, split="train")
    assert ds[0]["audio"] is None and ds[0]["audio_sha256"] is None
    assert np.isnan(ds.with_format("numpy")["duration_s"][0])


def test_an_unwritable_cache_falls_back_to_memory(tmp_path: Path) -> None:
    root = _root(tmp_path)
    blocker = tmp_path / "not-a-folder"
    blocker.write_text("a file where the cache folder should be")
    with pytest.warns(dnia.loader.DniaWarning, match="cannot write the dnia cache"):
        ds = load_dataset(root, split="train", cache_dir=blocker)
    assert ds.num_rows == 3 and not ds.cache_files
    assert ds.to_list() == load_dataset(root, split="train").to_list()
