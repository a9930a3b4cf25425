"""Measure an audio file: checksum, format, level, clipping, silence, damage.

One read of the file's bytes gives the sha256 and the decoded samples; every
level measurement then runs on the samples in their stored integer format
(no float copy for PCM), so a 20 s clip at 48 kHz is measured in a few
milliseconds.

Levels are in dBFS relative to full scale: for PCM, full scale is 2**(bits-1)
(32768 for 16-bit, as libsndfile and soundfile scale), for float files 1.0.
"""

from __future__ import annotations

import hashlib
import io
import math
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import soundfile as sf

from dnia.audio.wav import iter_chunks, pcm16_view

#: A clip whose sample peak is below this level (dBFS) counts as all-silent:
#: nothing but dither or noise, so no gain should be applied to it.
SILENT_BELOW_DBFS = -60.0

#: A run of at least this many consecutive full-scale samples counts as clipping.
CLIP_RUN = 2

_INT_DTYPES = {"PCM_16": ("int16", 16), "PCM_24": ("int32", 32), "PCM_32": ("int32", 32)}

#: The containers (libsndfile's major format names) each audio extension may hold.
EXTENSION_FORMATS: dict[str, frozenset[str]] = {
    ".wav": frozenset({"WAV", "WAVEX", "RF64"}),
    ".flac": frozenset({"FLAC"}),
    ".ogg": frozenset({"OGG"}),
    ".aiff": frozenset({"AIFF"}),
    ".aif": frozenset({"AIFF"}),
}

#: How a message names a container that the file's bytes show.
_CONTAINER_NAMES = {"WAVEX": "WAV", "MP3": "MPEG audio (MP3)", "OGG": "Ogg"}


@dataclass
class AudioFacts:
    """What one audio file holds.

    Attributes
    ----------
    sha256, bytes:
        Checksum and size of the file.
    sample_rate, channels, frames, subtype, format:
        As the file's header (libsndfile) reports them.  For a file that
        libsndfile cannot open, ``format`` is the container its first bytes
        show (:func:`sniff_container`), or None.
    duration_s:
        frames / sample_rate, in seconds.
    peak:
        Sample peak over all channels, as a fraction of full scale (0..1, or
        above 1 for float files that exceed full scale).
    peak_dbfs:
        ``20 log10(peak)``; ``None`` for an all-zero file.
    clipped_samples, clipped_runs:
        Samples at full scale in runs of at least :data:`CLIP_RUN`, and how
        many such runs.
    nonfinite:
        NaN or Inf samples (float files only).
    silent:
        Peak below :data:`SILENT_BELOW_DBFS`.
    problems:
        Damage found (truncated data chunk, a decode that stopped early), as
        ``(check, message)`` pairs.
    """

    path: str
    sha256: str
    bytes: int
    sample_rate: int | None = None
    channels: int | None = None
    frames: int | None = None
    subtype: str | None = None
    format: str | None = None
    duration_s: float | None = None
    peak: float | None = None
    peak_dbfs: float | None = None
    clipped_samples: int = 0
    clipped_runs: int = 0
    nonfinite: int = 0
    silent: bool = False
    readable: bool = True
    problems: list[tuple[str, str]] = field(default_factory=list)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


def full_scale(subtype: str | None) -> float:
    """Full-scale magnitude of a subtype in the units soundfile returns for its dtype."""
    if subtype == "PCM_16":
        return 32768.0
    if subtype in ("PCM_24", "PCM_32"):
        return 2147483648.0  # soundfile returns 24-bit as left-justified int32
    return 1.0


def read_native(data: bytes | Path | str) -> tuple[np.ndarray, int, str]:
    """Decode audio into its native sample type, shape (frames, channels).

    Returns ``(samples, sample_rate, subtype)``: int16 for PCM_16, int32
    (left-justified) for PCM_24/32, float32/float64 otherwise.  Nothing is
    downmixed or resampled.
    """
    if isinstance(data, bytes):
        fast = pcm16_view(data)
        if fast is not None:
            return fast[0], fast[1], "PCM_16"
    src = io.BytesIO(data) if isinstance(data, bytes) else str(data)
    with sf.SoundFile(src) as f:
        subtype = f.subtype
        dtype = _INT_DTYPES.get(subtype, ("float64" if subtype == "DOUBLE" else "float32", 0))[0]
        samples = f.read(dtype=dtype, always_2d=True)
        return samples, f.samplerate, subtype


def container_mismatch(format: str | None, name: str | Path) -> str | None:
    """Describe a container that does not match the file's extension, or None.

    Parameters
    ----------
    format:
        The container as libsndfile reports it (``AudioFacts.format``:
        ``"WAV"``, ``"FLAC"``, ``"MP3"`` ...).
    name:
        The file name or path; only its extension is used.  An extension
        not in :data:`EXTENSION_FORMATS` is not checked.
    """
    suffix = Path(str(name)).suffix.lower()
    allowed = EXTENSION_FORMATS.get(suffix)
    if not format or allowed is None or format in allowed:
        return None
    found = _CONTAINER_NAMES.get(format, format)
    want = " or ".join(sorted(_CONTAINER_NAMES.get(f, f) for f in allowed if f != "WAVEX"))
    return (
        f"the file holds {found} data, not what its extension {suffix} says; "
        f"expected {want} (convert it, or name it for what it is)"
    )


def sniff_container(data: bytes) -> str | None:
    """The container a file's first bytes show, as libsndfile names it, or None.

    Knows RIFF/WAVE (``"WAV"``), RF64, FLAC, Ogg, AIFF and MPEG audio
    (``"MP3"``: an ID3 tag or an MPEG frame sync).
    """
    if data[:4] in (b"RIFF", b"RF64") and data[8:12] == b"WAVE":
        return "WAV" if data[:4] == b"RIFF" else "RF64"
    if data[:4] == b"fLaC":
        return "FLAC"
    if data[:4] == b"OggS":
        return "OGG"
    if data[:4] == b"FORM" and data[8:12] in (b"AIFF", b"AIFC"):
        return "AIFF"
    if data[:3] == b"ID3" or (len(data) >= 2 and data[0] == 0xFF and data[1] & 0xE0 == 0xE0):
        return "MP3"
    return None


def wav_damage(data: bytes) -> str | None:
    """Check a RIFF/WAVE file's data chunk size against its length.

    Returns
    -------
    str or None
        ``"truncated: the data chunk declares N bytes but the file holds M
        (P%)"`` when the header promises more samples than the file holds;
        None for a complete WAV and for anything that is not RIFF/WAVE.
    """
    if len(data) < 12 or data[:4] not in (b"RIFF", b"RF64") or data[8:12] != b"WAVE":
        return None
    if data[:4] == b"RF64":
        return None  # sizes live in the ds64 chunk; libsndfile checks those
    for cid, off, size in iter_chunks(data):
        if cid == b"data":
            have = len(data) - off
            if size > have and size != 0xFFFFFFFF:
                return (
                    f"truncated: the data chunk declares {size} bytes but the file holds {have} "
                    f"({have / max(size, 1):.0%})"
                )
            return None
    return "truncated: no complete data chunk found"


def _clipping(x: np.ndarray, threshold: float) -> tuple[int, int]:
    """Clipped samples and runs, per channel, of at least :data:`CLIP_RUN` samples.

    Integer PCM: runs of samples at the full-scale codes (|x| >= threshold).
    Float files store values beyond full scale without loss, so there only
    flat tops count: runs of equal samples at or above full scale (1.0).
    """
    if np.issubdtype(x.dtype, np.integer):
        hot = (x >= threshold) | (x <= -threshold)
    else:
        over = np.abs(x) >= threshold
        if not over.any():
            return 0, 0
        same = np.zeros_like(over)
        eq = over[1:] & over[:-1] & (x[1:] == x[:-1])
        same[1:] |= eq
        same[:-1] |= eq
        hot = same
    if not hot.any():
        return 0, 0
    samples = runs = 0
    for ch in range(hot.shape[1]):
        col = hot[:, ch].astype(np.int8)
        edges = np.diff(np.concatenate(([0], col, [0])))
        starts = np.flatnonzero(edges == 1)
        ends = np.flatnonzero(edges == -1)
        lengths = ends - starts
        keep = lengths >= CLIP_RUN
        samples += int(lengths[keep].sum())
        runs += int(keep.sum())
    return samples, runs


def peak_of(samples: np.ndarray, subtype: str | None) -> float:
    """Sample peak as a fraction of full scale (finite samples only)."""
    if samples.size == 0:
        return 0.0
    if np.issubdtype(samples.dtype, np.integer):
        hi = int(samples.max())
        lo = int(samples.min())
        return max(hi, -lo) / full_scale(subtype)
    finite = samples[np.isfinite(samples)] if not np.isfinite(samples).all() else samples
    if finite.size == 0:
        return 0.0
    return float(max(finite.max(), -finite.min()))


def to_dbfs(peak: float | None) -> float | None:
    """``20 log10(peak)`` or ``None`` for zero or missing."""
    if peak is None or peak <= 0:
        return None
    return 20.0 * math.log10(peak)


def measure_bytes(data: bytes, path: str = "<bytes>") -> AudioFacts:
    """Measure audio given as the file's bytes; see :class:`AudioFacts`."""
    facts = AudioFacts(path=path, sha256=hashlib.sha256(data).hexdigest(), bytes=len(data))
    if not data:
        facts.readable = False
        facts.problems.append(("audio.unreadable", "empty (a zero-byte file); expected audio"))
        return facts
    damage = wav_damage(data)
    if damage:
        facts.problems.append(("audio.truncated", damage))
    fast = None if damage else pcm16_view(data)
    if fast is not None:  # plain 16-bit PCM WAV: the header says it all
        samples, rate = fast
        subtype = "PCM_16"
        facts.sample_rate, facts.channels, facts.frames = rate, samples.shape[1], samples.shape[0]
        facts.subtype, facts.format = subtype, "WAV"
        facts.duration_s = facts.frames / rate
    else:
        try:
            info = sf.info(io.BytesIO(data))
        except (sf.LibsndfileError, RuntimeError, ValueError) as exc:
            facts.readable = False
            facts.format = sniff_container(data)
            facts.problems.append(("audio.unreadable", f"cannot decode: {soundfile_reason(exc)}"))
            return facts
        facts.sample_rate = int(info.samplerate)
        facts.channels = int(info.channels)
        facts.frames = int(info.frames)
        facts.subtype = info.subtype
        facts.format = info.format
        facts.duration_s = info.frames / info.samplerate if info.samplerate else None
        try:
            samples, _, subtype = read_native(data)
        except (sf.LibsndfileError, RuntimeError, ValueError) as exc:
            facts.readable = False
            facts.problems.append(
                ("audio.unreadable", f"decoding stopped: {soundfile_reason(exc)}")
            )
            return facts
    if samples.shape[0] != facts.frames:
        facts.problems.append(
            (
                "audio.truncated",
                f"decoded {samples.shape[0]} frames but the header declares {facts.frames}",
            )
        )
        facts.frames = int(samples.shape[0])
        facts.duration_s = facts.frames / facts.sample_rate
    if samples.shape[0] == 0 and not facts.problems:
        facts.problems.append(("audio.unreadable", "holds no samples; expected audio"))
    if not np.issubdtype(samples.dtype, np.integer):
        facts.nonfinite = int(samples.size - np.count_nonzero(np.isfinite(samples)))
    facts.peak = peak_of(samples, subtype)
    facts.peak_dbfs = to_dbfs(facts.peak)
    threshold = full_scale(subtype) - 1 if np.issubdtype(samples.dtype, np.integer) else 1.0
    if subtype == "PCM_24":
        threshold = full_scale(subtype) - 256  # 24-bit max code, left-justified
    facts.clipped_samples, facts.clipped_runs = _clipping(samples, threshold)
    facts.silent = facts.peak_dbfs is None or facts.peak_dbfs < SILENT_BELOW_DBFS
    return facts


def measure(path: str | Path) -> AudioFacts:
    """Measure an audio file (one read of its bytes); see :class:`AudioFacts`.

    Never raises for a damaged file: an unreadable, empty or truncated file
    comes back with ``readable=False`` or entries in ``problems``.  A file
    that cannot be opened at all comes back unreadable with the OS reason.
    """
    path = Path(path)
    try:
        data = path.read_bytes()
    except OSError as exc:
        facts = AudioFacts(path=str(path), sha256="", bytes=0, readable=False)
        facts.problems.append(("audio.unreadable", f"cannot open: {exc.strerror or exc}"))
        return facts
    return measure_bytes(data, str(path))


def soundfile_reason(exc: BaseException) -> str:
    """A soundfile error's reason on one line, without the repr of the file object it read."""
    msg = " ".join(str(exc).split())
    # soundfile prefixes the file object's repr; keep the library's reason only.
    if ": " in msg and msg.startswith("Error opening"):
        msg = msg.split(": ", 1)[1]
    return msg
