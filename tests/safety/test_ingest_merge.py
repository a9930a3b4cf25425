"""``dnia ingest FOLDER --recordings --to ROOT`` run again merges, never wipes (issue 26, item 2).

The recordings are synthesised (speech-like tones written with soundfile); a
person's work is simulated by editing the annotation as an organiser would:
types, corrected transcriptions, choices, a label and a column of one's own.
"""

from __future__ import annotations

import csv
import io
import json
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner, Result

from dnia.cli import main
from dnia.history import HISTORY_DIR
from dnia.root import REVIEW_COLUMN, Root
from tests.safety.conftest import copy_sample
from tests.synth import choices_text, speech_like, write_audio


def run(*args: str | Path) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(res: Result, *needles: str) -> str:
    assert res.exit_code == 2, res.output
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dnia: error: "), res.stderr
    for n in needles:
        assert n in lines[0], (n, lines[0])
    return lines[0]


def record(folder: Path, name: str, seed: int, peak_dbfs: float = -2.0) -> Path:
    """A 3 s speech-like recording at ``folder/name`` (16 kHz, PCM 16)."""
    fmt = "FLAC" if name.endswith(".flac") else "WAV"
    x = np.asarray(speech_like(3.0, 16000, peak_dbfs=peak_dbfs, seed=seed))
    return write_audio(folder / name, x, 16000, "PCM_16", format=fmt)


def recordings(folder: Path, names: dict[str, int]) -> Path:
    for name, seed in names.items():
        record(folder, name, seed)
    return folder


def rows(root: Path) -> tuple[list[str], dict[str, dict[str, str]]]:
    """The annotation's header and its rows by audio_name."""
    text = (root / "annotation.csv").read_text(encoding="utf-8")
    table = list(csv.DictReader(io.StringIO(text, newline="")))
    header = next(csv.reader(io.StringIO(text, newline="")))
    return header, {r["audio_name"]: r for r in table}


#: What the organiser filled by hand, by file name: commas, quotes and newlines included.
FILLED = {
    "hall.wav": {
        "type": "LU",
        "transcription": 'Go left, then "maybe" right at the lift.',
        "choices": choices_text(),
        "annotation": "B",
        "notes": "re-recorded on Tuesday",
    },
    "stairs.flac": {"type": "VU", "transcription": "Take the stairs to floor 2.", "notes": ""},
    "door.wav": {"type": "", "transcription": "", "notes": "noisy; check"},
}


def fill_by_hand(root: Path) -> bytes:
    """Fill :data:`FILLED` into the annotation (adding a 'notes' column); its new bytes."""
    header, by_name = rows(root)
    header = [*header, "notes"]
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=header, lineterminator="\r\n")
    w.writeheader()
    for name, r in by_name.items():
        w.writerow({**r, "notes": "", **FILLED.get(name, {})})
    data = buf.getvalue().encode("utf-8")
    (root / "annotation.csv").write_bytes(data)
    return data


def history(root: Path) -> list[Path]:
    folder = root / HISTORY_DIR
    return sorted(folder.iterdir()) if folder.is_dir() else []


def laid_out(tmp_path: Path) -> tuple[Path, Path, bytes]:
    src = recordings(tmp_path / "rec", {"hall.wav": 1, "stairs.flac": 2, "door.wav": 3})
    root = tmp_path / "ROOT"
    res = run("ingest", src, "--recordings", "--to", root, "-j", "1")
    assert res.exit_code == 0, res.output
    return src, root, fill_by_hand(root)


@pytest.mark.parametrize("force", [False, True], ids=["rerun", "force"])
def test_a_rerun_keeps_every_filled_field_adds_new_clips_and_keeps_a_dated_copy(
    tmp_path: Path, force: bool
) -> None:
    src, root, filled = laid_out(tmp_path)
    record(src, "lift.wav", 4)
    res = run("ingest", src, "--recordings", "--to", root, "-j", "1", *["--force"] * force)
    assert res.exit_code == 0, res.output
    header, by_name = rows(root)
    assert header[-1] == "notes"  # a column of one's own stays
    assert sorted(by_name) == ["door.wav", "hall.wav", "lift.wav", "stairs.flac"]
    for name, fields in FILLED.items():
        for col, value in fields.items():
            assert by_name[name][col] == value, (name, col)
    assert all(v == "" for k, v in by_name["lift.wav"].items() if k != "audio_name")
    assert REVIEW_COLUMN not in header  # nothing changed under anyone's fields
    assert "1 new clips added, their fields empty: lift" in res.output
    (copy,) = history(root)
    assert copy.read_bytes() == filled  # the annotation as it was, byte for byte
    assert f"kept in {copy}" in res.output
    # No second CSV beside annotation.csv, no staging or lock left.
    top = sorted(p.name for p in root.iterdir())
    assert top == [".annotation-history", ".dnia-output.json", "annotation.csv", "audio",
                   "data_manifest.csv"]  # fmt: skip
    assert (root / "audio" / "lift.wav").read_bytes() == (src / "lift.wav").read_bytes()
    assert Root(root).owns_annotation
    assert "validate    OK" in res.output

    # Once more with nothing new: the annotation is byte-identical and no copy is added.
    merged = (root / "annotation.csv").read_bytes()
    res = run("ingest", src, "--recordings", "--to", root, "-j", "1", *["--force"] * force)
    assert res.exit_code == 0, res.output
    assert (root / "annotation.csv").read_bytes() == merged
    assert history(root) == [copy]


def snapshot(root: Path) -> dict[str, bytes]:
    return {str(p.relative_to(root)): p.read_bytes() for p in root.rglob("*") if p.is_file()}


def test_a_changed_recording_is_refused_then_flagged_and_a_gone_one_is_reported(
    tmp_path: Path,
) -> None:
    src, root, _ = laid_out(tmp_path)
    (src / "stairs.flac").unlink()  # gone from the source
    record(src, "hall.wav", 99)  # re-recorded: other bytes under the same clip id
    before = snapshot(root)
    one_error_line(
        run("ingest", src, "--recordings", "--to", root, "-j", "1"),
        "1 recordings differ",
        "(hall)",
        "--force",
    )
    assert snapshot(root) == before  # nothing written, not even the history

    res = run("ingest", src, "--recordings", "--to", root, "-j", "1", "--force")
    assert res.exit_code == 0, res.output
    assert "keep their rows and audio: stairs" in res.output
    assert "1 recordings changed" in res.output and "hall" in res.output
    _, by_name = rows(root)
    # The gone clip keeps its row, fields and audio.
    assert by_name["stairs.flac"]["transcription"] == FILLED["stairs.flac"]["transcription"]
    assert (root / "audio" / "stairs.flac").read_bytes() == before["audio/stairs.flac"]
    # The changed one keeps its fields, takes the new audio, and is flagged.
    for col, value in FILLED["hall.wav"].items():
        assert by_name["hall.wav"][col] == value
    assert (root / "audio" / "hall.wav").read_bytes() == (src / "hall.wav").read_bytes()
    assert "audio changed" in by_name["hall.wav"][REVIEW_COLUMN]
    assert by_name["door.wav"][REVIEW_COLUMN] == ""
    (copy,) = history(root)
    assert copy.read_bytes() == before["annotation.csv"]
    out = tmp_path / "v.json"
    assert run("validate", root, "--json", out, "-j", "1").exit_code == 0
    review = [
        f for f in json.loads(out.read_text())["findings"] if f["check"] == "annotation.review"
    ]
    assert [(f["severity"], f["clip_id"]) for f in review] == [("warning", "hall")]


def test_a_recording_normalised_in_place_since_is_not_taken_for_a_changed_one(
    tmp_path: Path,
) -> None:
    src = tmp_path / "rec"
    record(src, "quiet.wav", 5, peak_dbfs=-12.0)
    record(src, "loud.wav", 6)
    root = tmp_path / "ROOT"
    assert run("ingest", src, "--recordings", "--to", root, "-j", "1").exit_code == 0
    res = run("normalise", root, "--in-place", "-j", "1")
    assert res.exit_code == 0, res.output
    normalised = (root / "audio" / "quiet.wav").read_bytes()
    assert normalised != (src / "quiet.wav").read_bytes()
    filled = fill_by_hand(root)
    res = run("ingest", src, "--recordings", "--to", root, "-j", "1")
    assert res.exit_code == 0, res.output
    assert (root / "audio" / "quiet.wav").read_bytes() == normalised
    assert (root / "annotation.csv").read_bytes() == filled
    assert history(root) == []


def test_a_release_ingested_with_force_over_recordings_keeps_their_annotation(
    tmp_path: Path,
) -> None:
    _, root, filled = laid_out(tmp_path)
    res = run("ingest", copy_sample(tmp_path / "release"), "--to", root, "--force", "-j", "1")
    assert res.exit_code == 0, res.output
    (copy,) = history(root)
    assert copy.read_bytes() == filled
