"""Test inputs with known properties: annotation rows, DNIA roots, synthetic audio.

Nothing here comes from the DNIA release; the real files are read from
``../shared/dnia`` by the tests that need them (see :data:`SHARED_DNIA`).
"""

from __future__ import annotations

import csv
import importlib.util
import io
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

REPO = Path(__file__).resolve().parent.parent


def load_script(name: str) -> Any:
    """``scripts/<name>.py`` of the repository as a module (executed once per call)."""
    spec = importlib.util.spec_from_file_location(name, REPO / "scripts" / f"{name}.py")
    assert spec is not None and spec.loader is not None, name
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


#: The real release files (never copied into the repository).
SHARED_DNIA = REPO.parent / "shared" / "dnia"

FALLBACK = "Ask another person near you for direction"
FULL_HEADER = ("audio_name", "type", "transcription", "choices", "annotation")
EARLY_HEADER = ("audio_name", "transcription", "type", "choices", "annotation")


def choices_text(options: Sequence[str] | None = None) -> str:
    """A ``choices`` field: five options A-E, one per line."""
    options = options or [
        "Go straight and turn left at the library",
        "Go straight and ask other people for further instruction",
        "Go straight and turn right at the library",
        "Go straight, at the library ask another person for detailed guidance",
        FALLBACK,
    ]
    return "\n".join(f"{letter}: {text}" for letter, text in zip("ABCDE", options))


def row(
    clip_id: str = "LU_001",
    *,
    type_: str | None = None,
    transcription: str = "Go straight and maybe turn left at the library.",
    choices: str | None = None,
    annotation: str = "B",
    audio_name: str | None = None,
) -> dict[str, str]:
    """One annotation row as a dict of the release's columns."""
    return {
        "audio_name": audio_name if audio_name is not None else f"{clip_id}.wav",
        "type": type_ if type_ is not None else clip_id.split("_")[0],
        "transcription": transcription,
        "choices": choices if choices is not None else choices_text(),
        "annotation": annotation,
    }


def annotation_csv(
    rows: Iterable[Mapping[str, str]],
    header: Sequence[str] = FULL_HEADER,
    *,
    crlf: bool = False,
    bom: bool = False,
) -> bytes:
    """Annotation CSV bytes with ``header`` (columns by name from each row)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n" if crlf else "\n")
    w.writerow(header)
    for r in rows:
        w.writerow([r.get(h, "") for h in header])
    data = buf.getvalue().encode("utf-8")
    return (b"\xef\xbb\xbf" + data) if bom else data


def speech_like(
    seconds: float = 12.0,
    sr: int = 48000,
    *,
    peak_dbfs: float = -1.0,
    f0: float = 140.0,
    seed: int = 0,
) -> np.ndarray:
    """A voiced, syllable-modulated harmonic signal normalised to ``peak_dbfs`` (float64, mono)."""
    rng = np.random.default_rng(seed)
    t = np.arange(int(seconds * sr)) / sr
    vibrato = 1 + 0.03 * np.sin(2 * np.pi * 0.7 * t)
    phase = 2 * np.pi * np.cumsum(f0 * vibrato) / sr
    x = sum(np.sin(k * phase) / k for k in range(1, 6))
    envelope = 0.55 + 0.45 * np.sin(2 * np.pi * 3.0 * t + rng.uniform(0, np.pi)) ** 2
    x = x * envelope + 0.002 * rng.standard_normal(t.size)
    return x / np.max(np.abs(x)) * 10 ** (peak_dbfs / 20)


def write_audio(
    path: Path,
    samples: np.ndarray,
    sr: int = 48000,
    subtype: str = "PCM_16",
    format: str | None = None,
) -> Path:
    """Write samples with soundfile (WAV unless the suffix or ``format`` says otherwise)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    sf.write(str(path), samples, sr, subtype=subtype, format=format)
    return path


def make_root(
    base: Path,
    rows: Sequence[Mapping[str, str]],
    *,
    audio: Mapping[str, np.ndarray] | None = None,
    sr: int = 48000,
    subtype: str = "PCM_16",
    header: Sequence[str] = FULL_HEADER,
) -> Path:
    """A DNIA root at ``base``: ``annotation.csv`` from ``rows`` and ``audio/<name>`` files.

    ``audio`` maps audio names to samples; by default every row gets a 12 s
    speech-like clip peaking at -2.0 dBFS (so it validates clean).
    """
    base.mkdir(parents=True, exist_ok=True)
    (base / "annotation.csv").write_bytes(annotation_csv(rows, header))
    if audio is None:
        audio = {
            r["audio_name"]: speech_like(12.0, sr, peak_dbfs=-2.0, seed=i)
            for i, r in enumerate(rows)
        }
    for name, samples in audio.items():
        write_audio(base / "audio" / name, samples, sr, subtype)
    return base
