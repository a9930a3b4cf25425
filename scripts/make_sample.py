"""Synthesise the embedded sample (``dnia/sample``) with espeak-ng, deterministically.

Usage::

    python scripts/make_sample.py [--out DIR]      # default: dnia/sample

Writes ``DIR/annotation.csv`` (the full release's columns), ``DIR/audio/*.wav``
(16 kHz mono PCM_16) and ``DIR/ground_truth.csv`` (every phrase's span and the
vocal cues put in, see ``dnia/sample/README.md``).  It does not write the
sample's README or its ``derived/`` tables.

Every clip is a list of phrases written for this project (no DNIA text).  Each
phrase is synthesised on its own by ``espeak-ng -w`` with its own prosody,
trimmed to its speech (first to last sample above 1 % of the phrase's peak),
and the phrases are joined with silent pauses of known length, so the start
and end of every phrase, and of every cue, are known to the sample exactly.

The cues of the VU clips:

``duration``
    a slowed phrase: espeak-ng's slowest rate (``-s 80``, words per minute;
    lower values are clamped to 80) plus a word gap (``-g``), against 175.
``loudness``
    a loudness drop: amplitude ``-a 12`` against 100 (about -20 dB).
``pitch``
    a pitch rise: espeak-ng's ``-p`` and SSML ``<prosody pitch=...>`` stop at
    ``-p 99`` (about +70 Hz over en-us's default voice), too little for the
    paper's 300 Hz threshold, so the phrase is spoken by a voice variant whose
    only attribute is a higher ``pitch`` (:data:`HIGH_VARIANT`): the script
    lays out a temporary espeak-ng data folder (links to the installed data
    plus that variant file) and passes it with ``--path``.

Pitch and loudness cue phrases start just after a whole second (the pause
before them is stretched) so that Algorithm 1's one-second grid holds a whole
cued second next to a whole plain one.

Levels: each clip is scaled to its target sample peak (:data:`CLIPS`): most
near 0 dBFS, one about -12 dBFS, one driven past full scale and clipped, like
the real release (so ``dnia validate`` has headroom and clipping findings).
Resampling 22050 -> 16000 Hz uses ``scipy.signal.resample_poly`` and
quantisation rounds to nearest, so a rerun with the same espeak-ng version
gives byte-identical files.
"""

from __future__ import annotations

import argparse
import csv
import io
import math
import os
import re
import shutil
import subprocess
import sys
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import soundfile as sf
from scipy.signal import resample_poly

from dnia.fsutil import atomic_write_bytes

REPO = Path(__file__).resolve().parent.parent
DEFAULT_OUT = REPO / "dnia" / "sample"

#: The output sample rate (Hz).  espeak-ng synthesises at 22050 Hz.
SAMPLE_RATE = 16000
ESPEAK_RATE = 22050
#: The espeak-ng voice of every plain phrase, and its default prosody.
VOICE = "en-us"
SPEED_WPM = 175
PITCH = 50
AMPLITUDE = 100
WORD_GAP = 0
#: The voice variant of the pitch-rise phrases (file name, espeak-ng ``pitch`` base and top, Hz).
HIGH_VARIANT = ("dnia_high", 420, 460)
#: espeak-ng speaks the high variant about 7 dB louder; this amplitude evens it out.
HIGH_AMPLITUDE = 40
#: Silence before the first phrase, between phrases and after the last, seconds.
LEAD_S = 0.5
PAUSE_S = 0.3
CUE_PAUSE_S = 0.15
TAIL_S = 0.5
#: A phrase is trimmed to its first and last sample above this fraction of its peak.
TRIM_FRACTION = 0.01
#: Pitch and loudness cue phrases start this long after a whole second.
GRID_OFFSET_S = 0.02
GRID_CUES = ("pitch", "loudness")

#: Prosody of each cue kind: espeak-ng voice, speed (wpm), pitch (-p), amplitude (-a),
#: word gap (-g, units of 10 ms at the default speed).
PROSODY: dict[str, dict[str, object]] = {
    "none": dict(voice=VOICE, speed=SPEED_WPM, pitch=PITCH, amplitude=AMPLITUDE, gap=WORD_GAP),
    "duration": dict(voice=VOICE, speed=80, pitch=PITCH, amplitude=AMPLITUDE, gap=2),
    "loudness": dict(voice=VOICE, speed=SPEED_WPM, pitch=PITCH, amplitude=12, gap=WORD_GAP),
    "pitch": dict(
        voice=f"{VOICE}+{HIGH_VARIANT[0]}",
        speed=SPEED_WPM,
        pitch=PITCH,
        amplitude=HIGH_AMPLITUDE,
        gap=WORD_GAP,
    ),
}

FALLBACK = "Ask another person near you for direction"
ASK = "ask other people for further instruction"


@dataclass(frozen=True)
class Clip:
    """One sample clip: its phrases (text, cue kind), options A-D, label and peak."""

    clip_id: str
    phrases: tuple[tuple[str, str], ...]
    options: tuple[str, str, str, str]
    answer: str
    #: Target sample peak in dBFS; ``None`` drives the clip 4 dB past full scale (clipped).
    peak_dbfs: float | None

    @property
    def transcription(self) -> str:
        return " ".join(text for text, _ in self.phrases)


def _plain(*texts: str) -> tuple[tuple[str, str], ...]:
    return tuple((t, "none") for t in texts)


CLIPS: tuple[Clip, ...] = (
    Clip(
        "LU_001",
        _plain(
            "Walk out of the elevator and turn right at the reception desk.",
            "Go down the hallway past the copy room,",
            "and then I think the mail room is maybe the second door on your left,",
            "or it might be the third one.",
        ),
        (
            "Walk out of the elevator and turn right at the reception desk, go down the hallway "
            "past the copy room, and the mail room is the second door on your left",
            "Walk out of the elevator and turn left at the reception desk, go down the hallway "
            "past the copy room, and the mail room is the second door on your left",
            f"Walk out of the elevator and turn right at the reception desk, go down the hallway "
            f"past the copy room, then {ASK}",
            "Walk out of the elevator and turn right at the reception desk, go down the hallway "
            "past the copy room, and the mail room is the third door on your left",
        ),
        "C",
        -0.3,
    ),
    Clip(
        "LU_002",
        _plain(
            "From the main entrance, go straight past the security desk.",
            "At the end of the hall, take a right, no, I mean a left,",
            "and the cafeteria is right behind the glass doors.",
        ),
        (
            "From the main entrance, go straight past the security desk, at the end of the hall "
            "take a left, and the cafeteria is behind the glass doors",
            f"From the main entrance, go straight past the security desk, at the end of the hall "
            f"{ASK}",
            "From the main entrance, go straight past the security desk, at the end of the hall "
            "take a right, and the cafeteria is behind the glass doors",
            "Turn around at the main entrance, at the end of the hall take a left, and the "
            "cafeteria is behind the glass doors",
        ),
        "B",
        None,
    ),
    Clip(
        "LU_003",
        _plain(
            "Um, so you go up the stairs to the second floor,",
            "uh, and then you turn left at the big color printer,",
            "and uh, the library is, um, somewhere at the end of the corridor.",
        ),
        (
            "Go up the stairs to the second floor, turn left at the color printer, and the library "
            "is at the end of the corridor",
            "Go up the stairs to the third floor, turn left at the color printer, and the library "
            "is at the end of the corridor",
            "Go up the stairs to the second floor, turn right at the color printer, and the "
            "library is at the end of the corridor",
            f"Go up the stairs to the second floor, turn left at the color printer, then {ASK}",
        ),
        "D",
        -0.8,
    ),
    Clip(
        "LU_004",
        _plain(
            "Take the elevator down to the basement and walk out.",
            "You probably turn left when you get out of the elevator,",
            "and the server room should be somewhere past the vending machines, I guess.",
        ),
        (
            "Take the elevator down to the basement, turn left when you get out, and the server "
            "room is past the vending machines",
            "Take the elevator down to the basement, turn right when you get out, and the server "
            "room is past the vending machines",
            f"Take the elevator down to the basement, then {ASK}",
            "Take the stairs up to the second floor, turn left, and the server room is past the "
            "vending machines",
        ),
        "C",
        -12.0,
    ),
    Clip(
        "LU_005",
        _plain(
            "Go past the conference room and take the second hallway,",
            "uh, sorry, the first hallway on the right.",
            "Lab A is, um, maybe the last door on that side, but I'm not sure.",
        ),
        (
            "Go past the conference room, take the first hallway on the right, and Lab A is the "
            "last door",
            f"Go past the conference room, take the first hallway on the right, then {ASK}",
            "Go past the conference room, take the second hallway on the right, and Lab A is the "
            "last door",
            "Go past the conference room, take the first hallway on the left, and Lab A is the "
            "last door",
        ),
        "B",
        -0.1,
    ),
    Clip(
        "VU_001",
        (
            ("Leave the library through the front door and turn left.", "none"),
            ("Walk straight until you reach the water fountain.", "none"),
            ("Then take the stairs down one floor to the lobby.", "loudness"),
            ("The copy room is the first door on your right, next to the printer.", "none"),
        ),
        (
            "Leave the library through the front door and turn left, walk straight to the water "
            "fountain, take the stairs down one floor to the lobby, and the copy room is the "
            "first door on your right, next to the printer",
            "Leave the library through the front door and turn right, walk straight to the water "
            "fountain, take the stairs down one floor to the lobby, and the copy room is the "
            "first door on your right, next to the printer",
            "Leave the library through the front door and turn left, walk straight to the water "
            "fountain, take the stairs up one floor, and the copy room is the first door on "
            "your right, next to the printer",
            f"Leave the library through the front door and turn left, walk straight to the water "
            f"fountain, then {ASK}",
        ),
        "D",
        -0.5,
    ),
    Clip(
        "VU_002",
        (
            ("Go out of the cafeteria and turn right at the vending machines.", "none"),
            ("Follow the hallway all the way to the end.", "none"),
            ("Turn left at the glass doors by the elevator.", "pitch"),
            ("The conference room is straight ahead, behind the tall plants.", "none"),
        ),
        (
            "Go out of the cafeteria and turn right at the vending machines, follow the hallway to "
            "the end, turn left at the glass doors by the elevator, and the conference room is "
            "straight ahead, behind the tall plants",
            "Go out of the cafeteria and turn left at the vending machines, follow the hallway to "
            "the end, turn left at the glass doors by the elevator, and the conference room is "
            "straight ahead, behind the tall plants",
            f"Go out of the cafeteria and turn right at the vending machines, follow the hallway "
            f"to the end, then {ASK}",
            "Go out of the cafeteria and turn right at the vending machines, follow the hallway to "
            "the end, turn right at the glass doors by the elevator, and the conference room is "
            "straight ahead, behind the tall plants",
        ),
        "C",
        -0.2,
    ),
    Clip(
        "VU_003",
        (
            ("From the reception desk, walk toward the elevators.", "none"),
            ("Then turn right just after the big printer.", "duration"),
            ("Go through the double doors, and Lab A is on your left.", "none"),
        ),
        (
            "From the reception desk, walk toward the elevators, turn right after the big printer, "
            "go through the double doors, and Lab A is on your left",
            f"From the reception desk, walk toward the elevators, then {ASK}",
            "From the reception desk, walk toward the elevators, turn left after the big printer, "
            "go through the double doors, and Lab A is on your left",
            "From the reception desk, walk away from the elevators, turn right after the big "
            "printer, go through the double doors, and Lab A is on your left",
        ),
        "B",
        -0.6,
    ),
    Clip(
        "VU_004",
        (
            ("Exit the mail room and go left down the hallway.", "none"),
            ("Take the first right turn after the lockers,", "duration"),
            ("walk past the coffee machine,", "none"),
            ("and go up the stairs to the third floor.", "pitch"),
            ("The library entrance is on your right, across from the elevators.", "none"),
        ),
        (
            "Exit the mail room and go left down the hallway, take the first right turn after the "
            "lockers, walk past the coffee machine, go up the stairs to the third floor, and the "
            "library entrance is on your right, across from the elevators",
            "Exit the mail room and go left down the hallway, take the first left turn after the "
            "lockers, walk past the coffee machine, go up the stairs to the third floor, and the "
            "library entrance is on your right, across from the elevators",
            f"Exit the mail room and go left down the hallway, take the first right turn after the "
            f"lockers, walk past the coffee machine, and at the stairs {ASK}",
            f"Exit the mail room and go left down the hallway, then {ASK}",
        ),
        "D",
        -0.4,
    ),
    Clip(
        "VU_005",
        (
            ("Start at the main entrance and walk straight to the reception desk.", "none"),
            ("Turn left and follow the blue carpet.", "none"),
            ("Go past the meeting rooms to the end of the hall.", "loudness"),
            ("The server room is the gray door on your left, right after the fire exit.", "none"),
        ),
        (
            "Start at the main entrance and walk to the reception desk, turn left and follow the "
            "blue carpet, go past the meeting rooms to the end of the hall, and the server room is "
            "the gray door on your left, right after the fire exit",
            "Start at the main entrance and walk to the reception desk, turn right and follow the "
            "blue carpet, go past the meeting rooms to the end of the hall, and the server room is "
            "the gray door on your left, right after the fire exit",
            "Start at the main entrance and walk to the reception desk, turn left and follow the "
            "blue carpet, go past the meeting rooms, and the server room is the gray door on "
            "your right, right after the fire exit",
            f"Start at the main entrance and walk to the reception desk, turn left and follow the "
            f"blue carpet, then {ASK}",
        ),
        "D",
        -0.9,
    ),
)

#: Columns of ``annotation.csv`` (the full release's layout).
ANNOTATION_COLUMNS = ("audio_name", "type", "transcription", "choices", "annotation")
#: Columns of ``ground_truth.csv`` (documented in ``dnia/sample/README.md``).
GROUND_TRUTH_COLUMNS = (
    "clip_id",
    "phrase_index",
    "text",
    "cue",
    "start_s",
    "end_s",
    "voice",
    "voice_pitch_hz",
    "speed_wpm",
    "pitch_adjust",
    "amplitude",
    "word_gap",
    "espeak_ng",
)


class SampleError(Exception):
    """A reason the sample cannot be made (one line)."""


def espeak_version(exe: str) -> tuple[str, Path]:
    """The installed espeak-ng's version and data folder, from ``espeak-ng --version``."""
    try:
        out = subprocess.run([exe, "--version"], capture_output=True, text=True, check=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        raise SampleError(f"{exe} --version failed ({exc}); expected a working espeak-ng") from None
    m = re.search(r"text-to-speech:\s*(\S+)\s+Data at:\s*(.+)", out)
    if not m:
        raise SampleError(f"cannot read the version and data folder from {exe!r}: {out.strip()!r}")
    return m.group(1), Path(m.group(2).strip())


def find_espeak() -> str:
    """The espeak-ng executable on PATH, or a clear error."""
    exe = shutil.which("espeak-ng")
    if exe is None:
        raise SampleError(
            "espeak-ng not found on PATH; install it (Debian/Ubuntu: apt-get install espeak-ng) "
            "to synthesise the sample"
        )
    return exe


def data_folder_with_variant(system_data: Path, work: Path) -> Path:
    """A folder for ``espeak-ng --path``: links to the installed data plus :data:`HIGH_VARIANT`."""
    dst = work / "espeak-ng-data"
    (dst / "voices" / "!v").mkdir(parents=True)
    for entry in sorted(system_data.iterdir()):
        if entry.name != "voices":
            os.symlink(entry, dst / entry.name)
    for entry in sorted((system_data / "voices").iterdir()):
        if entry.name != "!v":
            os.symlink(entry, dst / "voices" / entry.name)
    variants = system_data / "voices" / "!v"
    if variants.is_dir():
        for entry in sorted(variants.iterdir()):
            os.symlink(entry, dst / "voices" / "!v" / entry.name)
    name, lo, hi = HIGH_VARIANT
    (dst / "voices" / "!v" / name).write_text(
        f"language variant\nname {name}\npitch {lo} {hi}\n", encoding="ascii"
    )
    return work


def synthesise(
    exe: str, path: Path, text: str, prosody: dict[str, object], out: Path
) -> np.ndarray:
    """One phrase as float64 samples at :data:`ESPEAK_RATE`, trimmed to its speech."""
    cmd = [
        exe,
        f"--path={path}",
        "-v",
        str(prosody["voice"]),
        "-s",
        str(prosody["speed"]),
        "-p",
        str(prosody["pitch"]),
        "-a",
        str(prosody["amplitude"]),
        "-g",
        str(prosody["gap"]),
        "-z",
        "-w",
        str(out),
        text,
    ]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0 or not out.is_file():
        raise SampleError(f"espeak-ng failed on {text!r}: {proc.stderr.strip() or proc.returncode}")
    x, sr = sf.read(out, dtype="float64")
    if sr != ESPEAK_RATE or x.ndim != 1:
        raise SampleError(
            f"espeak-ng wrote {sr} Hz, {x.ndim}-D audio; expected {ESPEAK_RATE} Hz mono"
        )
    loud = np.flatnonzero(np.abs(x) > TRIM_FRACTION * np.abs(x).max())
    if loud.size == 0:
        raise SampleError(f"espeak-ng produced silence for {text!r}")
    return x[loud[0] : loud[-1] + 1]


def render(
    exe: str, path: Path, clip: Clip, work: Path
) -> tuple[np.ndarray, list[tuple[float, float]]]:
    """A clip's 16 kHz float samples (before levels) and each phrase's (start, end) in seconds.

    The phrases follow each other with :data:`PAUSE_S` of silence (:data:`CUE_PAUSE_S`
    before a pitch or loudness cue).  The silence before the first phrase is
    :data:`LEAD_S`, stretched by up to a second so that the clip's first pitch
    or loudness cue starts :data:`GRID_OFFSET_S` after a whole second.
    """
    phrases = [
        synthesise(exe, path, text, PROSODY[cue], work / f"{clip.clip_id}_{i}.wav")
        for i, (text, cue) in enumerate(clip.phrases)
    ]
    offsets = []
    pos = 0
    for i, ((_, cue), x) in enumerate(zip(clip.phrases, phrases)):
        if i:
            pos += round((CUE_PAUSE_S if cue in GRID_CUES else PAUSE_S) * ESPEAK_RATE)
        offsets.append(pos)
        pos += x.size
    lead = round(LEAD_S * ESPEAK_RATE)
    cued = [off for (_, cue), off in zip(clip.phrases, offsets) if cue in GRID_CUES]
    if cued:
        start = (lead + cued[0]) / ESPEAK_RATE
        lead = round((math.ceil(start) + GRID_OFFSET_S) * ESPEAK_RATE) - cued[0]
    y = np.zeros(lead + pos + round(TAIL_S * ESPEAK_RATE))
    spans = []
    for off, x in zip(offsets, phrases):
        y[lead + off : lead + off + x.size] = x
        spans.append(((lead + off) / ESPEAK_RATE, (lead + off + x.size) / ESPEAK_RATE))
    return resample_poly(y, SAMPLE_RATE, ESPEAK_RATE), spans


def to_pcm16(y: np.ndarray, peak_dbfs: float | None) -> np.ndarray:
    """Scale to the target sample peak (``None``: 4 dB past full scale, clipped) and quantise."""
    peak = np.abs(y).max()
    target = 10 ** ((4.0 if peak_dbfs is None else peak_dbfs) / 20)
    q = np.round(y * (target / peak) * 32768.0)
    return np.clip(q, -32768, 32767).astype("<i2")


def wav_bytes(samples: np.ndarray) -> bytes:
    buf = io.BytesIO()
    sf.write(buf, samples, SAMPLE_RATE, subtype="PCM_16", format="WAV")
    return buf.getvalue()


def csv_text(header: tuple[str, ...], rows: list[dict[str, object]]) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=header, lineterminator="\n")
    w.writeheader()
    w.writerows(rows)
    return buf.getvalue()


def _write(path: Path, data: bytes) -> None:
    """Write atomically, readable by all (package data), as a checkout would have it."""
    atomic_write_bytes(path, data)
    os.chmod(path, 0o644)


def make(out: Path) -> list[str]:
    """Write the sample into ``out``; returns one summary line per clip."""
    exe = find_espeak()
    version, system_data = espeak_version(exe)
    audio = out / "audio"
    names = {f"{c.clip_id}.wav" for c in CLIPS}
    if audio.is_dir():
        stray = sorted(p.name for p in audio.iterdir() if p.name not in names)
        if stray:
            raise SampleError(
                f"{audio} holds files the sample does not ({', '.join(stray)}); "
                "remove them or choose another --out"
            )
    audio.mkdir(parents=True, exist_ok=True)
    ann_rows: list[dict[str, object]] = []
    gt_rows: list[dict[str, object]] = []
    lines = []
    with tempfile.TemporaryDirectory(prefix="dnia-sample-") as tmp:
        work = Path(tmp)
        path = data_folder_with_variant(system_data, work / "data")
        for clip in CLIPS:
            y, spans = render(exe, path, clip, work)
            pcm = to_pcm16(y, clip.peak_dbfs)
            _write(audio / f"{clip.clip_id}.wav", wav_bytes(pcm))
            kind = clip.clip_id.split("_")[0]
            options = [*clip.options, FALLBACK]
            ann_rows.append(
                {
                    "audio_name": f"{clip.clip_id}.wav",
                    "type": kind,
                    "transcription": clip.transcription,
                    "choices": "\n".join(f"{k}: {o}" for k, o in zip("ABCDE", options)),
                    "annotation": clip.answer,
                }
            )
            for i, ((text, cue), (start, end)) in enumerate(zip(clip.phrases, spans)):
                p = PROSODY[cue]
                gt_rows.append(
                    {
                        "clip_id": clip.clip_id,
                        "phrase_index": i,
                        "text": text,
                        "cue": cue,
                        "start_s": f"{start:.3f}",
                        "end_s": f"{end:.3f}",
                        "voice": p["voice"],
                        "voice_pitch_hz": f"{HIGH_VARIANT[1]}-{HIGH_VARIANT[2]}"
                        if cue == "pitch"
                        else "",
                        "speed_wpm": p["speed"],
                        "pitch_adjust": p["pitch"],
                        "amplitude": p["amplitude"],
                        "word_gap": p["gap"],
                        "espeak_ng": version,
                    }
                )
            peak = np.abs(pcm.astype(np.int32)).max() / 32768.0
            lines.append(
                f"{clip.clip_id}: {pcm.size / SAMPLE_RATE:.2f} s, peak {20 * math.log10(peak):.2f} "
                f"dBFS, {sum(1 for _, c in clip.phrases if c != 'none')} cues"
            )
    _write(out / "annotation.csv", csv_text(ANNOTATION_COLUMNS, ann_rows).encode("utf-8"))
    _write(out / "ground_truth.csv", csv_text(GROUND_TRUTH_COLUMNS, gt_rows).encode("utf-8"))
    lines.append(f"espeak-ng {version}; wrote {out}")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", default=str(DEFAULT_OUT), help="output root (default dnia/sample)")
    args = ap.parse_args(argv)
    try:
        for line in make(Path(args.out)):
            print(line, file=sys.stderr)
    except SampleError as exc:
        print(f"make_sample: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
