"""The release reader: both public layouts, quoting, CRLF/BOM, row-numbered errors."""

from __future__ import annotations

from collections import Counter
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dnia.errors import AnnotationError
from dnia.sources import parse_annotation, parse_annotation_text, parse_choices, read_annotation
from dnia.vocabulary import LETTERS
from tests.synth import EARLY_HEADER, FALLBACK, annotation_csv, choices_text, row

PAPER_LU_VU = {"LU": 285, "VU": 215}
PAPER_LABELS = {"A": 66, "B": 154, "C": 95, "D": 96, "E": 89}
# The paper's Table "Human Choices Distribution", per LU/VU.
PAPER_LABELS_BY_TYPE = {
    "LU": {"A": 40, "B": 90, "C": 52, "D": 53, "E": 50},
    "VU": {"A": 26, "B": 64, "C": 43, "D": 43, "E": 39},
}


def test_full_release_parses_with_the_papers_counts(shared_dnia: Path) -> None:
    ann = parse_annotation(shared_dnia / "annotation.csv")
    assert ann.problems == []
    assert ann.layout == "full"
    assert len(ann.records) == 500
    assert Counter(r.uncertainty for r in ann.records) == PAPER_LU_VU
    assert Counter(r.answer for r in ann.records) == PAPER_LABELS
    for t, expected in PAPER_LABELS_BY_TYPE.items():
        got = Counter(r.answer for r in ann.records if r.uncertainty == t)
        assert got == expected
    for r in ann.records:
        assert len(r.choices) == 5 and all(c.strip() for c in r.choices)
        assert r.clip_id == r.audio_name.rsplit(".", 1)[0]
        assert not r.choices[0].startswith("A:")


def test_early_release_parses_despite_its_quoting(shared_dnia: Path) -> None:
    path = shared_dnia / "early" / "annotation.csv"
    raw = path.read_text(encoding="utf-8")
    assert '"""A:' in raw  # the stray literal quotes are really there
    ann = parse_annotation(path)
    assert ann.problems == []
    assert ann.layout == "early"
    assert [r.clip_id for r in ann.records] == [
        "LU_001",
        "LU_002",
        "LU_003",
        "VU_001",
        "VU_002",
        "VU_003",
    ]
    for r in ann.records:
        assert not r.choices[0].startswith('"') and not r.choices[4].endswith('"')
        assert r.choices[4] == FALLBACK


def test_same_row_in_both_layouts_has_the_same_checksum(tmp_path: Path) -> None:
    rows = [row("LU_001"), row("VU_002", transcription="Go straight and turn left.")]
    full = tmp_path / "full.csv"
    early = tmp_path / "early.csv"
    full.write_bytes(annotation_csv(rows))
    early.write_bytes(annotation_csv(rows, EARLY_HEADER, crlf=True, bom=True))
    a, b = read_annotation(full), read_annotation(early)
    assert [r.content_sha256() for r in a] == [r.content_sha256() for r in b]
    assert a == b


def test_crlf_and_bom_are_accepted(tmp_path: Path) -> None:
    p = tmp_path / "a.csv"
    p.write_bytes(annotation_csv([row("LU_001"), row("LU_002")], crlf=True, bom=True))
    records = read_annotation(p)
    assert [r.clip_id for r in records] == ["LU_001", "LU_002"]
    assert records[0].choices[4] == FALLBACK
    assert all("\r" not in c for r in records for c in r.choices)


def test_columns_are_found_by_name_not_position(tmp_path: Path) -> None:
    header = ("annotation", "choices", "Transcription ", "TYPE", "audio_name", "speaker")
    r0 = row("VU_007")
    renamed = {
        "Transcription ": r0["transcription"],
        "TYPE": r0["type"],
        "speaker": "s3",
        **{k: r0[k] for k in ("annotation", "choices", "audio_name")},
    }
    p = tmp_path / "a.csv"
    p.write_bytes(annotation_csv([renamed], header))
    (r,) = read_annotation(p)
    assert (r.clip_id, r.uncertainty, r.answer) == ("VU_007", "VU", "B")
    assert r.extra == {"speaker": "s3"}


def test_malformed_row_error_names_file_row_and_field(tmp_path: Path) -> None:
    p = tmp_path / "a.csv"
    four = "\n".join(choices_text().splitlines()[:4])
    p.write_bytes(annotation_csv([row("LU_001"), row("LU_002", choices=four)]))
    with pytest.raises(AnnotationError) as exc:
        read_annotation(p)
    msg = str(exc.value)
    assert str(p) in msg and "row 3" in msg and "'choices'" in msg and "LU_002" in msg
    assert "expected five options" in msg
    assert "\n" not in msg
    assert exc.value.row == 3 and exc.value.field == "choices"


def test_rows_are_numbered_like_a_spreadsheet_across_multiline_fields(tmp_path: Path) -> None:
    p = tmp_path / "a.csv"
    rows = [row("LU_001"), row("LU_002"), row("LU_003", annotation="Z")]
    p.write_bytes(annotation_csv(rows))
    ann = parse_annotation(p)
    assert [r.row for r in ann.records] == [2, 3]
    (problem,) = ann.problems
    assert problem.row == 4 and problem.field == "annotation"


def test_missing_columns_are_reported_with_what_was_found(tmp_path: Path) -> None:
    p = tmp_path / "a.csv"
    p.write_bytes(b"file,kind,text,options,label\nLU_001.wav,LU,x,y,A\n")
    ann = parse_annotation(p)
    assert ann.records == []
    (problem,) = ann.problems
    assert "missing column(s) audio_name, type, transcription, choices, annotation" in str(problem)
    assert "found file, kind, text, options, label" in str(problem)


def test_non_utf8_bytes_are_reported_with_their_line(tmp_path: Path) -> None:
    p = tmp_path / "a.csv"
    data = annotation_csv([row("LU_001"), row("LU_002")])
    data = data.replace(b"maybe", b"m\xe4ybe", 1)
    p.write_bytes(data)
    ann = parse_annotation(p)
    assert any("not UTF-8" in p.message and "line 2" in p.message for p in ann.problems)


def test_empty_file_is_a_problem_not_a_crash(tmp_path: Path) -> None:
    p = tmp_path / "a.csv"
    p.write_bytes(b"")
    ann = parse_annotation(p)
    assert ann.records == [] and "empty" in ann.problems[0].message


def test_parse_choices_accepts_the_release_forms() -> None:
    text = choices_text()
    assert parse_choices(text)[4] == FALLBACK
    assert parse_choices(f'"{text}"') == parse_choices(text)  # stray literal quotes
    assert parse_choices(text.replace("\n", "\r\n")) == parse_choices(text)
    alt = text.replace("A:", "A)").replace("B:", "B.")
    assert parse_choices(alt) == parse_choices(text)


@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("", "found none"),
        ("A: x\nB: y\nC: z\nD: w", "found 4 (A, B, C, D)"),
        ("A: x\nB: y\nD: z\nC: w\nE: v", "in order"),
        ("A: x\nB: \nC: z\nD: w\nE: v", "option B is empty"),
        ("preamble\nA: x\nB: y\nC: z\nD: w\nE: v", "start with option 'A"),
        ("A: x\nB: y\nC: z\nD: w\nE: v\nF: u", "found 6 (A, B, C, D, E, F)"),
    ],
)
def test_parse_choices_rejects_with_a_reason(text: str, expected: str) -> None:
    with pytest.raises(ValueError) as exc:
        parse_choices(text)
    assert expected in str(exc.value)


_text = st.text(st.characters(blacklist_categories=("Cs",)), max_size=200)


@settings(max_examples=300, suppress_health_check=[HealthCheck.too_slow])
@given(_text)
def test_choices_parser_gives_five_options_or_a_clean_error(text: str) -> None:
    try:
        options = parse_choices(text)
    except ValueError as exc:
        assert str(exc)
    else:
        assert len(options) == 5 and all(o.strip() for o in options)


_cell = st.one_of(
    _text,
    st.sampled_from(
        ["LU", "VU", "A", "E", "LU_001.wav", choices_text(), '"' + choices_text() + '"']
    ),
)


@settings(max_examples=200, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.lists(st.lists(_cell, min_size=0, max_size=7), max_size=6),
    st.permutations(["audio_name", "type", "transcription", "choices", "annotation"]),
    st.booleans(),
)
def test_csv_reader_gives_records_or_clean_problems(
    rows: list[list[str]], header: list[str], crlf: bool
) -> None:
    import csv
    import io

    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\r\n" if crlf else "\n")
    w.writerow(header)
    for r in rows:
        w.writerow(r)
    ann = parse_annotation_text(buf.getvalue(), "fuzz.csv")
    for rec in ann.records:
        assert rec.uncertainty in ("LU", "VU") and rec.answer in LETTERS
        assert len(rec.choices) == 5
    for p in ann.problems:
        assert str(p).startswith("fuzz.csv") and "\n" not in p.message


@settings(max_examples=200)
@given(st.binary(max_size=400))
def test_reader_never_crashes_on_arbitrary_bytes(data: bytes) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as d:
        p = Path(d) / "a.csv"
        p.write_bytes(data)
        ann = parse_annotation(p)
        assert isinstance(ann.records, list) and isinstance(ann.problems, list)
