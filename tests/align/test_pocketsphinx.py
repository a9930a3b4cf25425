"""pocketsphinx forced alignment (its bundled en-us model) on the three real clips."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from dnia.align import release_words
from dnia.align.pocketsphinx_backend import dictionary_forms
from dnia.errors import DniaError


def cmudict_words(aligner) -> set[str]:
    """Headwords of the dictionary file itself (alternates ``word(2)`` folded)."""
    text = Path(aligner.dictionary).read_text(encoding="utf-8", errors="replace")
    return {re.sub(r"\(\d+\)$", "", line.split(None, 1)[0]) for line in text.splitlines() if line}


def test_times_in_order_inside_the_clip_and_oov_reported(pocketsphinx_aligner, early_clips):
    known = cmudict_words(pocketsphinx_aligner)
    for clip in early_clips:
        words = release_words(clip.record.transcription)
        result = pocketsphinx_aligner.align(
            clip.samples, clip.sample_rate, clip.record.transcription
        )
        assert [w.word for w in result.words] == words
        expected_oov = {
            i for i, w in enumerate(words) if dictionary_forms(w, known.__contains__) is None
        }
        reported = {
            int(n.split()[1]) for n in result.notes if "not in the pocketsphinx dictionary" in n
        }
        assert reported == expected_oov
        last = 0.0
        for i, w in enumerate(result.words):
            if i in expected_oov:
                assert w.status == "missing" and w.start is None
                continue
            assert w.status == "aligned", (clip.record.clip_id, i, w, result.notes)
            assert 0.0 <= w.start <= w.end <= clip.duration_s
            assert w.start >= last
            last = w.start


def test_agrees_with_faster_whisper(pocketsphinx_aligner, faster_whisper_aligner, early_clips):
    """Two independent aligners (HMM and Whisper cross-attention) put the words at the same times."""
    for clip in early_clips:
        ps = pocketsphinx_aligner.align(clip.samples, clip.sample_rate, clip.record.transcription)
        fw = faster_whisper_aligner.align(clip.samples, clip.sample_rate, clip.record.transcription)
        diffs = [abs(a.start - b.start) for a, b in zip(ps.words, fw.words) if a.start is not None]
        assert np.median(diffs) < 0.3, (clip.record.clip_id, np.median(diffs))


def test_made_up_word_is_reported_and_its_neighbours_still_align(pocketsphinx_aligner, early_clips):
    clip = min(early_clips, key=lambda c: c.duration_s)
    words = release_words(clip.record.transcription)
    k = len(words) // 2
    text = " ".join([*words[:k], "zorblaxian", *words[k:]])
    result = pocketsphinx_aligner.align(clip.samples, clip.sample_rate, text)
    assert result.words[k].word == "zorblaxian" and result.words[k].status == "missing"
    assert f"word {k} 'zorblaxian': not in the pocketsphinx dictionary" in result.notes
    assert result.words[k - 1].status == "aligned" and result.words[k + 1].status == "aligned"
    assert result.words[k - 1].end <= result.words[k + 1].start


@pytest.mark.parametrize(
    ("word", "forms"),
    [
        ("A,", ["a"]),
        ("left.", ["left"]),
        ("you're", ["you're"]),
        ("cafeteria-left", ["cafeteria", "left"]),
        ("-", []),
        ("schoolura.com", None),
        ("100", None),
    ],
)
def test_dictionary_forms(pocketsphinx_aligner, word, forms):
    assert dictionary_forms(word, pocketsphinx_aligner._known) == forms


def test_punctuation_only_words_are_missing_with_a_note(pocketsphinx_aligner):
    x = np.zeros(16000, np.float32)
    result = pocketsphinx_aligner.align(x, 16000, "-")
    assert result.words[0].status == "missing"
    assert result.notes == ["word 0 '-': punctuation only, not spoken"]


def test_cpu_only_and_a_missing_dictionary(tmp_path):
    pytest.importorskip("pocketsphinx")
    from dnia.align import get_aligner

    with pytest.raises(DniaError, match="CPU only"):
        get_aligner("pocketsphinx", device="cuda")
    with pytest.raises(DniaError, match="no such file"):
        get_aligner("pocketsphinx", dictionary=str(tmp_path / "missing.dict"))
