"""Polyphase resampling in bounded memory: scipy's ``resample_poly``, block by block.

``resample_poly(x.astype(float64), up, down)`` made a float64 copy of the
whole clip and a float64 result (a 10-minute 48 kHz clip: 230 MB and 77 MB
more than the float32 samples themselves).  :func:`resample_float32` gives
the same samples (the same filter, the same sums, so equal to
``resample_poly`` of the float64 copy, cast to float32) while holding float64
only for :data:`BLOCK_FRAMES` output frames at a time: the input is float32
and so is the result.

Block ``[o0, o1)`` of the output needs the input frames the filter reaches
from those outputs; a block of input that starts at a multiple of ``down``
keeps the polyphase phases where they are in the whole signal, so
``upfirdn`` of that block gives exactly the whole signal's outputs there.
"""

from __future__ import annotations

import numpy as np

#: Output frames computed (in float64) at a time.
BLOCK_FRAMES = 1 << 16


def _output_len(len_h: int, n_in: int, up: int, down: int) -> int:
    """Frames ``upfirdn`` returns for ``n_in`` input frames and a ``len_h``-tap filter."""
    return ((n_in - 1) * up + len_h - 1) // down + 1


def poly_filter(up: int, down: int, n_in: int) -> tuple[np.ndarray, int, int]:
    """The filter ``resample_poly`` designs (Kaiser window, beta 5), padded as it pads it.

    Returns the float64 taps, the output frames to drop at the start, and the
    output length, for ``n_in`` input frames and the reduced ratio ``up/down``.
    """
    from scipy.signal import firwin  # deferred: scipy

    max_rate = max(up, down)
    half_len = 10 * max_rate
    h = firwin(2 * half_len + 1, 1.0 / max_rate, window=("kaiser", 5.0)) * up
    n_out = -(-n_in * up // down)
    n_pre_pad = down - half_len % down
    n_pre_remove = (half_len + n_pre_pad) // down
    n_post_pad = 0
    while _output_len(len(h) + n_pre_pad + n_post_pad, n_in, up, down) < n_out + n_pre_remove:
        n_post_pad += 1
    h = np.concatenate((np.zeros(n_pre_pad), h, np.zeros(n_post_pad)))
    return h, n_pre_remove, n_out


def resample_float32(x: np.ndarray, up: int, down: int, *, block: int = BLOCK_FRAMES) -> np.ndarray:
    """float32 samples ``x`` (shape (frames,)) resampled by ``up/down`` (reduced), float32.

    Equal to ``resample_poly(x.astype(np.float64), up, down).astype(np.float32)``
    (module docstring), with float64 for ``block`` output frames at a time.
    """
    from scipy.signal import upfirdn  # deferred: scipy

    n_in = len(x)
    h, pre, n_out = poly_filter(up, down, n_in)
    taps = len(h)
    y = np.empty(n_out, dtype=np.float32)
    for o0 in range(0, n_out, block):
        o1 = min(n_out, o0 + block)
        m0, m1 = o0 + pre, o1 + pre  # indices of upfirdn's whole output
        first = max(0, (m0 * down - (taps - 1)) // up)
        start = first // down * down  # keeps the polyphase phases of the whole signal
        stop = min(n_in, (m1 - 1) * down // up + 1)
        part = upfirdn(h, x[start:stop].astype(np.float64), up, down)
        shift = start * up // down
        y[o0:o1] = part[m0 - shift : m1 - shift]
    return y
