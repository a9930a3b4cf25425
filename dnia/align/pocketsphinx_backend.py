"""The ``pocketsphinx`` aligner: forced alignment with the model the PyPI package ships.

pocketsphinx 5 aligns a word sequence it is given (``Decoder.set_align_text``)
with its US English acoustic model and the CMU pronouncing dictionary
(``cmudict-en-us.dict``), both in the wheel, so it runs offline.

Each release word is looked up in the dictionary in lower case without
surrounding punctuation (``"A,"`` -> ``"a"``; ``"you're"`` stays); a
hyphenated word whose parts are all known is aligned part by part.  A word
the dictionary lacks cannot be aligned: pocketsphinx is given its
spoken-noise filler ``[SPEECH]`` in its place (so the words around it are not
pushed out of place), and the word is reported in ``Alignment.notes`` and
marked ``"missing"``, never dropped.  A word of punctuation only (``"-"``) is
not spoken and is marked ``"missing"`` with a note too.

Times come from pocketsphinx's word segmentation at its frame rate (100
frames per second): a word spans ``[start_frame, end_frame + 1) / 100`` s.
The score is pocketsphinx's word posterior (``Segment.prob``).  Audio is
resampled to 16 kHz and given as int16 PCM, as the model expects.
"""

from __future__ import annotations

import os
import re
from importlib import metadata
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from dnia.align.base import AlignedWord, Aligner, Alignment
from dnia.align.signal import INPUT_RULES, MODEL_RATE, align_input, to_int16
from dnia.align.words import ALIGNED, MISSING
from dnia.errors import DependencyError, DniaError

#: The filler pocketsphinx is given for a word its dictionary lacks (spoken noise).
SPOKEN_NOISE = "[SPEECH]"
_EDGE_PUNCT = re.compile(r"^[^\w']+|[^\w']+$", re.UNICODE)
_ALTERNATE = re.compile(r"\(\d+\)$")
_SILENT = set(".,;:!?-–—…'\"()[]{}/\\")


def dictionary_forms(word: str, known: Any) -> list[str] | None:
    """The dictionary words pocketsphinx aligns for one release word.

    Returns ``[]`` for a word of punctuation only (not spoken), None for a
    word not in the dictionary, else one or more dictionary entries (more
    than one for a hyphenated word whose parts are all known).

    Parameters
    ----------
    word:
        A release word.
    known:
        A predicate: is this lower-case word in the dictionary?
    """
    if all(ch in _SILENT or ch.isspace() for ch in word):
        return []
    w = _EDGE_PUNCT.sub("", word.lower()).strip("'")
    if not w:
        return None
    if known(w):
        return [w]
    parts = [p for p in re.split(r"[-–—/]", w) if p]
    if len(parts) > 1 and all(known(p) for p in parts):
        return parts
    return None


class PocketSphinxAligner(Aligner):
    """Forced alignment with pocketsphinx's bundled US English model.

    Parameters
    ----------
    dictionary:
        A pronouncing dictionary in CMU format to use instead of the bundled
        ``cmudict-en-us.dict`` (for words the bundled one lacks).
    device:
        Only ``"cpu"``.
    threads:
        Ignored (pocketsphinx runs on one thread); accepted so a CLI can pass it.
    """

    name = "pocketsphinx"
    cache_rules: ClassVar[dict[str, Any]] = dict(INPUT_RULES)

    def __init__(
        self,
        dictionary: str | os.PathLike | None = None,
        *,
        device: str = "cpu",
        threads: int | None = None,
    ) -> None:
        del threads
        if device != "cpu":
            raise DniaError(f"the pocketsphinx aligner runs on the CPU only, got device {device!r}")
        try:
            import pocketsphinx  # deferred: pocketsphinx
        except ImportError:
            raise DependencyError(
                "the pocketsphinx aligner needs pocketsphinx (not installed); pip install dnia[asr]"
            ) from None
        self._ps = pocketsphinx
        model_dir = Path(pocketsphinx.get_model_path()) / "en-us"
        hmm = model_dir / "en-us"
        default_dict = model_dir / "cmudict-en-us.dict"
        if not (hmm / "mdef").is_file():
            raise DependencyError(
                f"pocketsphinx English model: no acoustic model at {hmm} (the pocketsphinx "
                "wheel ships it); reinstall pocketsphinx (pip install dnia[asr])"
            )
        if dictionary is None:
            dict_path = default_dict
            if not dict_path.is_file():
                raise DependencyError(
                    f"pocketsphinx English dictionary: not found at {dict_path}; reinstall "
                    "pocketsphinx or give a dictionary file"
                )
        else:
            dict_path = Path(dictionary).expanduser()
            if not dict_path.is_file():
                raise DniaError(f"pocketsphinx dictionary {dict_path}: no such file")
        self.hmm = hmm
        self.dictionary = dict_path
        self._bundled_dict = dictionary is None
        self.version = metadata.version("pocketsphinx")
        try:
            self._decoder = pocketsphinx.Decoder(
                hmm=str(hmm), dict=str(dict_path), lm=None, loglevel="FATAL"
            )
        except (RuntimeError, ValueError) as exc:
            raise DependencyError(
                f"pocketsphinx English model: cannot load {hmm} with {dict_path} ({exc})"
            ) from None
        self.frame_rate = int(self._decoder.config["frate"])

    def provenance(self) -> dict[str, Any]:
        return {
            "backend": self.name,
            "backend_version": self.version,
            "model": "en-us (pocketsphinx bundled)",
            "model_revision": f"pocketsphinx=={self.version}",
            "model_path": None,  # the wheel's bundled model: the version says which
            "parameters": {
                "mode": "forced alignment of the release text (set_align_text)",
                "language": "en-us",
                "dictionary": "cmudict-en-us (bundled)"
                if self._bundled_dict
                else str(self.dictionary),
                "sample_rate": MODEL_RATE,
                "frame_rate": self.frame_rate,
                "oov": f"aligned as {SPOKEN_NOISE}, reported missing",
            },
        }

    def _known(self, word: str) -> bool:
        return self._decoder.lookup_word(word) is not None

    def align(self, audio: np.ndarray, sample_rate: int, text: str) -> Alignment:
        """Force-align the release words of ``text``; see the module docstring.

        Returns
        -------
        Alignment
            One word per release word, in order; dictionary words with times
            in seconds inside the clip; out-of-dictionary and punctuation-only
            words ``"missing"``, each with a note.
        """
        x, dur, words = align_input(audio, sample_rate, text)
        aligned = [AlignedWord(w, None, None, None, MISSING) for w in words]
        notes: list[str] = []
        tokens: list[str] = []  # what pocketsphinx aligns, in order
        owner: list[int] = []  # the release word of each token (-1: an OOV filler)
        for i, w in enumerate(words):
            forms = dictionary_forms(w, self._known)
            if forms is None:
                notes.append(f"word {i} {w!r}: not in the pocketsphinx dictionary")
                tokens.append(SPOKEN_NOISE)
                owner.append(-1)
            elif not forms:
                notes.append(f"word {i} {w!r}: punctuation only, not spoken")
            else:
                tokens.extend(forms)
                owner.extend([i] * len(forms))
        if not any(o >= 0 for o in owner):
            return self._alignment(aligned, dur, notes)
        segments = self._decode(x, tokens)
        if not segments:
            notes.append("pocketsphinx found no alignment of the text to this audio")
            return self._alignment(aligned, dur, notes)
        spans: dict[int, list[tuple[float, float, float]]] = {}
        k = 0
        for word, start, end, prob in segments:
            if k < len(tokens) and word == tokens[k]:
                if owner[k] >= 0:
                    spans.setdefault(owner[k], []).append((start, end, prob))
                k += 1
        for i, parts in spans.items():
            s = round(min(max(parts[0][0], 0.0), dur), 3)
            e = round(min(max(parts[-1][1], s), dur), 3)
            aligned[i] = AlignedWord(
                words[i], s, e, float(np.mean([p for _, _, p in parts])), ALIGNED
            )
        for i, w in enumerate(aligned):
            if w.status == MISSING and any(o == i for o in owner):
                notes.append(f"word {i} {w.word!r}: pocketsphinx gave it no time")
        return self._alignment(aligned, dur, notes)

    def _decode(self, x: np.ndarray, tokens: list[str]) -> list[tuple[str, float, float, float]]:
        """pocketsphinx's segmentation: (word, start s, end s, posterior), fillers left out."""
        d = self._decoder
        try:
            d.set_align_text(" ".join(tokens))
            d.start_utt()
            d.process_raw(to_int16(x).tobytes(), no_search=False, full_utt=True)
            d.end_utt()
        except RuntimeError:
            return []
        if d.hyp() is None:
            return []
        out = []
        for seg in d.seg():
            word = _ALTERNATE.sub("", seg.word)
            if word.startswith("<"):
                continue
            out.append(
                (
                    word,
                    seg.start_frame / self.frame_rate,
                    (seg.end_frame + 1) / self.frame_rate,
                    float(seg.prob),
                )
            )
        return out

    def _alignment(self, words: list[AlignedWord], dur: float, notes: list[str]) -> Alignment:
        return Alignment(
            words=words,
            backend=self.name,
            model="en-us (pocketsphinx bundled)",
            backend_version=self.version,
            model_revision=f"pocketsphinx=={self.version}",
            notes=notes,
            duration_s=dur,
        )
