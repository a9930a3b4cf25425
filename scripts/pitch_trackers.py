"""How often Algorithm 1's pitch cue fires with each ``--pitch-tracker``, as a Markdown table.

Usage::

    python scripts/pitch_trackers.py dnia/sample ../shared/dnia/early \\
        [--trackers praat,piptrack,yin,pyin-filled] [--thresholds 300,500]

Each PATH is a group of clips: a WAV file, or a folder whose ``*.wav`` files
(in it or below it, e.g. a root's ``audio/``) are the group.  Every clip is
measured once per tracker (:func:`dnia.cues.features.measure`, the frames
``dnia precompute-cues --pitch-tracker NAME`` would write) and Algorithm 1
(:func:`dnia.cues.detect.detect_cues`, first and last 3 s ignored) is run at
each threshold theta_p (Hz).  A cell is ``k/n``: the clips of the group whose
cue block would say "Large pitch change", of the group's n clips.  With
``--per-clip`` it also prints each clip's largest per-second change (Hz,
outside the edges) by tracker.

Prints the table on stdout (progress on stderr).  Exit 0; 2 when a path is
missing or holds no WAV file, or a name of ``--trackers`` is unknown.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
from pathlib import Path


def _clips(path: Path) -> list[Path]:
    """The WAV files of one PATH argument, sorted."""
    if path.is_file():
        return [path]
    return sorted(p for p in path.rglob("*") if p.is_file() and p.suffix.lower() == ".wav")


def _largest_change(path: Path, tracker: str) -> float:
    """The largest consecutive-second pitch change of a clip outside the edges (Hz; 0: none)."""
    from dnia.audio.decode import load_mono
    from dnia.cues.detect import detect_cues
    from dnia.cues.features import FeatureSettings, measure

    clip = load_mono(path)
    s = measure(clip.samples, clip.sample_rate, FeatureSettings(pitch_tracker=tracker))
    found = detect_cues(s.t, s.loudness, s.pitch_hz, duration_s=s.duration_s, pitch_threshold_hz=0)
    return found.pitch.delta if found.pitch is not None else 0.0


def _table(
    groups: dict[str, list[Path]],
    trackers: list[str],
    thresholds: list[float],
    per_clip: bool,
) -> list[str]:
    """The Markdown lines: one row per tracker, one column per group and threshold."""
    largest: dict[tuple[str, Path], float] = {}
    for tracker in trackers:
        for clips in groups.values():
            for clip in clips:
                print(f"{tracker}: {clip}", file=sys.stderr, flush=True)
                largest[tracker, clip] = _largest_change(clip, tracker)
    heads = [f"{g} ({len(c)} clips), {t:g} Hz" for g, c in groups.items() for t in thresholds]
    lines = [
        "| tracker | " + " | ".join(heads) + " |",
        "|---|" + "---|" * len(heads),
    ]
    for tracker in trackers:
        cells = [
            f"{sum(largest[tracker, c] > t for c in clips)}/{len(clips)}"
            for clips in groups.values()
            for t in thresholds
        ]
        lines.append(f"| `{tracker}` | " + " | ".join(cells) + " |")
    if per_clip:
        lines += ["", "| group | clip | " + " | ".join(trackers) + " |"]
        lines.append("|---|---|" + "---|" * len(trackers))
        for group, clips in groups.items():
            for clip in clips:
                cells = [f"{largest[tr, clip]:.0f}" for tr in trackers]
                lines.append(f"| {group} | {clip.stem} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("paths", nargs="+", help="WAV files or folders of them, one group each")
    ap.add_argument("--trackers", default=None, help="comma-separated (default: all)")
    ap.add_argument("--thresholds", default="300,500", help="theta_p values, Hz, comma-separated")
    ap.add_argument("--per-clip", action="store_true", help="also each clip's largest change")
    args = ap.parse_args(argv)
    os.environ.setdefault("OMP_NUM_THREADS", "2")

    from dnia.cues.trackers import PITCH_TRACKERS

    trackers = args.trackers.split(",") if args.trackers else list(PITCH_TRACKERS)
    unknown = [t for t in trackers if t not in PITCH_TRACKERS]
    if unknown:
        print(
            f"--trackers: unknown {', '.join(unknown)}; expected {', '.join(PITCH_TRACKERS)}",
            file=sys.stderr,
        )
        return 2
    try:
        thresholds = [float(t) for t in args.thresholds.split(",")]
    except ValueError:
        print(
            f"--thresholds: expected numbers in Hz separated by commas, not {args.thresholds!r}",
            file=sys.stderr,
        )
        return 2
    if not all(math.isfinite(t) and t >= 0 for t in thresholds):
        print(
            f"--thresholds: expected finite numbers >= 0 (Hz), not {args.thresholds!r}",
            file=sys.stderr,
        )
        return 2
    groups: dict[str, list[Path]] = {}
    for arg in args.paths:
        clips = _clips(Path(arg))
        if not clips:
            print(f"{arg}: no WAV file there (expected a .wav file or a folder holding some)")
            return 2
        groups[arg] = clips
    print("\n".join(_table(groups, trackers, thresholds, args.per_clip)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
