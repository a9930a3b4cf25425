"""One list of vocalised fillers (``dnia.vocabulary.FILLERS``), checked on the paper's own sentences.

WER, the lexicon baseline and the count of Whisper's kept hesitations all read
the same list, so "err" (the paper's spelling) is a filler everywhere and
"maybe" or "let me think" (words the speaker said) is one nowhere in WER.
"""

from __future__ import annotations

import re

from dnia.prompting.lexicon import find_markers
from dnia.transcribe.wer import hesitations_in, word_edits
from dnia.vocabulary import FILLERS
from tests.eval.paper_tex import tex_text


def _papers_hesitation_sentences() -> list[str]:
    """The paper's example sentences with a filler: its hesitation-signal example and
    its in-context "Human Response" lines."""
    tex = tex_text()
    found = re.findall(r"``(Go straight and, err, take the second left),", tex)
    found += re.findall(r"Human Response: ([^}]*\berr\b[^}]*)\}", tex)
    assert len(found) >= 3, "the paper's 'err' examples were not found in its source"
    return found


def test_wer_removes_the_papers_err_like_every_filler() -> None:
    for sentence in _papers_hesitation_sentences():
        # The annotation without the filler against Whisper's words with it: no error.
        clean = re.sub(r",?\s*\berr\b,?", "", sentence)
        assert word_edits(clean, sentence) == (0, len(clean.split())), sentence
        assert hesitations_in(sentence) == ["err"]
    for filler in FILLERS:
        assert word_edits("and take the left", f"and, {filler}, take the left") == (0, 4)


def test_wer_keeps_hedges_and_stalling_phrases() -> None:
    assert word_edits("take the left", "maybe take the left")[0] == 1
    assert word_edits("take the left", "let me think take the left")[0] == 3
    assert hesitations_in("maybe, let me think, take the left") == []


def test_the_lexicon_baseline_counts_every_filler_of_the_list() -> None:
    for sentence in _papers_hesitation_sentences():
        assert [m.term for m in find_markers(sentence, ["filler"])] == ["err"]
    for filler in FILLERS:
        kinds = [m.kind for m in find_markers(f"go left, {filler}, then right")]
        assert kinds == ["filler"], filler
