"""``dnia normalise`` on the three real clips of the early release (read only)."""

from __future__ import annotations

from pathlib import Path

from click.testing import CliRunner

from dnia.audio.facts import measure
from dnia.cli import main
from dnia.validate import validate_root
from tests.audio.conftest import sha, tree_bytes


def test_real_clips_normalise_to_minus_2_and_originals_stay(early_release: Path, tmp_path: Path):
    clips = sorted((early_release / "audio").glob("*.wav"))
    assert len(clips) == 3
    before = {p.name: sha(p) for p in clips}
    peaks = {p.name: measure(p).peak_dbfs for p in clips}
    assert all(abs(v - -2.0) > 0.1 for v in peaks.values())  # the release's claim is not met

    out = tmp_path / "new"
    result = CliRunner().invoke(main, ["normalise", str(early_release), "--out", str(out)])
    assert result.exit_code == 0, result.output  # 3 rows without audio are warnings
    for p in clips:
        facts = measure(out / "audio" / p.name)
        assert abs(facts.peak_dbfs - -2.0) <= 0.01, p.name
        assert facts.frames == measure(p).frames and facts.subtype == "PCM_16"
    assert {p.name: sha(p) for p in clips} == before

    report = validate_root(out, jobs=1)
    assert not [f for f in report.findings if f.check == "audio.headroom"]
    assert (out / "annotation.csv").read_bytes() == (early_release / "annotation.csv").read_bytes()

    # Byte-identical when run again from the same source, and a no-op over its own output.
    again = tmp_path / "again"
    assert (
        CliRunner().invoke(main, ["normalise", str(early_release), "--out", str(again)]).exit_code
        == 0
    )
    assert tree_bytes(again) == tree_bytes(out)
    third = tmp_path / "third"
    res = CliRunner().invoke(main, ["normalise", str(out), "--out", str(third), "--jobs", "1"])
    assert res.exit_code == 0, res.output
    assert tree_bytes(third / "audio") == tree_bytes(out / "audio")
    assert "3 unchanged" in res.output
