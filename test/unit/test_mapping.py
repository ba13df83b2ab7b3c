"""BEV mapping: cells, statistics, scrolling, bad points, the aggregated map."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.mapping import LAYERS, AggregatedMap, CellStatistics, LocalMap, LocalMapConfig

SMALL = LocalMapConfig(resolution=0.5, length_x=4.0, length_y=4.0, lookahead=0.0)


def pts(*rows):
    a = np.array(rows, dtype=np.float64)
    return a[:, :3].astype(np.float32), a[:, 3:].astype(np.uint8)


def test_point_lands_in_hand_computed_cell():
    m = LocalMap(SMALL)
    xyz, rgb = pts([1.9, -0.2, 0.3, 255, 0, 51])
    rep = m.insert(xyz, rgb, pose=(0.0, 0.0, 0.0, 0.0))
    assert rep.n_inserted == 1
    # 8 x 8 cells, centre (0, 0), (+x, +y) edge at (2, 2): row = floor((2 - 1.9) / 0.5) = 0,
    # col = floor((2 - -0.2) / 0.5) = 4.
    L = m.layers()
    assert set(L) == set(LAYERS) and all(v.shape == (8, 8) and v.dtype == np.float32 for v in L.values())
    known = np.argwhere(L["unknown"] == 0)
    np.testing.assert_array_equal(known, [[0, 4]])
    assert L["r"][0, 4] == pytest.approx(1.0) and L["g"][0, 4] == 0 and L["b"][0, 4] == pytest.approx(0.2)
    for k in ("height_min", "height_max", "height_mean"):
        assert L[k][0, 4] == pytest.approx(0.3)
    assert L["height_std"][0, 4] == 0.0
    # everything else is unknown: NaN in value layers, 1 in the mask
    assert np.isnan(L["height_mean"]).sum() == 63 and L["unknown"].sum() == 63
    assert m.geometry.position(0, 4) == (pytest.approx(1.75), pytest.approx(-0.25))


def test_map_centre_is_look_ahead_along_heading_snapped_to_cells():
    m = LocalMap(LocalMapConfig(resolution=0.5, length_x=4.0, length_y=4.0, lookahead=1.0))
    m.set_pose(0.1, 0.0, math.pi / 2, 0.0)
    g = m.geometry
    # robot + 1 m along +y = (0.1, 1.0); cells snap the centre to a multiple of 0.5
    assert (g.center_x, g.center_y) == (pytest.approx(0.0), pytest.approx(1.0))
    default = LocalMapConfig()
    assert (default.rows, default.cols) == (600, 600)
    dm = LocalMap(default)
    dm.set_pose(0, 0, 0, 0)
    # paper: -2..10 m in front of the robot when driving along x
    assert dm.geometry.center_x - dm.geometry.length_x / 2 == pytest.approx(-2.0)
    assert dm.geometry.center_x + dm.geometry.length_x / 2 == pytest.approx(10.0)


@settings(max_examples=30, deadline=None, derandomize=True)
@given(seed=st.integers(0, 2**31 - 1), n_batches=st.integers(1, 6), offset=st.sampled_from([0.0, 1000.0]))
def test_cell_statistics_match_numpy(seed, n_batches, offset):
    rng = np.random.default_rng(seed)
    m = LocalMap(SMALL)
    m.set_pose(0.0, 0.0, 0.0, offset)
    all_xyz, all_rgb = [], []
    for _ in range(n_batches):
        n = int(rng.integers(0, 200))
        xyz = np.column_stack([rng.uniform(-2, 2, n), rng.uniform(-2, 2, n), offset + rng.normal(0, 0.01, n)])
        rgb = rng.integers(0, 256, (n, 3), dtype=np.uint8)
        m.insert(xyz, rgb)
        all_xyz.append(xyz)
        all_rgb.append(rgb)
    xyz, rgb = np.concatenate(all_xyz), np.concatenate(all_rgb)
    L = m.layers(reference_z=offset)
    r, c, inside = m.geometry.index(xyz[:, 0], xyz[:, 1])
    assert inside.all()
    for cell in set(zip(r.tolist(), c.tolist())):
        sel = (r == cell[0]) & (c == cell[1])
        z = xyz[sel, 2] - offset
        assert L["height_mean"][cell] == pytest.approx(z.mean(), abs=1e-6)
        assert L["height_min"][cell] == pytest.approx(z.min(), abs=1e-6)
        assert L["height_max"][cell] == pytest.approx(z.max(), abs=1e-6)
        # 1 cm spread on a 1 km offset: a naive E[z^2] - E[z]^2 in float64 would lose this
        assert L["height_std"][cell] == pytest.approx(z.std(), rel=1e-4, abs=1e-7)
        np.testing.assert_allclose([L[k][cell] for k in "rgb"], rgb[sel].mean(axis=0) / 255.0, rtol=1e-6)
        assert L["unknown"][cell] == 0.0
    assert (L["unknown"] == 0).sum() == len(set(zip(r.tolist(), c.tolist())))


def test_variance_is_stable_where_naive_sums_fail():
    z = 1e4 + np.random.default_rng(7).normal(0.0, 1e-3, 2000)
    acc = CellStatistics(1, 1)
    for chunk in np.array_split(z, 7):
        acc.add(np.zeros(len(chunk), dtype=np.int64), chunk, np.zeros((len(chunk), 3), np.uint8))
    std = acc.layers(reference_z=1e4)["height_std"][0, 0]
    assert std == pytest.approx(z.std(), rel=1e-4)
    naive = math.sqrt(max(np.mean(z.astype(np.float32) ** 2) - np.mean(z.astype(np.float32)) ** 2, 0.0))
    assert abs(naive - z.std()) > 10 * z.std()  # what float32 sums of squares would have produced


def test_scrolling_keeps_data_at_the_same_world_position():
    rng = np.random.default_rng(8)
    cfg = LocalMapConfig(resolution=0.1, length_x=6.0, length_y=6.0, lookahead=1.0)
    m = LocalMap(cfg)
    xyz = np.column_stack([rng.uniform(-1.9, 3.9, 500), rng.uniform(-2.9, 2.9, 500), rng.normal(0, 0.2, 500)])
    rgb = rng.integers(0, 256, (500, 3), dtype=np.uint8)
    m.insert(xyz, rgb, pose=(0.0, 0.0, 0.0, 0.0))
    before = m.layers()
    g0 = m.geometry
    shift = m.set_pose(1.234, -0.71, 0.3, 0.0)  # not whole cells, turned: still whole-cell scroll
    assert shift != (0, 0) and m.n_scrolls == 1
    after = m.layers()
    g1 = m.geometry
    # the map moved by whole cells
    assert ((g1.center_x - g0.center_x) / 0.1) == pytest.approx(round((g1.center_x - g0.center_x) / 0.1))
    r0, c0, in0 = g0.index(xyz[:, 0], xyz[:, 1])
    r1, c1, in1 = g1.index(xyz[:, 0], xyz[:, 1])
    assert in0.all() and 0 < in1.sum() < len(xyz)
    for k in LAYERS:
        np.testing.assert_array_equal(after[k][r1[in1], c1[in1]], before[k][r0[in1], c0[in1]])
    # cells that scrolled in are unknown
    assert after["unknown"].sum() > before["unknown"].sum()
    # a point inserted after the scroll lands in the same cell as before at the same world position
    m.insert(xyz[in1][:1], rgb[in1][:1])
    assert m.layers()["unknown"][r1[in1][0], c1[in1][0]] == 0.0
    # moving far away clears everything
    m.set_pose(100.0, 100.0, 0.0, 0.0)
    assert m.layers()["unknown"].all()


def test_heights_are_relative_to_the_robot_base():
    m = LocalMap(SMALL)
    xyz, rgb = pts([0.1, 0.1, 5.3, 0, 0, 0], [0.1, 0.1, 7.5, 0, 0, 0])
    rep = m.insert(xyz, rgb, pose=(0.0, 0.0, 0.0, 5.0))
    assert rep.n_too_high == 1 and rep.n_inserted == 1  # 2.5 m above the base: overhang, dropped
    r, c, _ = m.geometry.index(0.1, 0.1)
    assert m.layers()["height_mean"][r, c] == pytest.approx(0.3, abs=1e-6)
    m.set_pose(0.0, 0.0, 0.0, 5.1)  # the robot climbed 10 cm, the map did not scroll
    assert m.layers()["height_mean"][r, c] == pytest.approx(0.2, abs=1e-6)


def test_nonfinite_outside_and_empty_points_are_counted():
    m = LocalMap(SMALL)
    xyz, rgb = pts(
        [0.1, 0.1, 0.0, 1, 2, 3],
        [np.nan, 0.1, 0.0, 1, 2, 3],
        [0.1, np.inf, 0.0, 1, 2, 3],
        [0.1, 0.1, -np.inf, 1, 2, 3],
        [50.0, 0.0, 0.0, 1, 2, 3],
    )
    rep = m.insert(xyz, rgb, pose=(0, 0, 0, 0))
    assert (rep.n_points, rep.n_inserted, rep.n_nonfinite, rep.n_outside, rep.n_too_high) == (5, 1, 3, 1, 0)
    assert np.isfinite(np.nan_to_num(m.layers()["height_mean"], nan=0.0)).all()
    rep = m.insert(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.uint8))
    assert rep.n_points == 0 and rep.n_inserted == 0


def test_bad_input_is_rejected_with_clear_errors():
    m = LocalMap(SMALL)
    with pytest.raises(RuntimeError, match="no pose"):
        m.insert(np.zeros((1, 3), np.float32), np.zeros((1, 3), np.uint8))
    with pytest.raises(RuntimeError, match="no pose"):
        m.layers()
    with pytest.raises(ValueError, match=r"shape \(N, 3\)"):
        m.insert(np.zeros((4,), np.float32), np.zeros((4,), np.uint8), pose=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="uint8"):
        m.insert(np.zeros((1, 3), np.float32), np.zeros((1, 3), np.float32), pose=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="rgb must have shape"):
        m.insert(np.zeros((2, 3), np.float32), np.zeros((1, 3), np.uint8), pose=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="floating point"):
        m.insert(np.zeros((1, 3), np.int32), np.zeros((1, 3), np.uint8), pose=(0, 0, 0, 0))
    with pytest.raises(ValueError, match="pose must be finite"):
        m.set_pose(0.0, np.nan, 0.0, 0.0)
    with pytest.raises(ValueError, match="whole number of cells"):
        LocalMapConfig(resolution=0.03, length_x=1.0)
    with pytest.raises(ValueError, match="resolution"):
        LocalMapConfig(resolution=0.0)
    with pytest.raises(ValueError, match="unknown keys"):
        LocalMapConfig.from_dict({"resolutoin": 0.1})
    assert LocalMapConfig.from_dict({"resolution": 0.1, "length_x": 5}).rows == 50


# --- aggregated map ----------------------------------------------------------------------------


def random_cloud(rng, n, x0, y0, span=5.0):
    xyz = np.column_stack([x0 + rng.uniform(-span, span, n), y0 + rng.uniform(-span, span, n), rng.normal(0, 0.2, n)])
    return xyz.astype(np.float32), rng.integers(0, 256, (n, 3), dtype=np.uint8)


def test_aggregated_map_agrees_with_local_map_across_tiles():
    rng = np.random.default_rng(9)
    cfg = LocalMapConfig(resolution=0.1, length_x=6.0, length_y=6.0, lookahead=0.0)
    local = LocalMap(cfg)
    agg = AggregatedMap(resolution=0.1, tile_cells=16)  # small tiles: a cloud spans many, negative keys too
    for k in range(4):
        # within every pose's local window, so the local map loses nothing to scrolling
        xyz, rgb = random_cloud(rng, 3000, 0.0, -0.3, span=2.0)
        local.insert(xyz, rgb, pose=(0.3 * k - 0.5, -0.2 * k, 0.1, 0.0))
        agg.insert(xyz, rgb, base_z=0.0)
    L = local.layers()
    W = agg.window(local.geometry, reference_z=0.0)
    for k in LAYERS:
        np.testing.assert_allclose(W[k], L[k], atol=2e-5, equal_nan=True, err_msg=k)
    assert len(agg.tiles) > 4
    x_min, x_max, y_min, y_max = agg.bounds()
    assert x_min < -2 and x_max > 2 and y_min < -2.3 and y_max > 1.7


def test_aggregated_map_region_and_alignment():
    rng = np.random.default_rng(10)
    agg = AggregatedMap(resolution=0.1, tile_cells=10)  # 1 m tiles
    agg.restrict_to(np.array([[0.0, 0.0]]), radius=0.5)
    xyz, rgb = random_cloud(rng, 2000, 0.0, 0.0, span=4.0)
    rep = agg.insert(xyz, rgb, base_z=0.0)
    assert rep.n_outside > 0 and rep.n_inserted + rep.n_outside == 2000
    assert len(agg.tiles) <= 4  # only tiles touching the 1 m square around the origin
    assert agg.memory_bytes == len(agg.tiles) * 8 * 10 * 10 * 4
    g = agg.aligned_geometry(0.03, -0.02, 20, 20)
    assert (g.center_x, g.center_y) == (pytest.approx(0.0), pytest.approx(0.0))
    with pytest.raises(ValueError, match="not aligned"):
        agg.window(g.moved_to(0.05, 0.0))
    with pytest.raises(ValueError, match="resolution"):
        agg.window(type(g)(0.2, 10, 10))
    with pytest.raises(ValueError, match="empty"):
        AggregatedMap().bounds()
    with pytest.raises(ValueError, match="base_z"):
        agg.insert(xyz, rgb, base_z=float("nan"))


def test_circular_buffer_matches_an_independent_model_over_many_scrolls():
    """Drive loops so the buffer offsets wrap many times; compare every cell to a dict model that
    keeps, per world cell, the heights inserted since the cell last entered the map."""
    rng = np.random.default_rng(14)
    cfg = LocalMapConfig(resolution=0.25, length_x=5.0, length_y=4.0, lookahead=1.0)
    m = LocalMap(cfg)
    model: dict = {}
    for k in range(60):
        a = 0.35 * k
        pose = (3.0 * math.cos(a), 3.0 * math.sin(a), a + math.pi / 2, 0.0)
        m.set_pose(*pose)
        g = m.geometry
        ex = round((g.center_x + g.length_x / 2) / g.resolution)
        ey = round((g.center_y + g.length_y / 2) / g.resolution)
        # cells that left the window are forgotten
        model = {w: v for w, v in model.items() if 0 <= w[0] + ex < g.rows and 0 <= w[1] + ey < g.cols}
        xyz = np.column_stack(
            [g.center_x + rng.uniform(-3, 3, 80), g.center_y + rng.uniform(-2.5, 2.5, 80), rng.normal(0, 0.3, 80)]
        )
        m.insert(xyz, np.zeros((80, 3), np.uint8))
        r, c, inside = g.index(xyz[:, 0], xyz[:, 1])
        for rr, cc, z in zip(r[inside], c[inside], xyz[inside, 2]):
            model.setdefault((rr - ex, cc - ey), []).append(z)
        if k % 7 == 0 or k == 59:
            L = m.layers()
            assert (L["unknown"] == 0).sum() == len(model)
            for (wr, wc), zs in model.items():
                assert L["height_mean"][wr + ex, wc + ey] == pytest.approx(np.mean(zs), abs=1e-6)
                assert L["height_max"][wr + ex, wc + ey] == pytest.approx(np.max(zs), abs=1e-6)
    assert m.n_scrolls > 40


def test_clear_rows_and_cols():
    acc = CellStatistics(3, 3)
    acc.add(np.arange(9), np.ones(9), np.zeros((9, 3), np.uint8))
    acc.clear_rows([0])
    acc.clear_cols([2])
    unk = acc.layers()["unknown"]
    np.testing.assert_array_equal(unk, [[1, 1, 1], [0, 0, 1], [0, 0, 1]])
