"""The world windows' memory (hdif.sim.world.WindowMemory): a mapping whose window is gone is
reused for the next window, one still held by anyone is not, and what the windows read does not
depend on it (``window_pool=0``, a fresh mapping per window, is the reference)."""

import functools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.sim.world import WindowMemory, World, window_tiles_for_box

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


@settings(max_examples=15, deadline=None)
@given(st.floats(-200.0, 200.0), st.floats(-200.0, 200.0), st.floats(0.0, 30.0), st.floats(0.0, 30.0))
def test_no_window_for_a_box_spans_more_tiles_than_the_bound(x0, y0, bx, by):
    """window_tiles_for_box bounds the window that window_for_box makes, wherever the box lies."""
    w = small_world(0)
    win = w.window_for_box(x0, y0, x0 + bx, y0 + by)
    na, nb = win.filled.shape
    assert na <= window_tiles_for_box(bx, w.tile_size) and nb <= window_tiles_for_box(by, w.tile_size)


def test_the_bound_is_reached_by_a_box_off_the_tile_edges():
    w = small_world(0)
    # 10 m + half a tile each side from 0.1 m: 16.5 m over tiles of 6.4 m, 0.1 m past an edge.
    assert w.window_for_box(0.1, 0.1, 10.1, 10.1).filled.shape == (4, 4) == (window_tiles_for_box(10.0, 6.4),) * 2
    with pytest.raises(ValueError, match="box_m >= 0"):
        window_tiles_for_box(-1.0, 6.4)


def test_presized_mappings_are_made_at_once_and_no_window_within_the_bound_maps_more():
    w = small_world(4)
    size = w.presize_windows([(12.0, 8.0)])
    mem = w.window_memory
    assert mem.mapped == 4 and all(len(m) == size for m, _ in mem._kept)
    rng = np.random.default_rng(0)
    for _ in range(30):  # boxes up to 12 x 8 or 8 x 12 (the bound is either way round)
        x, y = rng.uniform(-100, 100, 2)
        bx, by = rng.uniform(0.5, 12.0), rng.uniform(0.5, 8.0)
        if rng.random() < 0.5:
            bx, by = by, bx
        w.window_for_box(x, y, x + bx, y + by)
    assert mem.mapped == 4 and len(mem._kept) == 4
    # A larger window than the bound still works: a free mapping is replaced, as without presizing.
    w.window_for_box(300.0, 300.0, 340.0, 340.0)
    assert mem.mapped == 5


def test_without_presizing_a_larger_window_than_any_before_maps_anew():
    w = small_world(4)
    for box in far_boxes(6, size=2.0):
        w.window_for_box(*box)
    settled = w.window_memory.mapped
    w.window_for_box(500.0, 500.0, 512.0, 508.0)
    assert w.window_memory.size_bytes == 0 and w.window_memory.mapped == settled + 1


def test_presized_mappings_are_resident_from_the_start():
    mem = WindowMemory(2, size_bytes=8 << 20)
    # Written when made: a page is counted in the RSS from its first write.
    assert all(np.frombuffer(m, dtype=np.uint8)[::4096].sum() == 0 for m, _ in mem._kept)
    assert mem.mapped == 2
    with pytest.raises(ValueError, match="size_bytes must be >= 0"):
        WindowMemory(2, size_bytes=-1)
    assert WindowMemory(0, size_bytes=8 << 20).mapped == 0  # nothing is kept without a pool


@settings(max_examples=10, deadline=None)
@given(
    st.lists(
        st.tuples(st.floats(-60.0, 60.0), st.floats(-60.0, 60.0), st.floats(0.5, 16.0), st.floats(0.5, 16.0)),
        min_size=1,
        max_size=8,
    ),
    st.integers(0, 2**31 - 1),
)
def test_presized_and_fresh_windows_read_the_same(boxes, seed):
    """Presized mappings (boxes within the bound and beyond it) read as fresh ones."""
    pooled, fresh = small_world(4), small_world(0)
    pooled.presize_windows([(12.0, 12.0)])
    rng = np.random.default_rng(seed)
    for x0, y0, wx, wy in boxes:
        x = x0 + wx * rng.random(100)
        y = y0 + wy * rng.random(100)
        box = (float(x.min()), float(y.min()), float(x.max()), float(y.max()))
        a = pooled.window_for_box(*box).sample(x, y, **NAMES)
        b = fresh.window_for_box(*box).sample(x, y, **NAMES)
        for name in a:
            np.testing.assert_array_equal(a[name], b[name], err_msg=name)


@functools.lru_cache(maxsize=1)
def _atv_lidar_and_presize():
    from hdif.sim.robot import RobotProfile
    from hdif.sim.sensors import Lidar

    lidar = Lidar(RobotProfile.load("atv"))
    world = World.uniform("short_grass", seed=0, window_pool=0)  # no pool: nothing mapped for the size
    return lidar, world, world.presize_windows(lidar.cast_boxes())


@settings(max_examples=30, deadline=None)
@given(st.floats(-np.pi, np.pi), st.floats(-0.08, 0.08), st.floats(-0.08, 0.08))
def test_the_lidars_cast_box_fits_the_presized_mapping_at_any_heading_and_a_small_tilt(yaw, roll, pitch):
    """The box cast_columns asks for, from the lidar's pose (heading, roll and pitch within
    4.6 degrees), needs no larger window than World.presize_windows(Lidar.cast_boxes()) sized."""
    from hdif.geometry import rpy_to_matrix
    from hdif.sim.world import _window_bytes

    lidar, world, size = _atv_lidar_and_presize()
    R = rpy_to_matrix(roll, pitch, yaw) @ lidar.mount_R
    col = R @ lidar._col0
    alpha = np.arctan2(col[1], col[0])
    px, py = np.cos(alpha)[:, None] * lidar.ranges, np.sin(alpha)[:, None] * lidar.ranges
    a = window_tiles_for_box(float(px.max() - px.min()), world.tile_size)
    b = window_tiles_for_box(float(py.max() - py.min()), world.tile_size)
    assert _window_bytes((a * world.n + 1, b * world.n + 1)) <= size


def test_the_simulator_presizes_only_when_asked():
    from hdif.sim.robot import RobotProfile
    from hdif.sim.simulator import Simulator

    atv = RobotProfile.load("atv")
    plain = World.uniform("short_grass", seed=0)
    Simulator(plain, atv, seed=0)
    # Only the start's lookups: a mapping as large as their window.
    assert plain.window_memory.size_bytes == 0 and plain.window_memory.mapped < plain.window_memory.pool
    sized = World.uniform("short_grass", seed=0)
    Simulator(sized, atv, seed=0, presize_windows=True)
    mem = sized.window_memory
    assert mem.size_bytes > 0 and mem.mapped == mem.pool and all(len(m) == mem.size_bytes for m, _ in mem._kept)
