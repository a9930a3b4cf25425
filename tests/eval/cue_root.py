"""A small DNIA root with the cue stage's tables written in the test (no aligner needed).

Three 12 s clips (speech-like audio from ``tests.synth``), and derived
``frames`` and ``cues`` tables: per-second loudness 0.10 for the first six
seconds and 0.14 after (a 0.04 step at t = 7 s, above theta_l = 0.03 and below
0.05), pitch a flat 150 Hz (no pitch cue).  The cue text is rendered by the cue
engineer's :func:`dnia.cues.text.render_cue_text` from Algorithm 1's result on
those frames, with one Duration line per sub-instruction.
"""

from __future__ import annotations

from pathlib import Path

from dnia.cues import detect_from_frames, split_sub_instructions
from dnia.cues.text import render_cue_text
from dnia.fsutil import sha256_file
from dnia.store import make_provenance, write_table
from dnia.tables import table_from_rows
from tests.synth import choices_text, make_root, row

TEXTS = {
    "LU_001": "Go straight, and maybe turn left at the library, and you will see the lab.",
    "LU_002": "Take a right, uh, I mean take a left, and then you will see the cafeteria.",
    "VU_001": "Go down the hall, turn right at the gym, and the kitchen is on your left.",
}
LABELS = {"LU_001": "B", "LU_002": "D", "VU_001": "A"}
DURATION_S = 12.0


def frames_rows(clip_id: str) -> list[dict]:
    return [
        {"clip_id": clip_id, "t": float(t), "loudness": 0.10 if t <= 6 else 0.14, "pitch_hz": 150.0}
        for t in range(1, 13)
    ]


def make_cue_root(base: Path, *, with_cues: bool = True) -> Path:
    """The root described in the module docstring, at ``base``."""
    rows = [
        row(
            cid,
            transcription=text,
            annotation=LABELS[cid],
            choices=choices_text(
                [
                    f"{text.rstrip('.')} (A)",
                    "Go straight and ask other people for further instruction",
                    "Turn back and take the second left",
                    "Go straight, then ask another person for detailed guidance",
                    "Ask another person near you for direction",
                ]
            ),
        )
        for cid, text in TEXTS.items()
    ]
    root = make_root(base, rows)
    if not with_cues:
        return root
    shas = {cid: sha256_file(root / "audio" / f"{cid}.wav") for cid in TEXTS}
    frames = [r for cid in TEXTS for r in frames_rows(cid)]
    durations = dict.fromkeys(TEXTS, DURATION_S)
    found = detect_from_frames(frames, durations=durations)
    cue_rows = []
    for cid, text in TEXTS.items():
        pieces = split_sub_instructions(text)
        step = DURATION_S / len(pieces)
        segs = [(p, i * step, (i + 1) * step) for i, p in enumerate(pieces)]
        det = found[cid]
        cue_rows.append(
            {
                "clip_id": cid,
                "loudness_time": det.loudness.time if det.loudness else None,
                "loudness_delta": det.loudness.delta if det.loudness else None,
                "loudness_direction": det.loudness.direction if det.loudness else None,
                "pitch_time": None,
                "pitch_delta": None,
                "pitch_direction": None,
                "loudness_threshold": 0.03,
                "pitch_threshold_hz": 300.0,
                "edge_exclusion_s": 3.0,
                "cue_text": render_cue_text(
                    loudness_time=det.loudness.time if det.loudness else None,
                    loudness_direction=det.loudness.direction if det.loudness else None,
                    pitch_time=None,
                    segments=segs,
                ),
            }
        )
    common = {"audio_sha256": shas, "durations_s": durations}
    derived = root / "derived"
    write_table(
        derived / "frames.parquet",
        table_from_rows("frames", frames),
        make_provenance("frames", **common),
    )
    write_table(
        derived / "cues.parquet",
        table_from_rows("cues", cue_rows),
        make_provenance("cues", **common),
    )
    return root
