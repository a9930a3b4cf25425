"""Peak-normalise one audio file's bytes: measure, decide, apply one gain, verify.

Nothing is written here (see :mod:`dnia.audio.normalise_files`).  Per file,
in order:

* unreadable, damaged (truncated), a subtype a gain cannot be applied to
  without re-encoding (8-bit, companded, lossy), NaN/Inf samples, or
  all-silent: an error finding, the bytes left as they are (``skipped``);
* peak already within :data:`TOLERANCE_DB` of the target: the bytes are kept
  as they are (``unchanged``, gain 0.0 dB), so a second run over its own
  output changes no byte;
* otherwise the gain is applied (``normalised``); clipped samples in the
  source are a warning (clipping in the source cannot be undone).  The new
  bytes are decoded and measured again; a result off the target, or of
  another format, length or rate, is an error and the input is kept.

Peaks are measured with :mod:`dnia.audio.facts`, as ``dnia validate``
measures them; :mod:`dnia.audio.gain` says how samples are rounded and
:mod:`dnia.audio.encode` how the file is rewritten.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dnia.audio.encode import encode_like
from dnia.audio.facts import SILENT_BELOW_DBFS, AudioFacts, measure_bytes, read_native, to_dbfs
from dnia.audio.gain import GAIN_SUBTYPES, apply_gain, gain_for, measure_peak
from dnia.findings import ERROR, WARNING

#: The headroom the release claims, dBFS (``dnia validate`` checks the same level).
TARGET_PEAK_DBFS = -2.0
#: A clip whose peak is this close to the target (dB) is kept as it is; every
#: normalised clip ends up this close to it.
TOLERANCE_DB = 0.01

NORMALISED = "normalised"
UNCHANGED = "unchanged"
SKIPPED = "skipped"
MISSING = "missing"
#: Every action a clip can get (``missing``: the annotation names a file that is absent).
ACTIONS: tuple[str, ...] = (NORMALISED, UNCHANGED, SKIPPED, MISSING)


@dataclass
class ClipOutcome:
    """What normalising one file's bytes gives (nothing written yet).

    Attributes
    ----------
    action:
        ``normalised``, ``unchanged`` or ``skipped``.
    before, after:
        Facts of the input bytes, and of the bytes that should end up on disk
        (the output when normalised, else the input).
    peak_before_dbfs, peak_after_dbfs:
        The peak the gain is computed from (sample or true peak), dBFS.
    gain_db:
        The gain applied, dB (0.0 unless normalised).
    findings:
        ``(severity, check, message)`` triples.
    output:
        The new file bytes when normalised, else ``None``.
    clipped_samples:
        Clipped samples found in the input (see :func:`clipped_samples`);
        ``None`` for an unreadable file.
    """

    action: str
    before: AudioFacts
    after: AudioFacts
    peak_before_dbfs: float | None = None
    peak_after_dbfs: float | None = None
    gain_db: float = 0.0
    findings: list[tuple[str, str, str]] = field(default_factory=list)
    output: bytes | None = None
    clipped_samples: int | None = None


def clipped_samples(samples: np.ndarray, subtype: str, facts: AudioFacts) -> tuple[int, int]:
    """Clipped samples and runs in the source: what a gain cannot undo.

    The counts of :mod:`dnia.audio.facts`, as ``dnia validate`` reports them:
    runs at full scale for integer PCM, flat tops at or above full scale for
    float files (which store values beyond full scale without loss).
    """
    return facts.clipped_samples, facts.clipped_runs


def skipped_outcome(
    facts: AudioFacts, check: str, message: str, peak_db: float | None
) -> ClipOutcome:
    return ClipOutcome(
        SKIPPED,
        facts,
        facts,
        peak_before_dbfs=peak_db,
        peak_after_dbfs=peak_db,
        findings=[(ERROR, check, message)],
        clipped_samples=facts.clipped_samples if facts.readable else None,
    )


def normalise_bytes(
    data: bytes,
    name: str,
    *,
    target_db: float = TARGET_PEAK_DBFS,
    true_peak: bool = False,
    tolerance_db: float = TOLERANCE_DB,
) -> ClipOutcome:
    """Peak-normalise one audio file given as bytes; see the module docstring.

    Parameters
    ----------
    data:
        The file's bytes (any format libsndfile reads).
    name:
        How findings name the file (``audio/LU_001.wav``).
    target_db:
        Target peak, dBFS.
    true_peak:
        Use the 4x oversampled true peak instead of the sample peak.
    tolerance_db:
        A peak this close to the target is left as it is; the result must
        come this close.

    Returns
    -------
    ClipOutcome
        Never raises for bad audio: problems come back as findings.
    """
    facts = measure_bytes(data, name)
    unusable = _unusable(facts, name)
    if unusable is not None:
        return unusable

    samples, _, subtype = read_native(data)
    peak = measure_peak(samples, subtype, true=true_peak)
    peak_db = to_dbfs(peak)
    assert peak_db is not None  # not silent
    findings: list[tuple[str, str, str]] = []
    n_clipped, n_runs = clipped_samples(samples, subtype, facts)
    if n_clipped:
        findings.append(
            (
                WARNING,
                "audio.clipping",
                f"{name}: {n_clipped} clipped samples in {n_runs} runs at full scale in the "
                "source; normalised, but clipping in the source cannot be undone",
            )
        )
    if abs(peak_db - target_db) <= tolerance_db:
        return ClipOutcome(
            UNCHANGED, facts, facts, peak_db, peak_db, 0.0, findings, clipped_samples=n_clipped
        )
    output = encode_like(data, apply_gain(samples, subtype, gain_for(peak, target_db)), subtype)
    after, after_peak_db = _measure_output(output, name, subtype, true_peak)
    same_shape = (
        after.readable
        and not after.problems
        and (after.sample_rate, after.channels, after.frames, after.subtype, after.format)
        == (facts.sample_rate, facts.channels, facts.frames, facts.subtype, facts.format)
    )
    if not same_shape or after_peak_db is None or abs(after_peak_db - target_db) > tolerance_db:
        got = "unreadable" if after_peak_db is None else f"{after_peak_db:.3f} dBFS"
        findings.append(
            (
                ERROR,
                "normalise.check",
                f"{name}: the normalised samples measure {got}, not {target_db:.2f} +- "
                f"{tolerance_db} dBFS with the same format; left as is",
            )
        )
        return ClipOutcome(
            SKIPPED, facts, facts, peak_db, peak_db, 0.0, findings, clipped_samples=n_clipped
        )
    return ClipOutcome(
        NORMALISED,
        facts,
        after,
        peak_db,
        after_peak_db,
        target_db - peak_db,
        findings,
        output,
        clipped_samples=n_clipped,
    )


def _unusable(facts: AudioFacts, name: str) -> ClipOutcome | None:
    """The ``skipped`` outcome of a file no gain may be applied to, else None.

    Unreadable or damaged, a subtype a gain cannot be applied to without a
    lossy re-encode, NaN/Inf samples, or all-silent.
    """
    if not facts.readable or facts.problems:
        # An unreadable file is reported as such, whatever else is wrong with it.
        problems = sorted(facts.problems, key=lambda p: p[0] != "audio.unreadable")
        check, message = problems[0] if problems else ("audio.unreadable", "cannot decode")
        return skipped_outcome(facts, check, f"{name}: {message}; left as is", facts.peak_dbfs)
    if facts.subtype not in GAIN_SUBTYPES:
        return skipped_outcome(
            facts,
            "audio.subtype",
            f"{name}: {facts.subtype} samples cannot take a gain without a lossy re-encode; "
            f"left as is (expected one of {', '.join(GAIN_SUBTYPES)})",
            facts.peak_dbfs,
        )
    if facts.nonfinite:
        return skipped_outcome(
            facts,
            "audio.nonfinite",
            f"{name}: {facts.nonfinite} NaN or Inf samples; left as is (expected finite samples)",
            facts.peak_dbfs,
        )
    if facts.silent:
        level = "all zero" if facts.peak_dbfs is None else f"peak {facts.peak_dbfs:.1f} dBFS"
        return skipped_outcome(
            facts,
            "audio.silent",
            f"{name}: all-silent ({level}, below {SILENT_BELOW_DBFS:g} dBFS); left as is "
            "(a gain would only raise the noise; expected speech)",
            facts.peak_dbfs,
        )
    return None


def _measure_output(
    output: bytes, name: str, subtype: str, true_peak: bool
) -> tuple[AudioFacts, float | None]:
    """Facts of the normalised bytes and their peak (dBFS; None where they do not decode)."""
    after = measure_bytes(output, name)
    if not after.readable or after.problems:
        return after, None
    if true_peak:
        decoded, _, _ = read_native(output)
        return after, to_dbfs(measure_peak(decoded, subtype, true=True))
    return after, after.peak_dbfs
