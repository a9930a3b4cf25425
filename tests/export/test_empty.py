"""Nothing to do is exit 1 with a message, and writes nothing (issue 12, item 11):
``export --format lhotse`` and ``precompute-cues`` of a root without audio."""

from __future__ import annotations

import csv
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner

from dnia import load_dataset
from dnia.cli import main
from dnia.errors import DniaError, NothingToDoError
from dnia.export import export
from dnia.paths import sample_root
from dnia.sources import read_annotation


def cli(*args: str | Path):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture
def no_audio_root(tmp_path: Path) -> Path:
    """The sample's annotation (10 clips) and no audio at all."""
    root = tmp_path / "release"
    root.mkdir()
    shutil.copy(sample_root() / "annotation.csv", root / "annotation.csv")
    return root


def tree(folder: Path) -> list[str]:
    return sorted(str(p.relative_to(folder)) for p in folder.rglob("*"))


def test_lhotse_export_of_a_root_without_audio_exits_1_and_writes_nothing(
    no_audio_root: Path, tmp_path: Path
) -> None:
    out = tmp_path / "manifests"
    res = cli("export", no_audio_root, "--format", "lhotse", "--out", out)
    assert res.exit_code == 1, res.output
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith(f"dnia: error: {no_audio_root / 'audio'}: nothing to export: ")
    assert "no clip has audio (none of the 10 clips of" in line
    assert not out.exists()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["release"]  # no staging folder left
    assert tree(no_audio_root) == ["annotation.csv"]


def test_lhotse_export_without_audio_leaves_an_earlier_export_alone(
    no_audio_root: Path, tmp_path: Path
) -> None:
    """With --force over an earlier export of the clips, the earlier manifests stay."""
    out = tmp_path / "manifests"
    with_audio = tmp_path / "with-audio"
    shutil.copytree(sample_root(), with_audio)
    assert export(with_audio, "lhotse", out).counts["recordings/train"] == 10
    before = {p: p.read_bytes() for p in out.rglob("*") if p.is_file()}
    with pytest.raises(NothingToDoError):
        export(no_audio_root, "lhotse", out, force=True)
    assert {p: p.read_bytes() for p in out.rglob("*") if p.is_file()} == before


def test_lhotse_export_with_some_audio_still_writes(no_audio_root: Path, tmp_path: Path) -> None:
    (no_audio_root / "audio").mkdir()
    shutil.copy(sample_root() / "audio" / "LU_003.wav", no_audio_root / "audio")
    result = export(no_audio_root, "lhotse", tmp_path / "out")
    assert result.counts == {"recordings/train": 1, "supervisions/train": 1}
    assert "9 clips without audio are left out of the manifests" in result.notes


def test_precompute_cues_of_a_root_without_audio_exits_1_and_writes_no_table(
    no_audio_root: Path,
) -> None:
    res = cli("precompute-cues", no_audio_root, "--aligner", "pocketsphinx", "-j", "1")
    assert res.exit_code == 1, res.output
    line = res.stderr.strip().splitlines()[-1]
    assert line.startswith(f"dnia: error: {no_audio_root / 'audio'}: nothing to compute: ")
    assert "none of the 10 clips of" in line and "no table was written" in line
    assert "skipped" not in res.stderr  # one line, not one per clip
    assert tree(no_audio_root) == ["annotation.csv"]
    # The derived configs keep saying that they were never computed.
    with pytest.raises(DniaError, match=r"words\.parquet not found: .*dnia precompute-cues"):
        load_dataset(no_audio_root, "words")


def test_precompute_cues_with_only_unreadable_audio_is_a_failure_not_nothing_to_do(
    no_audio_root: Path,
) -> None:
    (no_audio_root / "audio").mkdir()
    (no_audio_root / "audio" / "LU_001.wav").write_bytes(b"")
    res = cli("precompute-cues", no_audio_root, "--aligner", "pocketsphinx", "-j", "1")
    assert res.exit_code == 1, res.output
    assert "nothing to compute" not in res.output
    assert "LU_001" in res.stderr and "1 failed" in res.stdout


def test_precompute_cues_keeps_earlier_rows_when_the_audio_is_gone(tmp_path: Path) -> None:
    """Not nothing to do: rows computed earlier are kept and new thresholds apply to them."""
    pytest.importorskip("pocketsphinx", reason="pocketsphinx is not installed (dnia[asr])")
    root = tmp_path / "two"
    (root / "audio").mkdir(parents=True)
    with (sample_root() / "annotation.csv").open(newline="", encoding="utf-8") as fh:
        header, *rows = list(csv.reader(fh))
    with (root / "annotation.csv").open("w", newline="", encoding="utf-8") as fh:
        csv.writer(fh).writerows([header, *rows[:2]])
    records = read_annotation(root / "annotation.csv")
    assert [r.clip_id for r in records] == ["LU_001", "LU_002"]
    for r in records:
        shutil.copy(sample_root() / "audio" / r.audio_name, root / "audio")
    first = cli("precompute-cues", root, "--aligner", "pocketsphinx", "-j", "1")
    assert first.exit_code == 0, first.output
    shutil.rmtree(root / "audio")
    again = cli(
        "precompute-cues", root, "--aligner", "pocketsphinx", "-j", "1", "--pitch-threshold", "500"
    )
    assert again.exit_code == 0, again.output
    assert "2 kept without audio" in again.stdout
    assert load_dataset(root, "cues", split="train").num_rows == 2
