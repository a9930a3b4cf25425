"""Fixtures of the cue tests: the paper's examples and the embedded sample."""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from tests.cues.paper import PAPER_TEX, PaperExample, examples
from tests.synth import REPO

SAMPLE = REPO / "dnia" / "sample"


@pytest.fixture(scope="session")
def paper_examples() -> list[PaperExample]:
    """The paper's (transcript, cue block) pairs, or skip where the .tex is absent."""
    if not PAPER_TEX.is_file():
        pytest.skip(f"the paper's source is not at {PAPER_TEX} (a fresh clone has none)")
    found = examples(PAPER_TEX)
    assert len(found) == 4, f"expected 4 cue blocks in {PAPER_TEX}, found {len(found)}"
    return found


def _one(found: list[PaperExample], pred) -> PaperExample:
    hits = [e for e in found if pred(e)]
    assert hits, "example not found in the paper"
    return hits[0]


@pytest.fixture(scope="session")
def cafeteria(paper_examples) -> PaperExample:
    """The example of the appendix 'Transcription, Reasoning, and Affective Cue'."""
    return _one(paper_examples, lambda e: "cafeteria" in e.transcript)


@pytest.fixture(scope="session")
def lab_b(paper_examples) -> PaperExample:
    """The lab B example (before the attack)."""
    return _one(paper_examples, lambda e: "lab B" in e.transcript and "probably" in e.transcript)


@pytest.fixture(scope="session")
def lab_b_attacked(paper_examples) -> PaperExample:
    """The lab B example after the adversarial paraphrase."""
    return _one(
        paper_examples, lambda e: "lab B" in e.transcript and "probably" not in e.transcript
    )


@pytest.fixture(scope="session")
def sample_root() -> Path:
    """The embedded sample (read only)."""
    if not (SAMPLE / "annotation.csv").is_file():
        pytest.skip(f"the embedded sample is not at {SAMPLE}")
    return SAMPLE


@pytest.fixture
def early_copy(early_release: Path, tmp_path: Path) -> Path:
    """A writable copy of ../shared/dnia/early (6 rows, 3 clips with audio)."""
    dst = tmp_path / "early"
    shutil.copytree(early_release, dst)
    for p in dst.rglob("*"):
        p.chmod(0o755 if p.is_dir() else 0o644)
    return dst
