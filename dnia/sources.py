"""Read the DNIA release annotation in any public layout into clip records.

Two layouts are public:

* the full release: ``audio_name,type,transcription,choices,annotation``;
* the early release: ``audio_name,transcription,type,choices,annotation``,
  where some ``choices`` fields are wrapped in a stray pair of literal double
  quotes (``"A: ...\\nE: ..."`` inside the CSV quoting).

Columns are found by name (case and surrounding spaces ignored), never by
position.  CRLF line ends and a UTF-8 byte order mark are accepted.

Rows are numbered as a spreadsheet numbers them: the header is row 1, the first
clip is row 2, and a quoted field spanning several lines stays one row.  Every
problem names the file, that row number, the field and what was expected.

A field of any length is read (Python's ``csv`` stops at 128 KiB by default,
which would end the parsing of every later row); one longer than
:data:`MAX_FIELD_CHARS` is reported as a problem of its row, since no real
transcription or option list is that long.  The strict readers
(:meth:`Annotation.strict_records`, :func:`read_annotation`) also refuse an
annotation without clips and one where two rows name the same clip id.

The module is over 500 lines because both layouts, the choice parser and every
row check are one reader: each problem they report names the same file and row.
"""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import re
from collections.abc import Callable, Iterable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import cast

from dnia.errors import AnnotationError
from dnia.vocabulary import LETTERS, UNCERTAINTY_TYPES, Letter, Uncertainty

#: The column names of the release annotation, as the reader looks them up.
REQUIRED_COLUMNS: tuple[str, ...] = ("audio_name", "type", "transcription", "choices", "annotation")

#: The longest field accepted, in characters (Python csv's default limit, 128 KiB).
#: The release's longest field has under 2,000 characters.
MAX_FIELD_CHARS = 131072

#: The release's fallback option E (the paper: 'Ask another person near you for direction').
FALLBACK_OPTION = "Ask another person near you for direction"

# An option marker at a line start: a capital letter (or a-e) and ':', ')' or '.'.
# Any capital counts so that a sixth option 'F: ...' is an error, not glued to E.
_OPTION_MARK = re.compile(r"^\s*([A-Za-e])\s*[:.)]\s?", re.MULTILINE)


@dataclass(frozen=True)
class ClipRecord:
    """One clip of the annotation.

    Attributes
    ----------
    clip_id:
        The audio file name without its extension (``LU_001``).
    audio_name:
        The file name as the annotation gives it (``LU_001.wav``).
    uncertainty:
        ``"LU"`` (language uncertainty) or ``"VU"`` (vocal-tone uncertainty);
        None on a clip of new recordings whose type nobody has filled in yet.
    transcription:
        The release transcription (what the paper's prompts use); ``""`` on a
        clip of new recordings not transcribed yet.
    choices:
        The five next-step options, A to E, without their letter prefixes;
        ``()`` on a clip of new recordings whose options are not generated yet.
    answer:
        The human-chosen letter, ``"A"`` .. ``"E"``; None on a clip of new
        recordings without a label (its votes may give one).
    row:
        The spreadsheet row number in the annotation file (header = 1).
    extra:
        Any further columns of the user's copy (a speaker id, say), by name.
    """

    clip_id: str
    audio_name: str
    uncertainty: Uncertainty | None
    transcription: str
    choices: tuple[str, ...]
    answer: Letter | None
    row: int
    extra: dict[str, str] = field(default_factory=dict, compare=False)

    @property
    def label(self) -> int | None:
        """The answer as an index 0-4 (A=0); None without a label."""
        return None if self.answer is None else LETTERS.index(self.answer)

    @property
    def missing(self) -> tuple[str, ...]:
        """What the clip lacks, of ``transcription``, ``choices``, ``type``, ``label``.

        Empty for every clip of a release; a clip of new recordings
        (``dnia ingest --recordings``) starts with all four.
        """
        lacks = (
            ("transcription", not self.transcription),
            ("choices", not self.choices),
            ("type", self.uncertainty is None),
            ("label", self.answer is None),
        )
        return tuple(name for name, lacking in lacks if lacking)

    def content_sha256(self) -> str:
        """A checksum of the row's content, independent of layout and line ends.

        It hashes ``audio_name``, ``type``, ``transcription``, the five options
        and the answer, joined with unit separators (U+001F) and options with
        record separators (U+001E), as UTF-8.  Two copies of the same row in
        the full and the early layout, or with CRLF and a BOM, hash alike.
        """
        parts = [
            self.audio_name,
            self.uncertainty or "",
            self.transcription,
            "\x1e".join(self.choices),
            self.answer or "",
        ]
        return hashlib.sha256("\x1f".join(parts).encode("utf-8")).hexdigest()


@dataclass(frozen=True)
class RowProblem:
    """A malformed row or field: what the reader could not accept, and why."""

    file: str
    row: int | None
    field: str | None
    message: str
    clip_id: str | None = None
    #: The ``dnia validate`` check name where the field alone does not say it.
    check: str | None = None

    def __str__(self) -> str:
        where = self.file
        if self.row is not None:
            where += f" row {self.row}"
        if self.clip_id:
            where += f" ({self.clip_id})"
        if self.field:
            where += f" field '{self.field}'"
        return f"{where}: {self.message}"


@dataclass
class Annotation:
    """The result of reading an annotation file.

    ``records`` holds every row that parsed; ``problems`` every row or field
    that did not.  ``columns`` is the header as found; ``layout`` is
    ``"full"``, ``"early"`` or ``"other"`` (same columns, another order).
    """

    path: Path
    records: list[ClipRecord]
    problems: list[RowProblem]
    columns: list[str]
    layout: str

    def raise_for_problems(self) -> None:
        """Raise :class:`AnnotationError` for the first problem, if any."""
        if self.problems:
            p = self.problems[0]
            more = (
                f" (and {len(self.problems) - 1} more problems)" if len(self.problems) > 1 else ""
            )
            raise AnnotationError(f"{p}{more}", file=p.file, row=p.row, field=p.field)

    def strict_records(self) -> list[ClipRecord]:
        """The records, when every row parsed, there is one at least and ids are unique.

        Raises
        ------
        AnnotationError
            For the first problem (see :meth:`raise_for_problems`); for an
            annotation with a header and no clip rows; for a clip id that two
            rows use, naming the id and both row numbers.
        """
        self.raise_for_problems()
        file = str(self.path)
        if not self.records:
            raise AnnotationError(
                f"{file}: no clips; expected one row per clip after the header", file=file
            )
        dups = duplicate_problems(self.records, file)
        if dups:
            p = dups[0]
            more = f" (and {len(dups) - 1} more duplicates)" if len(dups) > 1 else ""
            raise AnnotationError(f"{p}{more}", file=file, row=p.row, field=p.field)
        return self.records


def duplicate_problems(records: Iterable[ClipRecord], file: str) -> list[RowProblem]:
    """One problem per row whose clip id an earlier row already uses.

    The clip id is the audio name without its extension, so ``LU_001.wav``
    and ``LU_001.flac`` collide too.  Each message names the id and both
    row numbers.
    """
    first: dict[str, int] = {}
    out = []
    for r in records:
        if r.clip_id in first:
            out.append(
                RowProblem(
                    file,
                    r.row,
                    "audio_name",
                    f"clip id {r.clip_id} already used in row {first[r.clip_id]}; "
                    "expected unique clip ids",
                    r.clip_id,
                    check="annotation.duplicate_id",
                )
            )
        else:
            first[r.clip_id] = r.row
    return out


@contextlib.contextmanager
def _field_limit(chars: int) -> Iterator[None]:
    """Let the csv module read fields of up to ``chars`` characters, then restore its limit."""
    old = csv.field_size_limit()
    csv.field_size_limit(max(old, chars))
    try:
        yield
    finally:
        csv.field_size_limit(old)


def parse_choices(text: str) -> tuple[str, ...]:
    """Split a ``choices`` field into exactly five options A-E.

    Parameters
    ----------
    text:
        The field as the CSV reader returns it: one option per line, each
        starting with its letter and a colon (``A: Go straight ...``).  A
        stray pair of literal double quotes around the whole field (the early
        release) is removed first.  ``A)`` and ``A.`` are accepted as markers.

    Returns
    -------
    tuple of str
        The five option texts without their ``A:`` markers, in order A..E.

    Raises
    ------
    ValueError
        With a message saying what was expected and what was found.
    """
    if not isinstance(text, str):
        raise ValueError(f"expected text with five options A-E, got {type(text).__name__}")
    body = text.strip()
    if len(body) >= 2 and body[0] == '"' and body[-1] == '"':
        body = body[1:-1].strip()
    marks = list(_OPTION_MARK.finditer(body))
    if not marks:
        raise ValueError("expected five options 'A: ...' to 'E: ...', one per line; found none")
    if body[: marks[0].start()].strip():
        raise ValueError("expected the field to start with option 'A: ...'")
    letters = [m.group(1).upper() for m in marks]
    if letters != list(LETTERS):
        found = ", ".join(letters)
        raise ValueError(
            f"expected five options A, B, C, D, E in order; found {len(letters)} ({found})"
        )
    options = []
    for i, m in enumerate(marks):
        end = marks[i + 1].start() if i + 1 < len(marks) else len(body)
        option = " ".join(body[m.end() : end].split())
        if not option:
            raise ValueError(f"option {letters[i]} is empty")
        options.append(option)
    return tuple(options)


def _normalise_header(name: str) -> str:
    return name.strip().lstrip("\ufeff").strip().lower()


def _layout(columns: Sequence[str]) -> str:
    names = [_normalise_header(c) for c in columns]
    if names[:5] == ["audio_name", "type", "transcription", "choices", "annotation"]:
        return "full"
    if names[:5] == ["audio_name", "transcription", "type", "choices", "annotation"]:
        return "early"
    return "other"


def _decode(data: bytes, file: str) -> tuple[str, list[RowProblem]]:
    """Decode UTF-8 (BOM tolerated); on bad bytes report the line and decode what is valid."""
    try:
        return data.decode("utf-8-sig"), []
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        problem = RowProblem(
            file,
            None,
            None,
            f"line {line}: bytes that are not UTF-8 at offset {exc.start} "
            f"({data[exc.start : exc.start + 4]!r}); expected a UTF-8 text file",
        )
        return data.decode("utf-8-sig", errors="replace"), [problem]


def parse_annotation_text(
    text: str, file: str = "annotation.csv", *, unlabelled: bool = False
) -> Annotation:
    """Parse annotation CSV text; see :func:`parse_annotation` for the rules."""
    # No field can be longer than the text: every row is read, however long a field.
    with _field_limit(len(text) + 1):
        return _parse_text(text, file, unlabelled)


def _parse_text(text: str, file: str, unlabelled: bool = False) -> Annotation:
    problems: list[RowProblem] = []
    records: list[ClipRecord] = []
    if text.startswith("\ufeff"):
        text = text[1:]
    reader = csv.reader(io.StringIO(text, newline=""))
    try:
        header = next(reader)
    except StopIteration:
        problems.append(RowProblem(file, None, None, "the file is empty; expected a header row"))
        return Annotation(Path(file), records, problems, [], "other")
    except csv.Error as exc:
        problems.append(RowProblem(file, 1, None, f"unreadable header: {exc}"))
        return Annotation(Path(file), records, problems, [], "other")

    names = [_normalise_header(c) for c in header]
    index: dict[str, int] = {}
    for i, name in enumerate(names):
        if name in index and name in REQUIRED_COLUMNS:
            problems.append(RowProblem(file, 1, name, "the column appears twice in the header"))
        index.setdefault(name, i)
    missing = [c for c in REQUIRED_COLUMNS if c not in index]
    if missing:
        problems.append(
            RowProblem(
                file,
                1,
                None,
                f"missing column(s) {', '.join(missing)}; expected a header with "
                f"{', '.join(REQUIRED_COLUMNS)} (any order), found {', '.join(header) or 'nothing'}",
            )
        )
        return Annotation(Path(file), records, problems, list(header), _layout(header))

    extra_cols = [(n, i) for n, i in index.items() if n not in REQUIRED_COLUMNS and n]
    row_number = 1
    while True:
        try:
            fields = next(reader)
        except StopIteration:
            break
        except csv.Error as exc:
            row_number += 1
            problems.append(RowProblem(file, row_number, None, f"unreadable CSV: {exc}"))
            break
        row_number += 1
        if not fields or all(not f.strip() for f in fields):
            continue  # blank line
        if len(fields) != len(header):
            problems.append(
                RowProblem(
                    file,
                    row_number,
                    None,
                    f"expected {len(header)} fields as in the header, found {len(fields)}",
                )
            )
            if len(fields) < len(header):
                continue
        record, row_problems = _parse_row(fields, index, extra_cols, row_number, file, unlabelled)
        problems.extend(row_problems)
        if record is not None:
            records.append(record)
    return Annotation(Path(file), records, problems, list(header), _layout(header))


def _parse_row(
    fields: list[str],
    index: dict[str, int],
    extra_cols: Iterable[tuple[str, int]],
    row: int,
    file: str,
    unlabelled: bool = False,
) -> tuple[ClipRecord | None, list[RowProblem]]:
    def get(name: str) -> str:
        return fields[index[name]]

    problems: list[RowProblem] = []
    audio_name = get("audio_name").strip()
    clip_id = Path(audio_name).stem if audio_name else None

    def bad(field_name: str, message: str) -> None:
        problems.append(RowProblem(file, row, field_name, message, clip_id))

    names = {i: n for n, i in index.items()}
    for i, value in enumerate(fields):
        if len(value) > MAX_FIELD_CHARS:
            problems.append(
                RowProblem(
                    file,
                    row,
                    names.get(i) or f"column {i + 1}",
                    f"{len(value)} characters; expected at most {MAX_FIELD_CHARS} "
                    "(no transcription or option list is that long)",
                    clip_id if len(audio_name) <= MAX_FIELD_CHARS else None,
                    check="annotation.field_size",
                )
            )
    if problems:
        return None, problems

    if not audio_name:
        bad("audio_name", "empty; expected an audio file name such as LU_001.wav")
    elif "/" in audio_name or "\\" in audio_name or audio_name in (".", ".."):
        bad("audio_name", f"{audio_name!r} is a path; expected a bare file name such as LU_001.wav")
    elif not Path(audio_name).suffix:
        bad(
            "audio_name",
            f"{audio_name!r} has no extension; expected a file name such as LU_001.wav",
        )

    uncertainty, answer, choices = _label_fields(get, bad, unlabelled)

    if problems:
        return None, problems
    extra = {name: fields[i] for name, i in extra_cols if i < len(fields)}
    return (
        ClipRecord(
            clip_id=clip_id or "",
            audio_name=audio_name,
            uncertainty=cast("Uncertainty | None", uncertainty),  # checked above
            transcription=" ".join(get("transcription").split()),
            choices=choices,
            answer=cast("Letter | None", answer),  # checked above
            row=row,
            extra=extra,
        ),
        [],
    )


def _label_fields(
    get: Callable[[str], str], bad: Callable[[str, str], None], unlabelled: bool
) -> tuple[str | None, str | None, tuple[str, ...]]:
    """A row's type, label and choices, each checked; ``bad`` hears of each problem.

    On new recordings (``unlabelled``) an empty field means "not there yet"
    (None, or no choices); anything written in it is checked as always.
    """
    uncertainty: str | None = get("type").strip().upper()
    if unlabelled and not uncertainty:
        uncertainty = None
    elif uncertainty not in UNCERTAINTY_TYPES:
        bad("type", f"{get('type')!r}; expected LU or VU")
    answer: str | None = get("annotation").strip().upper()
    if unlabelled and not answer:
        answer = None
    elif answer not in LETTERS:
        bad("annotation", f"{get('annotation')!r}; expected one letter A-E")
    choices: tuple[str, ...] = ()
    if not (unlabelled and not get("choices").strip()):
        try:
            choices = parse_choices(get("choices"))
        except ValueError as exc:
            bad("choices", str(exc))
    return uncertainty, answer, choices


def parse_annotation(path: str | Path, *, unlabelled: bool = False) -> Annotation:
    """Read an annotation CSV, collecting every problem instead of stopping.

    Parameters
    ----------
    path:
        The CSV file, in either public layout.
    unlabelled:
        Accept rows whose ``type``, ``annotation`` or ``choices`` field is
        empty, as clips not labelled yet (None, None, ``()``): the annotation
        of new recordings that ``dnia ingest --recordings`` created.  A
        release's annotation is read with False: an empty field is a problem.

    Returns
    -------
    Annotation
        Parsed records and the list of problems (non-UTF-8 bytes, missing
        columns, rows with a wrong field count, a bad ``type``,
        ``annotation`` or ``choices``, a field over :data:`MAX_FIELD_CHARS`
        characters).  Duplicate clip ids and an annotation without rows are
        not problems here (``dnia validate`` reports them as findings); the
        strict readers refuse them.

    Raises
    ------
    AnnotationError
        Only when the file cannot be opened at all.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise AnnotationError(
            f"{path}: cannot read the annotation ({exc.strerror or exc})", file=str(path)
        ) from None
    text, problems = _decode(data, str(path))
    ann = parse_annotation_text(text, str(path), unlabelled=unlabelled)
    ann.path = path
    ann.problems[:0] = problems
    return ann


def read_annotation(path: str | Path) -> list[ClipRecord]:
    """Read an annotation CSV strictly: every row must parse, ids must be unique.

    Raises
    ------
    AnnotationError
        Naming the file, the row number, the field and what was expected,
        for the first malformed row (and how many more there are); for an
        annotation without clip rows; for a clip id used by two rows (both
        named).  See :meth:`Annotation.strict_records`.
    """
    return parse_annotation(path).strict_records()


def is_fallback_option(text: str) -> bool:
    """True when an option is the release's ask-another-person fallback.

    The option must start with :data:`FALLBACK_OPTION`; case, runs of spaces
    and final punctuation are ignored, and a named destination may follow.
    ``"Ask another person near you for direction."`` and ``"Ask another
    person near you for direction to Lab B"`` (4 rows of the full release)
    match; ``"Turn left"`` does not.
    """
    norm = " ".join(text.lower().split()).rstrip(".!;,")
    fallback = FALLBACK_OPTION.lower()
    return norm == fallback or norm.startswith(fallback + " ")
