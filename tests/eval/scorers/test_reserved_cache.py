"""The generator's cache: appends written into reserved room hold what DynamicCache holds."""

from __future__ import annotations

import pytest

torch = pytest.importorskip(
    "torch", reason="the hf: backend needs torch (pip install 'dnia[eval]')"
)
pytest.importorskip("transformers", reason="the hf: backend needs transformers")

from transformers import DynamicCache  # noqa: E402

from dnia.eval.scorers.hf.fast.reserved_cache import reserved_cache  # noqa: E402


def _steps(seed: int, batch: int, lengths: list[int]):
    g = torch.Generator().manual_seed(seed)
    return [
        [(torch.randn(batch, 3, n, 8, generator=g), torch.randn(batch, 3, n, 8, generator=g))]
        for n in lengths
    ]


@pytest.mark.parametrize("room", [0, 3, 100])
def test_appends_equal_dynamic_cache_whatever_the_room(room: int) -> None:
    prefix = _steps(1, 1, [6])[0]
    steps = _steps(2, 4, [5, 1, 1, 1, 2])
    ours = reserved_cache(prefix, 4, room)
    theirs = DynamicCache.from_legacy_cache(
        tuple((k.expand(4, -1, -1, -1), v.expand(4, -1, -1, -1)) for k, v in prefix)
    )
    for step in steps:
        for layer, (k, v) in enumerate(step):
            got = ours.update(k, v, layer)
            want = theirs.update(k, v, layer)
            assert torch.equal(got[0], want[0]) and torch.equal(got[1], want[1])
    assert ours.get_seq_length() == theirs.get_seq_length() == 16


def test_room_is_written_in_place_until_it_runs_out() -> None:
    ours = reserved_cache(_steps(1, 1, [4])[0], 2, 3)
    layer = ours.layers[0]
    start = layer.keys.data_ptr()
    for step in _steps(3, 2, [1, 1, 1]):
        ours.update(*step[0], 0)
    assert layer.keys.data_ptr() == start  # three tokens of room: no copy
    ours.update(*_steps(4, 2, [1])[0][0], 0)
    assert layer.keys.data_ptr() != start and layer.keys.shape[-2] == 8


def test_an_empty_cache_makes_its_layers_on_first_use() -> None:
    ours = reserved_cache(None, 2, 4)
    steps = _steps(5, 2, [3, 1])
    for step in steps:
        got = ours.update(*step[0], 0)
    assert torch.equal(got[0], torch.cat([steps[0][0][0], steps[1][0][0]], dim=-2))


def test_keys_replaced_from_outside_are_kept() -> None:
    """generate() may crop or select rows: the cache goes on from what it was given."""
    ours = reserved_cache(_steps(1, 1, [5])[0], 2, 10)
    ours.crop(3)
    k, v = _steps(6, 2, [1])[0][0]
    got = ours.update(k, v, 0)
    assert got[0].shape[-2] == 4 and torch.equal(got[0][:, :, 3:], k)
