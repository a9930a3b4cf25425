"""A constant gain on samples in their stored type, and the peaks it is computed from.

Samples are arrays as :func:`dnia.audio.facts.read_native` returns them,
shape (frames, channels): int16 for PCM_16, left-justified int32 for PCM_24
(the low 8 bits are zero) and PCM_32, float32 for FLOAT, float64 for DOUBLE.
A gain never changes the type, the shape or the sample rate.

Rounding of integer samples: ``x * gain`` is computed in double precision
(exact for every 16-, 24- and 32-bit code), rounded to the nearest code with
ties to even (:func:`numpy.rint`), and clipped to the code range; a gain that
lowers the peak to a level below full scale never reaches the clip.  No
dither is added.  Float samples are scaled in double precision and stored
back in their own float type (round to nearest).
"""

from __future__ import annotations

import math

import numpy as np

from dnia.audio.facts import full_scale, peak_of

#: Subtypes a gain can be applied to without re-encoding anything but the level.
GAIN_SUBTYPES: tuple[str, ...] = ("PCM_16", "PCM_24", "PCM_32", "FLOAT", "DOUBLE")

#: Oversampling factor of the true peak (as ITU-R BS.1770 uses at 48 kHz).
TRUE_PEAK_OVERSAMPLE = 4

# Integer code ranges in the units the gain works in (24-bit: right-justified).
_CODE_RANGE = {
    "PCM_16": (-(2**15), 2**15 - 1),
    "PCM_24": (-(2**23), 2**23 - 1),
    "PCM_32": (-(2**31), 2**31 - 1),
}


def gain_for(peak: float, target_db: float) -> float:
    """The linear gain that moves ``peak`` (fraction of full scale) to ``target_db`` dBFS.

    Raises
    ------
    ValueError
        For a peak that is not a positive finite number or a non-finite target.
    """
    if not (math.isfinite(peak) and peak > 0):
        raise ValueError(f"peak must be a positive finite fraction of full scale, got {peak!r}")
    if not math.isfinite(target_db):
        raise ValueError(f"target_db must be finite, got {target_db!r}")
    return 10.0 ** (target_db / 20.0) / peak


def apply_gain(samples: np.ndarray, subtype: str, gain: float) -> np.ndarray:
    """``samples`` times ``gain``, in the same dtype and shape.

    Parameters
    ----------
    samples:
        Shape (frames, channels), native type (see the module docstring).
    subtype:
        The file's libsndfile subtype; one of :data:`GAIN_SUBTYPES`.
    gain:
        Linear factor, positive and finite.

    Returns
    -------
    numpy.ndarray
        A new array; integers rounded half to even and clipped to the code range.
    """
    if subtype not in GAIN_SUBTYPES:
        raise ValueError(
            f"cannot apply a gain to {subtype} samples; expected one of {GAIN_SUBTYPES}"
        )
    if not (math.isfinite(gain) and gain > 0):
        raise ValueError(f"gain must be positive and finite, got {gain!r}")
    if subtype in ("FLOAT", "DOUBLE"):
        scaled = samples.astype(np.float64) * gain
        return scaled.astype(samples.dtype)
    lo, hi = _CODE_RANGE[subtype]
    if subtype == "PCM_24":
        units = np.right_shift(samples, 8).astype(np.float64)
    else:
        units = samples.astype(np.float64)
    units *= gain
    np.rint(units, out=units)
    np.clip(units, lo, hi, out=units)
    if subtype == "PCM_24":
        return np.left_shift(units.astype(np.int32), 8)
    return units.astype(samples.dtype)


def sample_peak(samples: np.ndarray, subtype: str) -> float:
    """Sample peak over all channels as a fraction of full scale (as ``dnia validate`` measures)."""
    return peak_of(samples, subtype)


def true_peak(samples: np.ndarray, subtype: str, oversample: int = TRUE_PEAK_OVERSAMPLE) -> float:
    """Peak of the signal oversampled ``oversample`` times (polyphase FIR), fraction of full scale.

    Never below the sample peak.  Shape (frames, channels) in, a float out.
    """
    if oversample < 1:
        raise ValueError(f"oversample must be >= 1, got {oversample}")
    base = peak_of(samples, subtype)
    if samples.shape[0] < 2 or oversample == 1:
        return base
    from scipy.signal import resample_poly  # deferred: scipy

    x = samples.astype(np.float64) / full_scale(subtype)
    y = resample_poly(x, oversample, 1, axis=0)
    return max(base, float(np.max(np.abs(y))))


def measure_peak(samples: np.ndarray, subtype: str, *, true: bool = False) -> float:
    """Sample peak, or the 4x oversampled true peak with ``true``; fraction of full scale."""
    return true_peak(samples, subtype) if true else sample_peak(samples, subtype)
