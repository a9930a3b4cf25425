"""``dnia transcribe`` gives exactly faster-whisper's words on the real early clips.

The contract: given the same samples and the same options (model, compute
type, beam, initial prompt, English, no VAD, the default temperature
fallback with CTranslate2's seed 0), ``dnia transcribe``'s words are those of
``WhisperModel(...).transcribe(...)`` called here directly, both on the
samples dnia feeds the model and on the file, which faster-whisper then
decodes itself (``decode_audio``: dnia's one resampler is it,
:mod:`dnia.audio.resample`).  A second run with other options (float32, beam
2, no prompt) checks that each option reaches the model, and the table's
provenance says what the run used.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import pytest
from click.testing import CliRunner

from dnia.align.signal import to_model_rate
from dnia.audio.decode import load_mono
from dnia.audio.resample import RESAMPLER
from dnia.cli import main
from dnia.root import open_root
from dnia.store import read_table, write_table
from dnia.transcribe import PAPER_PROMPT, pooled_wer, transcribe_root
from tests.transcribe.conftest import Transcribed, writable_copy

pytestmark = pytest.mark.slow


def _model(compute_type: str) -> Any:
    from faster_whisper import WhisperModel

    from dnia.align.whisper_models import resolve_whisper_model

    return WhisperModel(
        resolve_whisper_model(None).location, device="cpu", compute_type=compute_type
    )


def _faster_whisper(model: Any, audio: Any, beam: int, prompt: str | None) -> list[dict]:
    """faster-whisper's words for ``audio`` (samples or a path), as the table stores words."""
    import ctranslate2

    ctranslate2.set_random_seed(0)
    segments, info = model.transcribe(
        audio,
        language="en",
        beam_size=beam,
        initial_prompt=prompt,
        word_timestamps=True,
        vad_filter=False,
    )
    words = [w for s in segments for w in s.words or [] if w.word.strip()]

    def clamp(t: float) -> float:  # dnia keeps times inside the clip, to the millisecond
        return round(min(max(float(t), 0.0), info.duration), 3)

    return [
        {
            "word": w.word.strip(),
            "start": clamp(w.start),
            "end": clamp(w.end),
            "probability": float(w.probability),
        }
        for w in words
    ]


def _table_words(t: Transcribed) -> dict[str, list[dict]]:
    table, _ = read_table(t.table, "transcripts")
    return {r["clip_id"]: r["words"] for r in table.to_pylist()}


def _check_equal(t: Transcribed, compute_type: str, beam: int, prompt: str | None) -> dict:
    """Per clip: dnia's words equal faster-whisper's on its samples and on the file."""
    root = open_root(t.root)
    ours = _table_words(t)
    model = _model(compute_type)
    texts = {}
    for rec in root.records():
        path = root.audio_path(rec)
        if not path.is_file():
            continue
        clip = load_mono(path)
        samples = to_model_rate(clip.samples, clip.sample_rate)  # what dnia feeds the model
        assert ours[rec.clip_id] == _faster_whisper(model, samples, beam, prompt), rec.clip_id
        assert ours[rec.clip_id] == _faster_whisper(model, str(path), beam, prompt), rec.clip_id
        texts[rec.clip_id] = (rec.transcription, " ".join(w["word"] for w in ours[rec.clip_id]))
    assert len(texts) == 3
    return texts


def test_the_default_run_is_faster_whispers_int8_transcript(
    early_prompted: Transcribed, record_property
) -> None:
    texts = _check_equal(early_prompted, "int8", 5, PAPER_PROMPT)
    _, prov = read_table(early_prompted.table, "transcripts")
    req = prov["request"]
    assert (req["compute_type"], req["device"], req["resampler"]) == ("int8", "cpu", RESAMPLER)
    assert prov["parameters"]["compute_type"] == "int8"
    wer = pooled_wer(texts.values())
    record_property("early_int8_beam5_prompt_wer", round(wer, 3))
    print(f"int8, beam 5, paper's prompt: equal words on 3 of 3 clips, pooled WER {wer:.3f}")


def test_other_options_reach_the_model_and_re_transcribe(
    early_prompted: Transcribed, tmp_path: Path, record_property
) -> None:
    root = writable_copy(early_prompted.root, tmp_path / "early")
    report = transcribe_root(root, compute_type="float32", beam_size=2, initial_prompt=None, jobs=1)
    assert {o.status for o in report.outcomes if o.row is not None} == {"computed"}
    t = Transcribed(root, report)
    texts = _check_equal(t, "float32", 2, None)
    _, prov = read_table(t.table, "transcripts")
    assert prov["request"]["compute_type"] == "float32"
    wer = pooled_wer(texts.values())
    record_property("early_float32_beam2_noprompt_wer", round(wer, 3))
    print(f"float32, beam 2, no prompt: equal words on 3 of 3 clips, pooled WER {wer:.3f}")


def _rewrite_request(path: Path, drop: tuple[str, ...]) -> None:
    table, prov = read_table(path, "transcripts")
    prov["request"] = {k: v for k, v in prov["request"].items() if k not in drop}
    write_table(path, table, prov)


def test_a_table_without_compute_type_reads_as_int8_cpu_one_without_resampler_is_redone(
    early_prompted: Transcribed, tmp_path: Path
) -> None:
    root = writable_copy(early_prompted.root, tmp_path / "early")
    table = root / "derived" / "transcripts.parquet"
    _rewrite_request(table, ("compute_type", "device"))
    report = transcribe_root(root, jobs=1)
    assert {o.status for o in report.outcomes if o.row is not None} == {"up-to-date"}
    # Not int8/cpu: the same table under --compute-type int8_float32 is transcribed again.
    _rewrite_request(table, ("compute_type", "device"))
    again = transcribe_root(root, compute_type="int8_float32", jobs=1)
    assert {o.status for o in again.outcomes if o.row is not None} == {"computed"}
    # Written before the resampler was recorded (scipy's resample_poly): transcribed again.
    transcribe_root(root, jobs=1)
    _rewrite_request(table, ("compute_type", "device", "resampler"))
    redone = transcribe_root(root, jobs=1)
    assert {o.status for o in redone.outcomes if o.row is not None} == {"computed"}
    assert read_table(table, "transcripts")[1]["request"]["resampler"] == RESAMPLER


def test_cli_compute_type_and_device_are_checked_and_documented(early_copy: Path) -> None:
    runner = CliRunner()
    res = runner.invoke(main, ["transcribe", "--help"])
    assert res.exit_code == 0
    assert "--compute-type" in res.output and "int8 on the CPU" in " ".join(res.output.split())
    assert "auto" in res.output
    for bad in (["--compute-type", "int4"], ["--device", "tpu"]):
        res = runner.invoke(main, ["transcribe", str(early_copy), *bad])
        assert res.exit_code == 2, res.output
        assert bad[1] in res.output
    assert not (early_copy / "derived" / "transcripts.parquet").exists()
