"""Fixtures for the normalise tests: synthetic roots with clips of known levels."""

from __future__ import annotations

import hashlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np
import pytest

from tests.synth import annotation_csv, row, speech_like, write_audio


def sha(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def tree_bytes(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` (relative path -> bytes)."""
    return {
        str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()
    }


def build_root(
    base: Path,
    clips: Mapping[str, tuple[np.ndarray, int, str] | bytes],
    *,
    extra_rows: tuple[str, ...] = (),
) -> Path:
    """A root whose annotation names every clip (plus ``extra_rows`` without audio).

    ``clips`` maps an audio name to ``(samples, sample_rate, subtype)`` or to
    raw bytes written as they are.
    """
    names = list(clips) + [f"{cid}.wav" for cid in extra_rows]
    rows = [row(Path(n).stem, audio_name=n, type_=Path(n).stem.split("_")[0]) for n in names]
    base.mkdir(parents=True, exist_ok=True)
    (base / "annotation.csv").write_bytes(annotation_csv(rows))
    for name, spec in clips.items():
        path = base / "audio" / name
        if isinstance(spec, bytes):
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(spec)
        else:
            samples, sr, subtype = spec
            write_audio(path, samples, sr, subtype)
    return base


def quiet(seconds: float = 1.0, peak_dbfs: float = -12.0, seed: int = 0) -> np.ndarray:
    return speech_like(seconds, 16000, peak_dbfs=peak_dbfs, seed=seed)


def clipped(seconds: float = 1.0, seed: int = 1) -> np.ndarray:
    """Speech driven 6 dB into full scale: many runs of clipped samples."""
    x = speech_like(seconds, 16000, peak_dbfs=6.0, seed=seed)
    return np.clip(x, -1.0, 32767 / 32768)


@pytest.fixture
def mixed_root(tmp_path: Path) -> Path:
    """Six clips at 16 kHz: quiet PCM_16, clipped PCM_16, float WAV over full scale,
    FLAC, PCM_24 and one already at the target; plus one row without audio."""
    return build_root(
        tmp_path / "root",
        {
            "LU_001.wav": (quiet(seed=1), 16000, "PCM_16"),
            "LU_002.wav": (clipped(), 16000, "PCM_16"),
            "VU_001.wav": (speech_like(1.0, 16000, peak_dbfs=1.5, seed=3), 16000, "FLOAT"),
            "VU_002.flac": (quiet(peak_dbfs=-6.0, seed=4), 16000, "PCM_16"),
            "VU_003.wav": (quiet(peak_dbfs=-0.5, seed=5), 16000, "PCM_24"),
            "LU_003.wav": (quiet(peak_dbfs=-2.0, seed=6), 16000, "PCM_16"),
        },
        extra_rows=("LU_004",),
    )
