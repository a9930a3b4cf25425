"""glibc's allocator told to keep freed memory for the next forward pass on the CPU.

A transformer pass on the CPU allocates and frees tens of megabytes per
layer (a batch of 8 rows of 500 tokens: 25 MB for one MLP activation of
SmolLM2).  By default glibc serves a block over its mmap threshold (128
KiB at start, rising to at most 32 MiB) with a fresh ``mmap`` and hands it
back with ``munmap`` when it is freed, and it gives the top of its heap
back to the system once more than its trim threshold is free there (128
KiB at start, twice the mmap threshold once that rose).  Every pass then faults
its pages in again, and the kernel zeroes each of them: on the grid's
scoring of 2 clips (44 prompts, about 42 s of 2 threads) that was 3.3-3.6
s of system time, against 0.5-0.8 s with the settings below, and the runs
took about 4 % less wall time.

:func:`keep_freed_memory` changes three settings once per process, so freed
blocks stay in the heap for the next pass: blocks up to
:data:`MMAP_THRESHOLD` come from the heap, up to :data:`TRIM_THRESHOLD` of
free heap top is kept, and the heap grows :data:`TOP_PAD` at a time.  The
cost is that the process keeps memory it has freed (up to its high-water
mark) until it exits.  It is a setting of the whole process; an
environment with ``DNIA_KEEP_FREED_MEMORY=0`` leaves glibc's defaults, and
on a C library other than glibc it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import platform

#: Blocks up to this size are served from the heap, not by their own ``mmap`` (bytes).
MMAP_THRESHOLD = 256 << 20

#: Free memory kept at the heap's top before it is given back to the system (bytes).
TRIM_THRESHOLD = 512 << 20

#: Extra bytes the heap grows by each time it grows.
TOP_PAD = 64 << 20

#: The environment variable that turns the setting off (``0``).
ENV = "DNIA_KEEP_FREED_MEMORY"

# glibc's mallopt parameter numbers (malloc.h).
_M_TRIM_THRESHOLD, _M_TOP_PAD, _M_MMAP_THRESHOLD = -1, -2, -3

_state: bool | None = None


def keep_freed_memory() -> bool:
    """Tune glibc's allocator as the module docstring says, once per process.

    Returns whether the setting is in force: False where ``DNIA_KEEP_FREED_MEMORY=0``
    or the C library is not glibc (nothing is changed then).
    """
    global _state
    if _state is None:
        _state = _apply()
    return _state


def _apply() -> bool:
    if os.environ.get(ENV, "1").strip() == "0" or platform.libc_ver()[0] != "glibc":
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
    except OSError:
        return False
    settings = ((_M_MMAP_THRESHOLD, MMAP_THRESHOLD), (_M_TRIM_THRESHOLD, TRIM_THRESHOLD),
                (_M_TOP_PAD, TOP_PAD))  # fmt: skip
    return all(libc.mallopt(param, value) == 1 for param, value in settings)
