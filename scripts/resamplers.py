"""The WER of ``dnia transcribe``'s model under each resampler of the clips' audio.

Usage::

    python scripts/resamplers.py [ROOT] [--model tiny.en] [--compute-type int8] [--json OUT]

ROOT defaults to ``../shared/dnia/early`` (three real 48 kHz clips).  Each
clip is read as ``dnia transcribe`` reads it (:func:`dnia.audio.decode.load_mono`:
soundfile, float32 mono) and brought to Whisper's 16 kHz three ways:

``resample_poly``
    scipy's polyphase filter (Kaiser window, beta 5), what dnia used before.
``soxr``
    soxr at its ``HQ`` quality (what ``hf-audio:`` used before).
``decode_audio``
    faster-whisper's own :func:`faster_whisper.audio.decode_audio` of the
    file (PyAV, libswresample), what ``WhisperModel.transcribe(path)`` does,
    and what dnia's one resampler (:func:`dnia.audio.resample.resample`)
    gives on the decoded samples: the script checks they are equal.

The same model transcribes each (``dnia transcribe``'s options: the paper's
initial prompt, beam 5, English, no VAD, CTranslate2's seed 0), and the
script prints per clip and pooled WER against the annotation
(:mod:`dnia.transcribe.wer`) and which resamplers give the same words.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from math import gcd
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parent.parent
DEFAULT_ROOT = REPO.parent / "shared" / "dnia" / "early"
RESAMPLERS = ("resample_poly", "soxr", "decode_audio")


def _samples(name: str, path: Path) -> Any:
    """The clip at ``path`` as 16 kHz float32 mono samples by resampler ``name``."""
    import numpy as np

    from dnia.audio.decode import load_mono
    from dnia.audio.resample import resample

    clip = load_mono(path)
    if name == "decode_audio":
        from faster_whisper.audio import decode_audio

        x = decode_audio(str(path), sampling_rate=16_000)
        if not np.array_equal(x, resample(clip.samples, clip.sample_rate, 16_000)):
            raise SystemExit(f"{path}: dnia.audio.resample differs from decode_audio")
        return x
    if name == "soxr":
        import soxr

        return soxr.resample(clip.samples, clip.sample_rate, 16_000, quality="HQ")
    from scipy.signal import resample_poly

    g = gcd(clip.sample_rate, 16_000)
    x = clip.samples.astype(np.float64)
    return resample_poly(x, 16_000 // g, clip.sample_rate // g).astype(np.float32)


def measure(root: Path, model: str | None, compute_type: str) -> dict[str, Any]:
    """Per resampler: each clip's text and WER, and the pooled WER."""
    from dnia.align.faster_whisper_backend import FasterWhisperAligner
    from dnia.root import open_root
    from dnia.transcribe.wer import pooled_from_counts, word_edits
    from dnia.vocabulary import PAPER_PROMPT

    opened = open_root(root)
    aligner = FasterWhisperAligner(model, compute_type=compute_type)
    clips = [r for r in opened.records() if opened.audio_path(r).is_file()]
    out: dict[str, Any] = {"root": str(root), "compute_type": compute_type, "clips": {}}
    counts: dict[str, list[tuple[int, int]]] = {n: [] for n in RESAMPLERS}
    for rec in clips:
        row: dict[str, Any] = {}
        for name in RESAMPLERS:
            x = _samples(name, opened.audio_path(rec))
            words, text = aligner.transcribe16(x, PAPER_PROMPT)
            e, n = word_edits(rec.transcription, text)
            counts[name].append((e, n))
            row[name] = {
                "text": text,
                "wer": e / n if n else None,
                "words": [w.text for w in words],
            }
        out["clips"][rec.clip_id] = row
    out["pooled_wer"] = {n: pooled_from_counts(c) for n, c in counts.items()}
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("root", nargs="?", default=str(DEFAULT_ROOT))
    ap.add_argument("--model", default=None)
    ap.add_argument("--compute-type", default="int8")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "2")
    os.environ.setdefault("HF_HUB_OFFLINE", "1")
    res = measure(Path(args.root), args.model, args.compute_type)
    print(f"{'clip':8} " + " ".join(f"{n:>14}" for n in RESAMPLERS) + "  same words")
    for cid, row in res["clips"].items():
        wers = " ".join(f"{row[n]['wer']:14.3f}" for n in RESAMPLERS)
        same = ",".join(
            n for n in RESAMPLERS[1:] if row[n]["words"] == row["resample_poly"]["words"]
        )
        print(f"{cid:8} {wers}  {same or '-'} (as resample_poly)")
    print(f"{'pooled':8} " + " ".join(f"{res['pooled_wer'][n]:14.3f}" for n in RESAMPLERS))
    if args.json:
        Path(args.json).write_text(json.dumps(res, indent=2) + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
