"""Checks of the options every aligner shares: device, compute type, thread counts."""

from __future__ import annotations

import os

from dnia.errors import DependencyError, DniaError

COMPUTE_TYPES = (
    "default",
    "auto",
    "int8",
    "int8_float32",
    "int8_float16",
    "int8_bfloat16",
    "int16",
    "float16",
    "bfloat16",
    "float32",
)


def check_device(device: str) -> str:
    """``device`` if it is ``cpu`` or a visible ``cuda``; else a one-line error."""
    if device not in ("cpu", "cuda"):
        raise DniaError(f"device must be 'cpu' or 'cuda', got {device!r}")
    if device == "cuda":
        import ctranslate2  # deferred: ctranslate2 (only asked for CUDA)

        if ctranslate2.get_cuda_device_count() == 0:
            raise DependencyError(
                "device 'cuda' was asked for but CTranslate2 sees no CUDA device; use --device cpu"
            )
    return device


#: ``--device`` values: a device, or ``auto`` (CUDA where CTranslate2 sees one, else the CPU).
DEVICES = ("cpu", "cuda", "auto")


def resolve_device(device: str) -> str:
    """``cpu`` or ``cuda`` for ``device`` (one of :data:`DEVICES`); else a one-line error.

    ``auto`` is ``cuda`` where CTranslate2 sees a CUDA device, else ``cpu``
    (CTranslate2's own ``auto``, resolved here so that the device used is
    the one recorded).
    """
    if device not in DEVICES:
        raise DniaError(f"device must be one of {', '.join(DEVICES)}, got {device!r}")
    if device == "auto":
        import ctranslate2  # deferred: ctranslate2

        return "cuda" if ctranslate2.get_cuda_device_count() > 0 else "cpu"
    return check_device(device)


def default_compute_type(device: str) -> str:
    """The compute type used where none is given: ``int8`` on ``cpu``, ``float16`` on ``cuda``.

    faster-whisper's own default (``"default"``) keeps the type the model was
    converted with (float16 for the Hub's conversions, run as float32 on a
    CPU); int8 is what faster-whisper recommends for the CPU and what dnia's
    transcripts and the embedded sample's tables have been computed with.
    """
    return "float16" if device == "cuda" else "int8"


def check_compute_type(compute_type: str) -> str:
    """``compute_type`` if CTranslate2 knows it, else a one-line error."""
    if compute_type not in COMPUTE_TYPES:
        raise DniaError(
            f"compute_type must be one of {', '.join(COMPUTE_TYPES)}, got {compute_type!r}"
        )
    return compute_type


def default_threads() -> int:
    """CPU threads for CTranslate2: ``OMP_NUM_THREADS`` if set, else up to 4 cores."""
    env = os.environ.get("OMP_NUM_THREADS", "")
    if env.isdigit() and int(env) > 0:
        return int(env)
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # pragma: no cover - not Linux
        cores = os.cpu_count() or 1
    return max(1, min(4, cores))


def check_positive(name: str, value: object) -> int:
    """``value`` if it is a positive integer, else a one-line usage error naming ``name``."""
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise DniaError(f"{name} must be a positive integer, got {value!r}")
    return value
