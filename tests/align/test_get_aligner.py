"""``get_aligner``: names, options, errors, and that importing dnia.align stays light."""

from __future__ import annotations

import subprocess
import sys

import pytest

from dnia.align import ALIGNER_TABLE, ALIGNERS, cached_aligner, get_aligner
from dnia.align.registry import forget_aligners
from dnia.cues.worker import aligner_for
from dnia.errors import DniaError


def test_unknown_aligner_names_the_choices():
    with pytest.raises(DniaError, match=r"unknown aligner 'whisper'.*whisperx, faster-whisper"):
        get_aligner("whisper")


def test_unknown_option_is_a_usage_error():
    with pytest.raises(DniaError, match=r"no option.*beam") as info:
        get_aligner("pocketsphinx", beam=3)
    assert info.value.exit_code == 2


def test_none_options_take_the_defaults():
    pytest.importorskip("pocketsphinx")
    aligner = get_aligner("pocketsphinx", dictionary=None, threads=None)
    assert aligner.name == "pocketsphinx"
    assert aligner.dictionary.name == "cmudict-en-us.dict"
    assert aligner.provenance()["parameters"]["dictionary"] == "cmudict-en-us (bundled)"


def test_cached_aligner_is_made_once_per_options():
    pytest.importorskip("pocketsphinx")
    a = cached_aligner("pocketsphinx")
    assert cached_aligner("pocketsphinx") is a
    # precompute-cues' workers use the same cache
    assert aligner_for("pocketsphinx", ()) is a
    forget_aligners()
    assert cached_aligner("pocketsphinx") is not a
    assert (
        set(ALIGNERS)
        == set(ALIGNER_TABLE)
        == {"whisperx", "faster-whisper", "whisper-words", "pocketsphinx"}
    )


def test_importing_dnia_align_loads_no_model_stack():
    # The registry is read by ``dnia precompute-cues --help``: not even numpy is loaded.
    code = (
        "import sys, dnia.align; "
        "heavy = [m for m in ('torch', 'whisperx', 'faster_whisper', 'ctranslate2', "
        "'pocketsphinx', 'transformers', 'numpy', 'pyarrow') if m in sys.modules]; print(heavy)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


@pytest.mark.parametrize(
    ("name", "options", "message"),
    [
        ("faster-whisper", {"device": "tpu"}, "device must be one of cpu, cuda, auto, got 'tpu'"),
        ("faster-whisper", {"compute_type": "int4"}, "compute_type must be one of"),
        ("faster-whisper", {"threads": 0}, "threads must be a positive integer"),
        ("faster-whisper", {"beam_size": True}, "beam_size must be a positive integer"),
        ("whisperx", {"batch_size": -1}, "batch_size must be a positive integer"),
    ],
)
def test_bad_option_values_are_usage_errors(name, options, message):
    with pytest.raises(DniaError, match=message) as info:
        get_aligner(name, **options)
    assert info.value.exit_code == 2
