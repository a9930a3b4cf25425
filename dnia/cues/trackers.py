"""The pitch trackers of ``--pitch-tracker``: frame-wise F0, one small function each.

Algorithm 1 compares each second's pitch with the previous second's; the
paper does not say how its ``calculate_pitch(segment)`` measures it.  Each
tracker here gives the F0 of every frame of a clip (10 ms hop,
:attr:`~dnia.cues.features.FeatureSettings.pitch_time_step_s`), and
:func:`dnia.cues.features.per_second_pitch` averages the frames of each
second that have an estimate.  They differ in one thing that decides how
often Algorithm 1 fires at the paper's 300 and 500 Hz:

* ``praat`` (the default) decides per frame whether it is voiced: pauses and
  unvoiced consonants have no F0, so a second's pitch is that of the voice.
  On real speech consecutive seconds then differ by tens of Hz, and the
  pitch cue is nearly always "No Change".
* ``piptrack``, ``yin`` and ``pyin-filled`` have no voicing decision: every
  frame that is not digital silence gets an estimate, pauses and breath
  included, so a second's pitch can jump by an octave or more.

Every tracker runs on the clip resampled to
:attr:`~dnia.cues.features.FeatureSettings.pitch_rate_hz` (16 kHz; lower
rates are left alone) and returns ``(times, f0)``: frame centres in seconds
from the clip's start and F0 in Hz, NaN where the frame has no estimate,
float64, shape (frames,) each; a clip shorter than one analysis frame gives
two empty arrays.  :data:`PITCH_TRACKERS` is the one table of them: the
``--pitch-tracker`` choices, their help and their provenance come from it.

Importing this module imports no numpy (``--help`` reads the table): each
function imports what it needs.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

from dnia.errors import DependencyError, DniaError

if TYPE_CHECKING:
    import numpy as np

    from dnia.cues.features import FeatureSettings

#: librosa.piptrack's own defaults (the range a plain ``librosa.piptrack(y=y, sr=sr)`` searches).
PIPTRACK_FMIN_HZ = 150.0
PIPTRACK_FMAX_HZ = 4000.0
#: librosa's default FFT size, in samples at the tracker's rate (128 ms at 16 kHz).
PIPTRACK_N_FFT = 2048
#: YIN's and pYIN's analysis frame, samples at the tracker's rate (64 ms at 16 kHz).
YIN_FRAME = 1024


def check_audio(samples: Any, sample_rate: int) -> np.ndarray:
    """``samples`` as a mono array, checked (shape, rate, finite samples).

    Raises
    ------
    ValueError
        Not mono, or a sample rate that is not a positive int (Hz).
    DniaError
        NaN or infinite samples.
    """
    import numpy as np  # deferred: numpy (the table is read by --help)

    x = np.asarray(samples)
    if x.ndim != 1:
        raise ValueError(f"samples must be mono, shape (frames,), not {x.shape}")
    if not isinstance(sample_rate, (int, np.integer)) or sample_rate <= 0:
        raise ValueError(f"sample_rate must be a positive int (Hz), not {sample_rate!r}")
    if x.size and not np.isfinite(x).all():
        raise DniaError("the audio holds NaN or infinite samples")
    return x


def resample_for_tracker(samples: Any, sample_rate: int, target: int) -> tuple[np.ndarray, int]:
    """``samples`` (float64) at ``target`` Hz when the clip's rate is higher, else as they are.

    Polyphase (``scipy.signal.resample_poly``), deterministic.
    """
    import numpy as np  # deferred: numpy (the table is read by --help)

    if sample_rate <= target:
        return np.asarray(samples, dtype=np.float64), sample_rate
    from scipy.signal import resample_poly  # deferred: scipy

    g = math.gcd(int(sample_rate), int(target))
    y = resample_poly(np.asarray(samples, dtype=np.float64), target // g, sample_rate // g)
    return y, target


def _empty() -> tuple[np.ndarray, np.ndarray]:
    import numpy as np  # deferred: numpy (the table is read by --help)

    return np.zeros(0), np.zeros(0)


def _librosa() -> Any:
    try:
        import librosa  # deferred: librosa loads numba
    except ImportError:  # pragma: no cover - a core dependency
        raise DependencyError("this pitch tracker needs librosa: pip install librosa") from None
    return librosa


def _prepared(
    samples: np.ndarray, sample_rate: int, settings: FeatureSettings, min_samples: int
) -> tuple[Any, np.ndarray, int, int] | None:
    """What every librosa tracker starts from: librosa, the checked samples resampled to
    :attr:`~FeatureSettings.pitch_rate_hz` as float32, that rate (Hz) and the hop
    (samples); None where fewer than ``min_samples`` are left (one frame)."""
    import numpy as np  # deferred: numpy (the table is read by --help)

    librosa = _librosa()
    x = check_audio(samples, sample_rate)
    y, rate = resample_for_tracker(x, sample_rate, settings.pitch_rate_hz)
    if y.size < min_samples:
        return None
    hop = max(1, round(settings.pitch_time_step_s * rate))
    return librosa, y.astype(np.float32), rate, hop


def _frame_times(n: int, rate: int, hop: int) -> np.ndarray:
    """Centres of ``n`` librosa frames (``center=True``: frame i is centred at i * hop)."""
    import numpy as np  # deferred: numpy (the table is read by --help)

    return np.arange(n, dtype=np.float64) * hop / rate


def praat_f0(
    samples: np.ndarray, sample_rate: int, settings: FeatureSettings
) -> tuple[np.ndarray, np.ndarray]:
    """Praat's autocorrelation F0 of the voiced frames (``Sound.to_pitch_ac``).

    Floor and ceiling :attr:`~FeatureSettings.pitch_floor_hz` and
    :attr:`~FeatureSettings.pitch_ceiling_hz` (75-600 Hz), time step
    :attr:`~FeatureSettings.pitch_time_step_s` (10 ms hop); Praat's window is
    three periods of the floor (40 ms).  Frames Praat finds unvoiced are NaN.
    Units: seconds and Hz.
    """
    import numpy as np  # deferred: numpy (the table is read by --help)

    try:
        import parselmouth  # deferred: Praat
    except ImportError:  # pragma: no cover - a core dependency
        raise DependencyError(
            "the pitch tracker needs praat-parselmouth: pip install praat-parselmouth"
        ) from None
    x = check_audio(samples, sample_rate)
    y, rate = resample_for_tracker(x, sample_rate, settings.pitch_rate_hz)
    # Praat needs at least a few periods of the floor to analyse anything.
    if y.size < int(3.0 / settings.pitch_floor_hz * rate) + 1:
        return _empty()
    snd = parselmouth.Sound(y, sampling_frequency=float(rate))
    pitch = snd.to_pitch_ac(
        time_step=settings.pitch_time_step_s,
        pitch_floor=settings.pitch_floor_hz,
        pitch_ceiling=settings.pitch_ceiling_hz,
    )
    f0 = np.array(pitch.selected_array["frequency"], dtype=np.float64)
    f0[f0 <= 0] = np.nan
    return np.asarray(pitch.xs(), dtype=np.float64), f0


def piptrack_f0(
    samples: np.ndarray, sample_rate: int, settings: FeatureSettings
) -> tuple[np.ndarray, np.ndarray]:
    """Per frame, the frequency of the strongest bin of ``librosa.piptrack``.

    librosa's defaults: search range :data:`PIPTRACK_FMIN_HZ` to
    :data:`PIPTRACK_FMAX_HZ` (150-4000 Hz, so a low voice's second or third
    harmonic can be the strongest bin), FFT frame :data:`PIPTRACK_N_FFT`
    samples (128 ms at 16 kHz), peak threshold 0.1 of the frame's maximum;
    hop :attr:`~FeatureSettings.pitch_time_step_s` (10 ms); ``sr`` passed
    explicitly.  No voicing decision: only a frame without any spectral peak
    (digital silence) is NaN.  Units: seconds and Hz.
    """
    import numpy as np  # deferred: numpy (the table is read by --help)

    prepared = _prepared(samples, sample_rate, settings, PIPTRACK_N_FFT)
    if prepared is None:
        return _empty()
    librosa, y, rate, hop = prepared
    pitches, magnitudes = librosa.piptrack(
        y=y,
        sr=rate,
        n_fft=PIPTRACK_N_FFT,
        hop_length=hop,
        fmin=PIPTRACK_FMIN_HZ,
        fmax=PIPTRACK_FMAX_HZ,
    )
    cols = np.arange(pitches.shape[1])
    f0 = pitches[magnitudes.argmax(axis=0), cols].astype(np.float64)
    f0[~(f0 > 0)] = np.nan
    return _frame_times(f0.size, rate, hop), f0


def yin_f0(
    samples: np.ndarray, sample_rate: int, settings: FeatureSettings
) -> tuple[np.ndarray, np.ndarray]:
    """YIN's F0 of every frame (``librosa.yin``), with no voicing decision.

    Range :attr:`~FeatureSettings.pitch_floor_hz` to
    :attr:`~FeatureSettings.pitch_ceiling_hz` (75-600 Hz, Praat's), frame
    :data:`YIN_FRAME` samples (64 ms at 16 kHz), hop
    :attr:`~FeatureSettings.pitch_time_step_s` (10 ms).  Every frame gets an
    estimate inside the range, pauses included.  Units: seconds and Hz.
    """
    import numpy as np  # deferred: numpy (the table is read by --help)

    prepared = _prepared(samples, sample_rate, settings, YIN_FRAME)
    if prepared is None:
        return _empty()
    librosa, y, rate, hop = prepared
    f0 = librosa.yin(
        y,
        fmin=settings.pitch_floor_hz,
        fmax=settings.pitch_ceiling_hz,
        sr=rate,
        frame_length=YIN_FRAME,
        hop_length=hop,
    ).astype(np.float64)
    f0[~np.isfinite(f0)] = np.nan
    return _frame_times(f0.size, rate, hop), f0


def pyin_filled_f0(
    samples: np.ndarray, sample_rate: int, settings: FeatureSettings
) -> tuple[np.ndarray, np.ndarray]:
    """pYIN's F0 (``librosa.pyin``) with its best guess kept for unvoiced frames.

    ``fill_na=None``: pYIN decides voicing, but the frames it finds unvoiced
    keep its most likely F0 instead of NaN, so the series has no voicing
    decision.  Range :attr:`~FeatureSettings.pitch_floor_hz` to
    :attr:`~FeatureSettings.pitch_ceiling_hz` (75-600 Hz), frame
    :data:`YIN_FRAME` samples (64 ms at 16 kHz), hop
    :attr:`~FeatureSettings.pitch_time_step_s` (10 ms); the slowest tracker
    here (a Viterbi pass over pitch candidates).  Units: seconds and Hz.
    """
    import numpy as np  # deferred: numpy (the table is read by --help)

    prepared = _prepared(samples, sample_rate, settings, YIN_FRAME)
    if prepared is None:
        return _empty()
    librosa, y, rate, hop = prepared
    f0, _, _ = librosa.pyin(
        y,
        fmin=settings.pitch_floor_hz,
        fmax=settings.pitch_ceiling_hz,
        sr=rate,
        frame_length=YIN_FRAME,
        hop_length=hop,
        fill_na=None,
    )
    f0 = np.asarray(f0, dtype=np.float64)
    f0[~np.isfinite(f0)] = np.nan
    return _frame_times(f0.size, rate, hop), f0


def _praat_versions() -> dict[str, Any]:
    import parselmouth  # deferred: Praat

    return {
        "parselmouth_version": parselmouth.__version__,
        "praat_version": parselmouth.PRAAT_VERSION,
    }


def _librosa_versions() -> dict[str, Any]:
    return {"librosa_version": _librosa().__version__}


@dataclass(frozen=True)
class PitchTracker:
    """One entry of :data:`PITCH_TRACKERS`."""

    #: ``(samples, sample_rate, settings) -> (times, f0)`` (module docstring).
    function: Callable[[Any, int, FeatureSettings], tuple[np.ndarray, np.ndarray]]
    #: What the provenance calls it (``pitch_tracker`` of the frames and cues tables).
    label: str
    #: A clause for ``--pitch-tracker``'s help, after the name.
    help: str
    #: Whether it decides per frame that a frame is unvoiced (has no F0).
    voicing: bool
    #: Its own fixed parameters, recorded in the provenance (``tracker_parameters``).
    parameters: Mapping[str, Any] = field(default_factory=dict)
    #: The versions of the packages it runs, for the provenance.
    versions: Callable[[], dict[str, Any]] = _librosa_versions


#: Tracker name -> entry, the default first.
PITCH_TRACKERS: dict[str, PitchTracker] = {
    "praat": PitchTracker(
        praat_f0,
        "praat-parselmouth to_pitch_ac",
        "Praat's autocorrelation F0 (75-600 Hz) of the frames it finds voiced (a second "
        "with under 50 ms voiced has no pitch)",
        voicing=True,
        versions=_praat_versions,
    ),
    "piptrack": PitchTracker(
        piptrack_f0,
        "librosa piptrack, strongest bin per frame",
        "the strongest bin of librosa.piptrack per frame (librosa's 150-4000 Hz range, so "
        "a harmonic can win), no voicing decision",
        voicing=False,
        parameters={
            "fmin_hz": PIPTRACK_FMIN_HZ,
            "fmax_hz": PIPTRACK_FMAX_HZ,
            "n_fft": PIPTRACK_N_FFT,
            "threshold": 0.1,
        },
    ),
    "yin": PitchTracker(
        yin_f0,
        "librosa yin",
        "librosa.yin (75-600 Hz), an estimate for every frame, no voicing decision",
        voicing=False,
        parameters={"frame_length": YIN_FRAME},
    ),
    "pyin-filled": PitchTracker(
        pyin_filled_f0,
        "librosa pyin, unvoiced frames filled",
        "librosa.pyin (75-600 Hz) with its best guess kept for the frames it finds "
        "unvoiced (fill_na=None); the slowest",
        voicing=False,
        parameters={"frame_length": YIN_FRAME, "fill_na": None},
    ),
}

#: The tracker used unless told otherwise (today's, Praat's voiced F0).
DEFAULT_PITCH_TRACKER = "praat"


def pitch_tracker_choices() -> list[str]:
    """The names ``--pitch-tracker`` accepts, the default first."""
    return list(PITCH_TRACKERS)


def pitch_tracker_help() -> str:
    """``--pitch-tracker``'s help text, from the entries' ``help`` clauses."""
    said = "; ".join(f"{name}: {entry.help}" for name, entry in PITCH_TRACKERS.items())
    return (
        "How each second's pitch is measured, the mean of its frames' F0 (Algorithm 1 "
        f"compares consecutive seconds).  {said}.  Changing it recomputes the frames and "
        "cues, not the words; README.md says how often each fires at 300 and 500 Hz."
    )


def get_pitch_tracker(name: str) -> PitchTracker:
    """The entry of tracker ``name``.

    Raises
    ------
    ValueError
        An unknown name (the message lists the known ones).
    """
    entry = PITCH_TRACKERS.get(name)
    if entry is None:
        raise ValueError(f"pitch_tracker must be one of {', '.join(PITCH_TRACKERS)}, not {name!r}")
    return entry


def tracker_named(label: str) -> str | None:
    """The name of the tracker whose provenance ``label`` (or name) this is, or None."""
    if label in PITCH_TRACKERS:
        return label
    return next((n for n, e in PITCH_TRACKERS.items() if e.label == label), None)
