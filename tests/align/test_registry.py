"""A new aligner is one class and one line of ``ALIGNER_TABLE``: ``--aligner`` runs it end to end."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from click.testing import CliRunner

from dnia.align import ALIGNER_TABLE, AlignedWord, Aligner, AlignerEntry, Alignment, get_aligner
from dnia.align.base import release_words
from dnia.align.registry import aligner_choices, aligner_help, forget_aligners
from dnia.cli import main
from dnia.sources import read_annotation
from dnia.store import read_table
from tests.synth import REPO

SAMPLE = REPO / "dnia" / "sample"


def script_times(n_words: int, duration_s: float) -> list[tuple[float, float]]:
    """The scripted word spans: the clip cut into ``n_words`` equal slots, 80% of each spoken."""
    slot = duration_s / n_words
    return [(round(i * slot, 3), round((i + 0.8) * slot, 3)) for i in range(n_words)]


class ScriptAligner(Aligner):
    """Times every release word by :func:`script_times`, without listening."""

    name = "scripted"

    def __init__(self, gap: float = 0.2) -> None:
        self.gap = gap

    def align(self, audio: np.ndarray, sample_rate: int, text: str) -> Alignment:
        words = release_words(text)
        duration = audio.size / sample_rate
        spans = script_times(len(words), duration) if words else []
        return Alignment(
            [AlignedWord(w, s, e, 1.0) for w, (s, e) in zip(words, spans)],
            backend=self.name,
            model="script",
            backend_version="1",
            duration_s=duration,
        )

    def provenance(self) -> dict:
        return {"backend": self.name, "model": "script", "parameters": {"gap": self.gap}}


@pytest.fixture
def scripted(monkeypatch):
    """``scripted`` in the table for this test only."""
    monkeypatch.setitem(
        ALIGNER_TABLE,
        "scripted",
        AlignerEntry(f"{__name__}:ScriptAligner", ("gap",), help="times words by a script"),
    )
    yield "scripted"
    forget_aligners()


def test_a_registered_aligner_is_made_and_listed(scripted):
    aligner = get_aligner(scripted, gap=None)
    assert isinstance(aligner, ScriptAligner) and aligner.gap == 0.2
    assert aligner_choices()[0] == "faster-whisper" and scripted in aligner_choices()
    assert "scripted times words by a script" in aligner_help()


def test_precompute_cues_runs_a_registered_aligner(scripted, tmp_path):
    root = tmp_path / "sample"
    shutil.copytree(SAMPLE, root)
    res = CliRunner().invoke(main, ["precompute-cues", str(root), "--aligner", scripted, "-j", "1"])
    assert res.exit_code == 0, res.output
    words, prov = read_table(root / "derived" / "words.parquet", "words")
    assert prov["backend"] == "scripted"
    assert prov["cue_stage"]["align"] == {"aligner": "scripted"}
    by_clip: dict[str, list[dict]] = {}
    for r in words.to_pylist():
        by_clip.setdefault(r["clip_id"], []).append(r)
    records = read_annotation(root / "annotation.csv")
    assert sorted(by_clip) == sorted(r.clip_id for r in records) and len(by_clip) == 10
    for rec in records:
        rows = sorted(by_clip[rec.clip_id], key=lambda r: r["word_index"])
        assert [r["word"] for r in rows] == release_words(rec.transcription)
        spans = script_times(len(rows), prov["durations_s"][rec.clip_id])
        got = [t for r in rows for t in (r["start"], r["end"])]
        assert got == pytest.approx([t for span in spans for t in span])
        assert {r["status"] for r in rows} == {"aligned"}
    segments, seg_prov = read_table(root / "derived" / "segments.parquet", "segments")
    assert seg_prov["aligner"]["backend"] == "scripted"
    assert {r["timing"] for r in segments.to_pylist()} == {"aligned"}
    cues = read_table(root / "derived" / "cues.parquet", "cues")[0].to_pylist()
    assert len(cues) == 10 and all("Duration" in c["cue_text"] for c in cues)


def _help(*args: str) -> str:
    res = CliRunner().invoke(main, [*args, "--help"])
    assert res.exit_code == 0, res.output
    return " ".join(res.output.split())  # the text as read, whatever the wrapping


def test_the_help_follows_the_table_when_it_is_shown(scripted, monkeypatch):
    assert "scripted times words by a script" in _help("precompute-cues")
    monkeypatch.delitem(ALIGNER_TABLE, scripted)
    assert "scripted" not in _help("precompute-cues")
