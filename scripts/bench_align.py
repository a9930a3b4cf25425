"""Real-time factor of each word aligner available offline, on the real clips, side by side.

    .venv/bin/python scripts/bench_align.py [--root ../shared/dnia/early] [--threads 2]
        [--repeat 1] [--align-model PATH]

For every clip of ROOT that has audio, each aligner times the release
transcription (``Aligner.align``); faster-whisper's own transcription with
``word_timestamps=True`` (``transcribe``, what a user would run without
dnia) is timed beside it as the obvious alternative.  Model loading is
timed apart and left out of the real-time factors; one warm-up clip runs
first.  whisperx needs a wav2vec2 model: its English default is used where
torch's hub cache holds it, or ``--align-model PATH``; otherwise it is
skipped with a note (its download is not reachable offline).

Printed: per aligner the audio seconds, wall seconds, x real time
(audio / wall) and load time; last, the ratio of faster-whisper forced
alignment to faster-whisper's own transcription with word times.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(REPO))


def _clips(root_path: Path):
    import soundfile as sf

    from dnia.root import open_root

    root = open_root(root_path)
    out = []
    for record in root.records():
        path = root.audio_path(record)
        if path.is_file():
            samples, sr = sf.read(path, dtype="float32", always_2d=True)
            out.append((record, samples[:, 0].copy(), int(sr)))
    return out


def _run(fn, clips, repeat: int) -> tuple[float, float]:
    """(audio seconds, wall seconds) of ``fn(samples, sr, text)`` over the clips, after a warm-up."""
    record, samples, sr = clips[0]
    fn(samples, sr, record.transcription)
    audio = wall = 0.0
    for _ in range(repeat):
        for record, samples, sr in clips:
            t0 = time.perf_counter()
            fn(samples, sr, record.transcription)
            wall += time.perf_counter() - t0
            audio += len(samples) / sr
    return audio, wall


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--root", type=Path, default=REPO.parent / "shared" / "dnia" / "early")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument("--repeat", type=int, default=1)
    parser.add_argument("--align-model", default=None, help="wav2vec2 folder for whisperx")
    args = parser.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    os.environ.setdefault("HF_HUB_OFFLINE", "1")

    from dnia.align import get_aligner
    from dnia.errors import DniaError

    if not (args.root / "annotation.csv").is_file():
        print(f"no DNIA root at {args.root}: nothing to measure")
        return 0
    clips = _clips(args.root)
    if not clips:
        print(f"{args.root} has no audio: nothing to measure")
        return 0
    total = sum(len(s) / sr for _, s, sr in clips)
    print(
        f"{len(clips)} clips, {total:.1f} s of audio, {args.threads} threads, "
        f"repeat {args.repeat} (shared CPU: timings are noisy)"
    )

    rows: list[tuple[str, float, float, float]] = []
    notes: list[str] = []

    def measure(label: str, make, method: str) -> None:
        t0 = time.perf_counter()
        try:
            aligner = make()
        except DniaError as exc:
            notes.append(f"{label}: skipped ({exc})")
            return
        load = time.perf_counter() - t0
        if method == "align":
            fn = aligner.align
        else:

            def fn(samples, sr, _text):
                return aligner.transcribe(samples, sr)

        audio, wall = _run(fn, clips, args.repeat)
        rows.append((label, audio, wall, load))

    measure(
        "faster-whisper forced alignment (dnia)",
        lambda: get_aligner("faster-whisper", threads=args.threads),
        "align",
    )
    measure(
        "faster-whisper transcribe, word times",
        lambda: get_aligner("faster-whisper", threads=args.threads),
        "transcribe",
    )
    measure("pocketsphinx forced alignment", lambda: get_aligner("pocketsphinx"), "align")
    measure(
        "whisperx forced alignment",
        lambda: get_aligner("whisperx", align_model=args.align_model, threads=args.threads),
        "align",
    )

    width = max(len(r[0]) for r in rows) if rows else 10
    print(
        f"{'aligner':<{width}}  {'audio s':>8}  {'wall s':>8}  {'x real time':>11}  {'load s':>7}"
    )
    for label, audio, wall, load in rows:
        print(f"{label:<{width}}  {audio:8.1f}  {wall:8.2f}  {audio / wall:11.1f}  {load:7.2f}")
    for note in notes:
        print(note)
    speeds = {label: audio / wall for label, audio, wall, _ in rows}
    forced = speeds.get("faster-whisper forced alignment (dnia)")
    own = speeds.get("faster-whisper transcribe, word times")
    if forced and own:
        print(f"ratio forced alignment / own transcription with word times: {forced / own:.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
