"""What a user sees when something is wrong: one-line DniaErrors naming the file and what to do."""

from __future__ import annotations

from pathlib import Path

import pytest

from dnia import load_dataset
from dnia.errors import (
    AnnotationError,
    DependencyError,
    DniaError,
    RootError,
    StaleTableError,
)
from dnia.paths import download_dir
from tests.loader.derived import write_derived, write_splits
from tests.synth import annotation_csv, make_root, row, speech_like, write_audio

pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")


def _one_line(exc: pytest.ExceptionInfo) -> str:
    text = str(exc.value)
    assert "\n" not in text and text.strip() == text
    return text


def _root(tmp_path: Path) -> Path:
    rows = [row("LU_001"), row("VU_001", annotation="C")]
    audio = {r["audio_name"]: speech_like(4.0, 16000, seed=i) for i, r in enumerate(rows)}
    return make_root(tmp_path / "root", rows, audio=audio, sr=16000)


def test_missing_root(tmp_path: Path) -> None:
    with pytest.raises(RootError) as exc:
        load_dataset("dnia", data_dir=tmp_path / "nowhere")
    assert str(tmp_path / "nowhere") in _one_line(exc)
    with pytest.raises(RootError) as exc:
        load_dataset(tmp_path / "nowhere")
    assert "no such folder" in _one_line(exc)


def test_no_copy_anywhere_says_how_to_get_dnia(monkeypatch) -> None:
    monkeypatch.delenv("DNIA_DATA_DIR", raising=False)
    with pytest.raises(RootError) as exc:
        load_dataset("dnia")
    text = _one_line(exc)
    for needle in (
        "dnia download",
        "data_dir",
        "DNIA_DATA_DIR",
        str(download_dir()),
        "dnia-sample",
    ):
        assert needle in text


def test_env_var_pointing_nowhere_is_reported(tmp_path: Path, monkeypatch) -> None:
    monkeypatch.setenv("DNIA_DATA_DIR", str(tmp_path / "gone"))
    with pytest.raises(RootError) as exc:
        load_dataset("dnia")
    assert "DNIA_DATA_DIR" in _one_line(exc)


def test_broken_annotation_names_file_row_and_field(tmp_path: Path) -> None:
    root = _root(tmp_path)
    (root / "annotation.csv").write_bytes(
        annotation_csv([row("LU_001"), row("VU_001", annotation="G")])
    )
    with pytest.raises(AnnotationError) as exc:
        load_dataset(root)
    text = _one_line(exc)
    assert str(root / "annotation.csv") in text and "row 3" in text and "annotation" in text


def test_stale_derived_tables_are_refused(tmp_path: Path) -> None:
    root = _root(tmp_path)
    write_derived(root)
    assert load_dataset(root, split="train")["cue_text"][1] is not None
    write_audio(root / "audio" / "VU_001.wav", speech_like(4.0, 16000, seed=42), 16000)
    for name in ("clips", "words", "segments", "frames", "cues", "prompts"):
        with pytest.raises(StaleTableError) as exc:
            load_dataset(root, name)
        text = _one_line(exc)
        assert "VU_001" in text and "precompute-cues" in text
    write_derived(root)  # recomputed: loads again
    assert load_dataset(root, "words", split="train").num_rows > 0


def test_splits_table_for_another_annotation_is_refused(tmp_path: Path) -> None:
    root = _root(tmp_path)
    write_splits(root, {"LU_001": "train"})
    with pytest.raises(StaleTableError) as exc:
        load_dataset(root)
    assert "VU_001" in _one_line(exc) and "dnia split" in str(exc.value)


def test_config_split_and_argument_errors(tmp_path: Path) -> None:
    root = _root(tmp_path)
    with pytest.raises(DniaError) as exc:
        load_dataset(root, "transcripts")
    assert "clips, words, segments, frames, cues, prompts" in _one_line(exc)
    with pytest.raises(DniaError) as exc:
        load_dataset(root, split="test")
    assert "train" in _one_line(exc)
    with pytest.raises(DniaError) as exc:
        load_dataset(root, revision="main")
    assert "revision" in _one_line(exc)
    with pytest.raises(DniaError) as exc:
        load_dataset(root, "words")
    assert "precompute-cues" in _one_line(exc)
    with pytest.raises(DniaError) as exc:
        load_dataset("dnia-sample", data_dir=root)
    _one_line(exc)
    with pytest.raises(DniaError) as exc:
        load_dataset("not-a-dataset")
    assert "dnia-sample" in _one_line(exc)


def test_an_hf_export_folder_is_pointed_to_datasets(tmp_path: Path) -> None:
    folder = tmp_path / "export"
    (folder / "data").mkdir(parents=True)
    (folder / "README.md").write_text("---\n---\n")
    with pytest.raises(RootError) as exc:
        load_dataset("dnia", data_dir=folder)
    assert "datasets.load_dataset" in _one_line(exc)


def test_decode_audio_true_uses_datasets_or_says_why_not(tmp_path: Path) -> None:
    root = _root(tmp_path)
    try:
        from torchcodec.decoders import AudioDecoder  # noqa: F401

        works = True
    except Exception:
        works = False
    if works:
        ds = load_dataset(root, split="train", decode_audio=True)
        assert ds[0]["audio"] is not None
        return
    with pytest.raises(DependencyError) as exc:
        load_dataset(root, decode_audio=True)
    text = _one_line(exc)
    assert "torchcodec" in text and "FFmpeg" in text and "dnia.audio.decode" in text


def test_undecodable_audio_is_loaded_with_a_warning(tmp_path: Path) -> None:
    from dnia.audio import decode
    from dnia.errors import AudioError
    from dnia.loader import DniaWarning

    root = _root(tmp_path)
    data = (root / "audio" / "VU_001.wav").read_bytes()
    (root / "audio" / "VU_001.wav").write_bytes(b"RIFF" + b"\0" * 40 + data[-100:])
    with pytest.warns(DniaWarning, match="VU_001 cannot be decoded"):
        ds = load_dataset(root, split="train")
    row = ds[1]
    assert row["clip_id"] == "VU_001" and row["duration_s"] is None
    with pytest.raises(AudioError) as exc:
        decode(row)
    assert "VU_001.wav" in _one_line(exc)
