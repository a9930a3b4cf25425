"""The real release files through ``load_dataset``: the full annotation and the early clips."""

from __future__ import annotations

import io
import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import soundfile as sf

from dnia import load_dataset
from dnia.audio import decode
from dnia.fsutil import sha256_file
from dnia.loader import MissingAudioWarning, MissingDerivedWarning

# pytest.warns below still sees these; the filter only keeps the report quiet.
pytestmark = pytest.mark.filterwarnings("ignore::dnia.loader.DniaWarning")

#: The paper's Table "Human Choices Distribution" (appendix, DNIA dataset details).
PAPER_CHOICES = {
    "LU": {"A": 40, "B": 90, "C": 52, "D": 53, "E": 50},
    "VU": {"A": 26, "B": 64, "C": 43, "D": 43, "E": 39},
}


def test_full_annotation_has_the_papers_counts(shared_dnia: Path) -> None:
    # The shared folder holds the annotation but no audio/: clips load, audio null, warned.
    with pytest.warns(MissingAudioWarning, match="no audio for 500 of 500 clips"):
        ds = load_dataset("dnia", data_dir=shared_dnia)
    assert list(ds) == ["train"]
    train = ds["train"]
    assert train.num_rows == 500
    names = train.features["uncertainty"].names
    assert names == ["LU", "VU"]
    kinds = [names[i] for i in train["uncertainty"]]
    assert Counter(kinds) == {"LU": 285, "VU": 215}
    for kind, expected in PAPER_CHOICES.items():
        got = Counter(a for a, k in zip(train["answer"], kinds) if k == kind)
        assert dict(got) == expected, kind
    assert Counter(train["answer"]) == {"A": 66, "B": 154, "C": 95, "D": 96, "E": 89}
    for dist, label, answer in zip(train["label_distribution"], train["label"], train["answer"]):
        assert len(dist) == 5 and min(dist) > 0
        assert math.isclose(sum(dist), 1.0, abs_tol=1e-12)
        assert max(range(5), key=dist.__getitem__) == label == "ABCDE".index(answer)
    assert all(len(c) == 5 for c in train["choices"])
    assert set(train["audio"]) == {None}
    assert set(train["split"]) == {None}
    assert "cue_text" not in train.column_names


def test_early_release_audio_paths_decode_without_downmix(early_copy: Path) -> None:
    with pytest.warns(MissingAudioWarning, match="no audio for 3 of 6 clips"):
        ds = load_dataset(early_copy, split="train")
    assert ds.num_rows == 6
    with_audio = [row for row in ds if row["audio"] is not None]
    assert sorted(r["clip_id"] for r in with_audio) == ["LU_001", "LU_003", "VU_003"]
    for row in with_audio:
        path = Path(row["audio"]["path"])
        assert path == (early_copy / "audio" / row["audio_name"]).resolve()
        assert row["audio"]["bytes"] is None
        assert row["audio_sha256"] == sha256_file(path)
        out = decode(row)
        ref, sr = sf.read(str(path), dtype="float32")
        assert out["sampling_rate"] == sr == row["sample_rate"] == 48000
        assert out["array"].dtype == np.float32
        np.testing.assert_array_equal(out["array"], ref)
        assert row["duration_s"] == pytest.approx(len(ref) / sr)


def test_embed_audio_stores_the_files_bytes(early_copy: Path) -> None:
    with pytest.warns(MissingAudioWarning):
        ds = load_dataset(early_copy, split="train", embed_audio=True)
    for row in ds:
        if row["audio"] is None:
            continue
        data = (early_copy / "audio" / row["audio_name"]).read_bytes()
        assert row["audio"]["bytes"] == data
        assert row["audio"]["path"] == row["audio_name"]
        samples, _ = sf.read(io.BytesIO(row["audio"]["bytes"]), dtype="float32")
        np.testing.assert_array_equal(decode(row)["array"], samples)


def test_no_derived_tables_says_how_to_compute_them(early_copy: Path) -> None:
    with pytest.warns(MissingDerivedWarning, match="dnia precompute-cues"):
        ds = load_dataset(early_copy)
    assert "cue_text" not in ds["train"].column_names


def test_loading_and_decoding_need_no_torch(early_copy: Path, tmp_path: Path) -> None:
    import os
    import subprocess
    import sys

    code = (
        "import sys, warnings; warnings.simplefilter('ignore')\n"
        "from dnia import load_dataset\nfrom dnia.audio import decode\n"
        f"ds = load_dataset({str(early_copy)!r}, split='train')\n"
        "assert decode(ds[0])['array'].size > 0\n"
        "heavy = [m for m in ('torch', 'torchcodec', 'transformers', 'lhotse') if m in sys.modules]\n"
        "print(','.join(heavy))\n"
    )
    env = dict(os.environ, DNIA_CACHE_DIR=str(tmp_path / "cache"))
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == ""
