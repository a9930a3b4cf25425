"""Human label distributions and the clips table."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from dnia.clips_table import build_clips_table, clips_table
from dnia.errors import AnnotationError
from dnia.labels import EPS, distribution_from_votes, read_votes, smoothed_one_hot
from dnia.schema import CLIPS
from dnia.sources import read_annotation
from tests.synth import annotation_csv, make_root, row


def test_smoothed_one_hot_is_positive_and_sums_to_one() -> None:
    d = smoothed_one_hot(2)
    assert d == [EPS / 4, EPS / 4, 1 - EPS, EPS / 4, EPS / 4]
    assert math.isclose(sum(d), 1.0) and min(d) > 0
    with pytest.raises(ValueError):
        smoothed_one_hot(5)
    with pytest.raises(ValueError):
        smoothed_one_hot(0, eps=0.0)


def test_votes_are_normalised_and_smoothed_only_where_zero() -> None:
    dist, source = distribution_from_votes([4, 4, 4, 4, 4])
    assert dist == [0.2] * 5 and source == "votes"
    dist, source = distribution_from_votes([0, 15, 5, 0, 0])
    assert source == f"votes, smoothed eps={EPS:g}"
    assert math.isclose(sum(dist), 1.0) and min(dist) > 0
    assert dist[0] == dist[3] == dist[4] == pytest.approx(EPS / 3)
    assert dist[1] / dist[2] == pytest.approx(3.0)
    # A unanimous vote gives exactly the smoothed one-hot of its label.
    assert distribution_from_votes([0, 0, 20, 0, 0])[0] == pytest.approx(smoothed_one_hot(2))


def test_read_votes_counts_and_rejects_bad_rows(tmp_path: Path) -> None:
    p = tmp_path / "votes.csv"
    p.write_text("clip_id,annotator,choice\nLU_001,a1,B\nLU_001,a2,b\nLU_001,a3,E\nVU_001,a1,C\n")
    assert read_votes(p) == {"LU_001": [0, 2, 0, 0, 1], "VU_001": [0, 0, 1, 0, 0]}
    p.write_text("clip_id,annotator,choice\nLU_001,a1,B\nLU_001,a1,C\n")
    with pytest.raises(AnnotationError, match=r"row 3 \(LU_001\) field 'annotator'"):
        read_votes(p)
    p.write_text("clip_id,annotator,choice\nLU_001,a1,G\n")
    with pytest.raises(AnnotationError, match="expected one letter A-E"):
        read_votes(p)
    p.write_text("clip,who,pick\n")
    with pytest.raises(AnnotationError, match="missing column"):
        read_votes(p)


def test_clips_table_from_the_full_annotation(shared_dnia: Path) -> None:
    records = read_annotation(shared_dnia / "annotation.csv")
    table = clips_table(records)
    assert table.schema.equals(CLIPS)
    assert table.num_rows == 500
    for dist, label in zip(
        table.column("label_distribution").to_pylist(), table.column("label").to_pylist()
    ):
        assert len(dist) == 5 and min(dist) > 0 and math.isclose(sum(dist), 1.0)
        assert max(range(5), key=dist.__getitem__) == label
    assert set(table.column("label_source").to_pylist()) == {f"majority, smoothed eps={EPS:g}"}
    assert table.column("audio_sha256").null_count == 500


def test_clips_table_with_votes_and_audio(tmp_path: Path) -> None:
    root = make_root(tmp_path / "r", [row("LU_001", annotation="B"), row("VU_001", annotation="C")])
    votes = tmp_path / "votes.csv"
    votes.write_text("clip_id,annotator,choice\nLU_001,a,B\nLU_001,b,B\nLU_001,c,D\n")
    table = build_clips_table(root, votes_path=votes)
    rows = {r["clip_id"]: r for r in table.to_pylist()}
    assert rows["LU_001"]["votes"] == [0, 2, 0, 1, 0]
    assert rows["LU_001"]["label_source"].startswith("votes, smoothed")
    assert rows["VU_001"]["votes"] is None
    assert rows["VU_001"]["label_source"].startswith("majority")
    assert rows["LU_001"]["sample_rate"] == 48000 and rows["LU_001"]["channels"] == 1
    assert rows["LU_001"]["peak_dbfs"] == pytest.approx(-2.0, abs=0.01)
    assert len(rows["LU_001"]["audio_sha256"]) == 64


def test_votes_for_unknown_clip_are_an_error(tmp_path: Path) -> None:
    root = tmp_path / "r"
    root.mkdir()
    (root / "annotation.csv").write_bytes(annotation_csv([row("LU_001")]))
    votes = tmp_path / "votes.csv"
    votes.write_text("clip_id,annotator,choice\nLU_404,a,B\n")
    with pytest.raises(AnnotationError, match="LU_404 are not in the annotation"):
        build_clips_table(root, votes_path=votes)
