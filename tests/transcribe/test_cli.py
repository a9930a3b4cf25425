"""``dnia transcribe``: exit codes, its lines, one-line errors, and ``--fill``."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

from click.testing import CliRunner, Result

from dnia.cli import main
from dnia.ingest.recordings import fill_annotation, ingest_recordings
from dnia.paths import sample_root
from dnia.root import open_root
from dnia.store import read_table
from dnia.transcribe import normalise_words
from tests.transcribe.conftest import Transcribed, writable_copy


def dnia(*args: str | Path) -> Result:
    return CliRunner().invoke(main, [str(a) for a in args])


def one_error_line(res: Result) -> str:
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert lines[0].startswith("dnia: error: "), lines[0]
    assert "Traceback" not in res.output
    return lines[0]


def test_a_transcribed_root_prints_each_clip_the_pooled_wer_and_the_json(
    early_prompted: Transcribed, tmp_path: Path
) -> None:
    root = writable_copy(early_prompted.root, tmp_path / "early")
    res = dnia("transcribe", root, "-j", "1", "--json", tmp_path / "report.json")
    assert res.exit_code == 0, res.output
    rep = early_prompted.report
    for o in rep.outcomes:
        if o.status == "computed":
            assert f"{o.clip_id}: up-to-date: WER {o.row['wer']:.3f}" in res.stdout
        else:
            assert f"dnia: {o.clip_id}: no-audio: no audio at" in res.stderr
    assert f"pooled WER {rep.pooled_wer:.3f} over 3 clips" in res.stdout
    assert f"hesitation tokens kept: {rep.hesitations_kept}" in res.stdout
    data = json.loads((tmp_path / "report.json").read_text())
    assert data["pooled_wer"] == rep.pooled_wer
    assert data["hesitations_kept"] == rep.hesitations_kept
    assert data["request"]["initial_prompt"] == rep.request["initial_prompt"]
    assert [c["clip_id"] for c in data["clips"]] == [o.clip_id for o in rep.outcomes]


def test_a_clip_that_fails_is_reported_and_the_others_go_on(
    early_prompted: Transcribed, tmp_path: Path
) -> None:
    root = writable_copy(early_prompted.root, tmp_path / "early")
    (root / "audio" / "VU_003.wav").write_bytes(b"RIFF but not a wave file at all")
    res = dnia("transcribe", root, "-j", "1")
    assert res.exit_code == 1, res.output
    assert "dnia: VU_003: failed:" in res.stderr
    assert "VU_003.wav: cannot decode audio" in res.stderr
    assert "LU_001: up-to-date" in res.stdout and "LU_003: up-to-date" in res.stdout
    assert "1 failed" in res.stdout
    table, prov = read_table(root / "derived" / "transcripts.parquet", "transcripts")
    assert table.column("clip_id").to_pylist() == ["LU_001", "LU_003"]
    assert set(prov["audio_sha256"]) == {"LU_001", "LU_003"}


def test_a_model_that_is_not_there_is_one_line_and_exit_2(tmp_path: Path) -> None:
    root = writable_copy(sample_root(), tmp_path / "sample")
    missing = tmp_path / "no-such-model"
    line = one_error_line(dnia("transcribe", root, "--model", missing))
    assert f"no such folder {missing}" in line
    empty = tmp_path / "empty-model"
    empty.mkdir()
    res = dnia("transcribe", root, "--model", empty)
    assert res.exit_code == 2
    assert "has no model.bin and config.json" in one_error_line(res)
    assert not (root / "derived" / "transcripts.parquet").exists()


def test_a_root_without_audio_has_nothing_to_transcribe(tmp_path: Path) -> None:
    root = writable_copy(sample_root(), tmp_path / "sample")
    shutil.rmtree(root / "audio")
    res = dnia("transcribe", root)
    assert res.exit_code == 1
    assert "nothing to transcribe: no clip has audio" in res.stderr.strip().splitlines()[-1]
    assert not (root / "derived" / "transcripts.parquet").exists()


def test_usage_errors_are_one_line_and_exit_2(tmp_path: Path) -> None:
    root = writable_copy(sample_root(), tmp_path / "sample")
    res = dnia("transcribe", root, "--fill")
    assert res.exit_code == 2
    assert "--fill writes only into an annotation 'dnia ingest --recordings'" in (
        one_error_line(res)
    )
    res = dnia("transcribe", root, "--initial-prompt", "Hmm.", "--no-initial-prompt")
    assert res.exit_code == 2
    assert "not both" in one_error_line(res)
    res = dnia("transcribe", tmp_path / "nowhere")
    assert res.exit_code == 2
    assert "no such folder" in one_error_line(res)
    assert not (root / "derived" / "transcripts.parquet").exists()


def test_fill_writes_the_transcripts_into_an_annotation_dnia_owns(
    whisper_model, tmp_path: Path
) -> None:
    recordings = tmp_path / "recordings"
    recordings.mkdir()
    for src, name in (("LU_003", "kitchen"), ("VU_001", "lobby")):
        shutil.copyfile(sample_root() / "audio" / f"{src}.wav", recordings / f"{name}.wav")
    root = tmp_path / "root"
    ingest_recordings(recordings, root)
    assert [r.transcription for r in open_root(root).records()] == ["", ""]

    res = dnia("transcribe", root, "--fill", "-j", "2")  # two workers, a model each
    assert res.exit_code == 0, res.output
    assert "kitchen: computed: no transcription in the annotation yet" in res.stdout
    assert "2 filled into the annotation" in res.stdout
    texts = {
        r["clip_id"]: r["text"]
        for r in read_table(root / "derived" / "transcripts.parquet")[0].to_pylist()
    }
    records = {r.clip_id: r.transcription for r in open_root(root).records()}
    assert records == texts and all(texts.values())

    # A transcript is not scored against the text it filled in; a corrected one is
    # scored, and --fill does not overwrite it.
    corrected = texts["lobby"] + " Thanks."
    fill_annotation(root, {"lobby": {"transcription": corrected}})
    res = dnia("transcribe", root, "--fill", "-j", "1")
    assert res.exit_code == 0, res.output
    assert "kitchen: up-to-date: not scored: the annotation holds the transcript" in res.stdout
    n = len(normalise_words(corrected))
    assert f"lobby: up-to-date: WER {1 / n:.3f} (1/{n} words)" in res.stdout
    assert "pooled WER" in res.stdout and "filled into" not in res.stdout
    assert {r.clip_id: r.transcription for r in open_root(root).records()}["lobby"] == corrected
