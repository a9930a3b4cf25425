"""Fixtures of the ingest tests."""

from __future__ import annotations

from pathlib import Path

import pytest

from tests.synth import annotation_csv, choices_text, row

#: Three clips with different labels; audio names as the release spells them.
ROWS = [
    row("LU_001", annotation="B"),
    row("LU_002", annotation="A", transcription="Um, take the second left, I think."),
    row(
        "VU_003",
        annotation="C",
        transcription="Go past the fountain and turn right.",
        choices=choices_text(
            [
                "Go past the fountain and turn right",
                "Go past the fountain and ask someone",
                "Turn left at the fountain",
                "Go past the fountain, then ask for the exact turn",
                "Ask another person near you for direction",
            ]
        ),
    ),
]
NAMES = [r["audio_name"] for r in ROWS]


@pytest.fixture
def annotation_bytes() -> bytes:
    return annotation_csv(ROWS)


@pytest.fixture
def out(tmp_path: Path) -> Path:
    """Where a test's root goes: ``<tmp>/out/root`` (``out`` does not exist yet)."""
    return tmp_path / "out" / "root"
