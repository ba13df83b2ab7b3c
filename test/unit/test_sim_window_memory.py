"""The world windows' memory (hdif.sim.world.WindowMemory): a mapping whose window is gone is
reused for the next window, one still held by anyone is not, and what the windows read does not
depend on it (``window_pool=0``, a fresh mapping per window, is the reference)."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.sim.world import WindowMemory, World

NAMES = dict(nearest=("cls", "kind", "veg", "vfill", "tint1", "solid"), bilinear=("top", "hills", "ground"))


def small_world(pool):
    # Tiles of 64 x 64 nodes of one ground class without features: cheap to make, still varied
    # (relief, vegetation height, tints).
    return World.uniform("tall_vegetation", seed=3, tile_size_m=6.4, max_tiles=16, window_pool=pool)


def far_boxes(k, size=8.0):
    """k boxes each far from the others: every one needs a window of its own."""
    return [(30.0 * i, -20.0 * i, 30.0 * i + size, -20.0 * i + size) for i in range(k)]


def test_dropped_windows_mappings_are_reused_and_no_more_are_kept_than_the_pool():
    w = small_world(4)
    for box in far_boxes(12):
        w.window_for_box(*box)
    # A mapping too small for a new window is replaced by one for the largest so far; once the
    # largest has been seen, new windows take the kept mappings: nothing more is mapped.
    settled = w.window_memory.mapped
    for box in far_boxes(12):
        w.window_for_box(*box)
    assert w.window_memory.mapped == settled <= 6
    assert len(w.window_memory._kept) <= 4
    fresh = small_world(0)
    for box in far_boxes(12):
        fresh.window_for_box(*box)
    assert fresh.window_memory.mapped == 12


def test_a_window_someone_holds_is_never_reused():
    w = small_world(4)
    held = w.window_for_box(0.0, 0.0, 8.0, 8.0)
    before = {k: v.copy() for k, v in held.layers.items()}
    for box in far_boxes(10)[1:]:
        w.window_for_box(*box)
    for k, v in held.layers.items():
        np.testing.assert_array_equal(v, before[k], err_msg=k)


def test_a_layer_view_someone_holds_keeps_its_mapping_out_of_reuse():
    w = small_world(4)
    view = w.window_for_box(0.0, 0.0, 8.0, 8.0).layers["ground"][10:20]
    before = view.copy()
    for box in far_boxes(10)[1:]:
        w.window_for_box(*box)
    np.testing.assert_array_equal(view, before)


def test_a_reused_window_reads_zeros_where_it_is_not_filled_as_a_fresh_one_does():
    w = small_world(1)
    w.window_for_box(0.0, 0.0, 20.0, 20.0)  # fills a mapping with terrain
    for box in far_boxes(5)[1:]:
        w.window_for_box(*box)
    # A window over 4 x 4 tiles of which the box needs one: the rest must read as a fresh mapping.
    win = w.window(0.0, 0.0, 25.0, 25.0, need=(1.0, 1.0, 2.0, 2.0))
    n = w.n
    assert win.filled.sum() == 1
    for k, v in win.layers.items():
        assert not v[n + 1 :, :].any() and not v[:, n + 1 :].any(), k


def test_pool_must_not_be_negative():
    with pytest.raises(ValueError, match="pool must be >= 0"):
        WindowMemory(-1)


@settings(max_examples=10, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0), st.floats(0.5, 12.0), st.floats(0.5, 12.0)),
        min_size=1,
        max_size=8,
    ),
    st.integers(0, 2**31 - 1),
)
def test_pooled_and_fresh_windows_read_the_same(boxes, seed):
    """Any sequence of boxes (new windows, reused mappings, cached ones) reads the same values."""
    pooled, fresh = small_world(4), small_world(0)
    rng = np.random.default_rng(seed)
    for x0, y0, wx, wy in boxes:
        x = x0 + wx * rng.random(100)
        y = y0 + wy * rng.random(100)
        box = (float(x.min()), float(y.min()), float(x.max()), float(y.max()))
        a = pooled.window_for_box(*box).sample(x, y, **NAMES)
        b = fresh.window_for_box(*box).sample(x, y, **NAMES)
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)
