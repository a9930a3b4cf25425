"""Benchmark ``dnia decide`` stage by stage, beside faster-whisper's own call, in one run.

Usage::

    python scripts/bench_decide.py [--repeat 3] [--clips DIR] [--model hf:smollm2]
                                   [--generator hf:smollm2]

Per clip, after one warm-up run of the whole method (models loaded, first
calls paid), ``--repeat`` runs of :class:`dnia.Decider` with the five choices
given, each stage timed by the decider itself (``timings_s``):

``transcribe``   Whisper tiny.en (the bundled model, beam 5, the paper's
                 initial prompt, word timestamps), including the resampling
                 of the clip to 16 kHz;
``align``        the transcript's words take Whisper's word times;
``cues``         Algorithm 1 and the durations on the clip;
``score``        SmolLM2-135M-Instruct, float32, the paper's prompt (mode
                 cues-noreason), for a clip never seen, in two states: *cold*,
                 every token computed (no key/value cache kept), and *warm*,
                 as :meth:`dnia.Decider.load` leaves the decider: the tokens
                 every decision's prompt shares (the system prompt) kept
                 computed, the clip's own tokens computed.

Beside it, the obvious alternative for the front half: faster-whisper's own
``WhisperModel.transcribe(audio_16k, word_timestamps=True, beam_size=5,
initial_prompt=PAPER_PROMPT)`` of the same clip with the same model, compute
type and threads (the audio handed over already at 16 kHz, so its time holds
no resampling: the comparison is, if anything, unfair to dnia).

With ``--generator`` the reasoning-and-choices stage (the paper's stage 1,
constrained JSON) is timed too, on the first clip, and reported apart.

Printed per clip: median seconds of each stage and of faster-whisper's call;
then the medians over clips and, last, the ratio
``(transcribe + align + cues) / faster-whisper's own call`` (goal: at most
1.15) and the warm score stage of a new clip (goal: under 1 s), with the
prompt's tokens and the new ones per clip.  What ``small`` costs is
printed where that model is found (Hugging Face cache), else why not.

The clips default to ``../shared/dnia/early/audio`` (real 48 kHz
recordings), else the embedded sample's audio.  The machine is shared:
timings are noisy, the ratio less so.
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("HF_HUB_OFFLINE", "1")

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))

from dnia.align.signal import to_model_rate  # noqa: E402
from dnia.audio.decode import load_mono  # noqa: E402
from dnia.decision import Decider  # noqa: E402
from dnia.errors import DniaError  # noqa: E402
from dnia.paths import sample_root  # noqa: E402
from dnia.vocabulary import PAPER_PROMPT  # noqa: E402

CHOICES = [
    "Follow the instruction as given",
    "Follow the first part, then ask other people for further instruction",
    "Take the other turn at the uncertain point",
    "Follow the instruction and ask again where the speaker hesitated",
    "Ask another person near you for direction",
]


def _default_clips() -> Path:
    real = REPO.parent / "shared" / "dnia" / "early" / "audio"
    return real if real.is_dir() else sample_root() / "audio"


def _own_call(model, x16, beam: int) -> float:
    """Seconds of faster-whisper's own transcribe with word timestamps (the generator drained)."""
    import ctranslate2

    ctranslate2.set_random_seed(0)
    t0 = time.perf_counter()
    segments, _ = model.transcribe(
        x16,
        language="en",
        beam_size=beam,
        word_timestamps=True,
        initial_prompt=PAPER_PROMPT,
        vad_filter=False,
    )
    for seg in segments:
        _ = seg.words
    return time.perf_counter() - t0


def _cold(decider: Decider, clip) -> dict:
    """One run's timings with no key/value cache kept: every token of the prompt computed."""
    decider.scorer.forget_prefixes()
    return decider(clip.samples, clip.sample_rate, choices=CHOICES).timings_s


def _warm(decider: Decider, clip) -> dict:
    """One run's timings as a loaded decider meets a clip never seen: only the shared prompt
    kept (the caches of this clip's earlier runs dropped, the shared prompt computed again)."""
    decider.scorer.forget_prefixes()
    decider.load()
    return decider(clip.samples, clip.sample_rate, choices=CHOICES).timings_s


def _tokens(decider: Decider, decision) -> tuple[int, int]:
    """The scoring prompt's tokens and those not shared with every decision's prompt."""
    (item,) = decider.scoring_prompts(
        decision.transcript, decision.cues, decision.reasoning, decision.choices
    )
    total = len(decider.scorer.encode(item.prompt))
    return total, total - decider.shared_prompt_tokens


def _small_cost(x16) -> str:
    """What Whisper small costs on one clip here, or why it cannot be measured."""
    from dnia.align.faster_whisper_backend import FasterWhisperAligner

    try:
        small = FasterWhisperAligner("small")
    except DniaError as exc:
        return f"not measured: {exc}"
    small.transcribe(x16, 16000, initial_prompt=PAPER_PROMPT)
    t0 = time.perf_counter()
    small.transcribe(x16, 16000, initial_prompt=PAPER_PROMPT)
    return f"{time.perf_counter() - t0:.2f} s for the transcription of the first clip"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--clips", type=Path, default=None)
    ap.add_argument("--model", default="hf:smollm2")
    ap.add_argument("--generator", default=None)
    args = ap.parse_args()
    folder = args.clips or _default_clips()
    paths = sorted(p for p in folder.iterdir() if p.suffix.lower() in (".wav", ".flac"))
    if not paths:
        print(f"no audio in {folder}", file=sys.stderr)
        return 2
    t0 = time.perf_counter()
    decider = Decider(args.model, lazy=False)
    load_s = time.perf_counter() - t0
    from faster_whisper import WhisperModel

    aligner = decider.aligner.whisper
    own = WhisperModel(
        aligner.source.location,
        device="cpu",
        compute_type=aligner.compute_type,
        cpu_threads=aligner.threads,
        local_files_only=True,
    )
    print(
        f"whisper {aligner.source.name} ({aligner.compute_type}, {aligner.threads} threads, "
        f"beam {aligner.beam_size}); scorer {args.model}; Decider(lazy=False) loaded in "
        f"{load_s:.1f} s; {args.repeat} runs per clip after a warm-up"
    )
    head = f"{'clip':<10}{'dur s':>7}{'transcribe':>11}{'align':>8}{'cues':>7}{'front':>8}"
    print(head + f"{'fw own':>8}{'ratio':>7}{'cold':>7}{'warm':>7}{'tokens':>8}{'new':>5}")
    fronts, owns, scores, colds = [], [], [], []
    first16 = None
    for path in paths:
        clip = load_mono(path)
        x16 = to_model_rate(clip.samples, clip.sample_rate)
        first16 = first16 if first16 is not None else x16
        first = decider(clip.samples, clip.sample_rate, choices=CHOICES)  # warm-up
        _own_call(own, x16, aligner.beam_size)
        runs, cold = [], []
        for _ in range(args.repeat):  # interleaved: a warm run, then a cold one
            runs.append(_warm(decider, clip))
            cold.append(_cold(decider, clip)["score"])
        own_s = statistics.median(_own_call(own, x16, aligner.beam_size) for _ in runs)
        med = {k: statistics.median(r[k] for r in runs) for k in ("transcribe", "align", "cues")}
        score, cold_s = statistics.median(r["score"] for r in runs), statistics.median(cold)
        front = med["transcribe"] + med["align"] + med["cues"]
        total, new = _tokens(decider, first)
        fronts.append(front)
        owns.append(own_s)
        scores.append(score)
        colds.append(cold_s)
        print(
            f"{path.stem:<10}{clip.samples.size / clip.sample_rate:>7.1f}"
            f"{med['transcribe']:>11.3f}{med['align']:>8.4f}{med['cues']:>7.3f}{front:>8.3f}"
            f"{own_s:>8.3f}{front / own_s:>7.2f}{cold_s:>7.3f}{score:>7.3f}{total:>8}{new:>5}"
        )
    if args.generator:
        gen = Decider(args.model, generator=args.generator)
        clip = load_mono(paths[0])
        gen(clip.samples, clip.sample_rate)  # warm-up
        t = gen(clip.samples, clip.sample_rate).timings_s
        print(f"generation (stage 1, {args.generator}, {paths[0].stem}): {t['generate']:.2f} s")
    print(f"whisper small: {_small_cost(first16)}")
    front, own_s, score, cold_s = (statistics.median(v) for v in (fronts, owns, scores, colds))
    print(
        f"median over {len(paths)} clips: front half {front:.3f} s, faster-whisper's own call "
        f"{own_s:.3f} s, score of a new clip cold {cold_s:.3f} s, warm {score:.3f} s "
        f"(goal under 1 s; {decider.shared_prompt_tokens} shared tokens kept)"
    )
    print(
        f"front half (transcribe + align + cues) / faster-whisper's own call: "
        f"{front / own_s:.2f}x (goal at most 1.15x)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
