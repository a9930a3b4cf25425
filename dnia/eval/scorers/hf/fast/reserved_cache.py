"""A key/value cache that grows into reserved room instead of being copied at every token.

transformers' ``DynamicCache`` appends a decoding step's keys and values
with ``torch.cat``, which copies the whole cache of every layer at every
generated token: for 8 prompts of 1,000 tokens on SmolLM2 about 370 MB per
step.  :class:`ReservedLayer` keeps each layer's keys and values in a buffer
with room for ``room`` more tokens and writes each step in place; the
``keys`` and ``values`` it hands the attention are views of the filled part
(the same numbers ``DynamicCache`` would hold, so the model computes the
same).  Running out of room allocates a buffer with ``room`` more again and
copies once.

:func:`reserved_cache` builds one from a one-row legacy cache seen
``batch`` times (the generator's shared prefix), copied once into the
buffers.
"""

from __future__ import annotations

from functools import cache
from typing import Any


@cache
def _layer_class() -> Any:
    from transformers.cache_utils import DynamicLayer  # deferred: transformers

    class ReservedLayer(DynamicLayer):
        """A ``DynamicLayer`` whose appends write into reserved room (module docstring)."""

        def __init__(self, room: int) -> None:
            super().__init__()
            self.room = int(room)
            self._k: Any = None
            self._v: Any = None

        def _fits(self, n: int, batch: int) -> bool:
            k = self._k
            if k is None or k.shape[0] != batch:
                return False
            filled = self.keys.shape[-2] if self.keys.numel() else 0
            # keys replaced from outside (crop, select) are copied into a new buffer
            same = not self.keys.numel() or self.keys.data_ptr() == k.data_ptr()
            return same and filled + n <= k.shape[-2]

        def update(self, key_states: Any, value_states: Any, cache_kwargs: Any = None):
            if not self.is_initialized:
                self.lazy_initialization(key_states)
            filled = self.keys.shape[-2] if self.keys.numel() else 0
            n = key_states.shape[-2]
            if not self._fits(n, key_states.shape[0]):
                b, h, _, d = key_states.shape
                k = key_states.new_empty((b, h, filled + n + self.room, d))
                v = value_states.new_empty((b, h, filled + n + self.room, d))
                if filled:
                    k[:, :, :filled] = self.keys
                    v[:, :, :filled] = self.values
                self._k, self._v = k, v
            self._k[:, :, filled : filled + n] = key_states
            self._v[:, :, filled : filled + n] = value_states
            self.keys = self._k[:, :, : filled + n]
            self.values = self._v[:, :, : filled + n]
            return self.keys, self.values

    return ReservedLayer


def reserved_cache(legacy: Any, batch: int, room: int) -> Any:
    """A ``DynamicCache`` of ``ReservedLayer``s holding the one-row ``legacy`` cache ``batch``
    times (``None``: empty, its layers made on first use), with room for ``room`` more tokens
    per layer before a copy."""
    from transformers import DynamicCache  # deferred: transformers

    layer = _layer_class()
    out = DynamicCache()
    if legacy is None:
        out.layer_class_to_replicate = lambda: layer(room)
        return out
    out.layer_class_to_replicate = None
    out.layers = [layer(room) for _ in legacy]
    for reserved, (k, v) in zip(out.layers, legacy):
        reserved.update(k.expand(batch, *k.shape[1:]), v.expand(batch, *v.shape[1:]))
    return out
