"""Sparse-cell fill and confidence (hdif.sparse_fill), the far view's map (far_view_config) and the
costmap's confidence layer (CostmapPredictor.cost_confidence)."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra import numpy as hnp

from hdif.mapping import LAYERS, LocalMap, LocalMapConfig, far_view_config
from hdif.sparse_fill import FILLED_LAYERS, FillConfig, box_sum, cell_confidence, fill_sparse, window_mean


def layers_from(counts, rng):
    """Map layers with random values in the observed cells (counts > 0), NaN elsewhere."""
    observed = counts > 0
    out = {}
    for n in FILLED_LAYERS:
        v = rng.uniform(-1.0, 1.0, counts.shape).astype(np.float32)
        out[n] = np.where(observed, v, np.nan).astype(np.float32)
    out["unknown"] = (~observed).astype(np.float32)
    return out


def test_box_sum_matches_a_direct_sum():
    rng = np.random.default_rng(0)
    a = rng.uniform(size=(7, 9))
    k = 2
    ref = np.zeros_like(a)
    for r in range(7):
        for c in range(9):
            ref[r, c] = a[max(r - k, 0) : r + k + 1, max(c - k, 0) : c + k + 1].sum()
    np.testing.assert_allclose(box_sum(a, k), ref, rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(box_sum(a, 0), a)
    with pytest.raises(ValueError, match="k must be"):
        box_sum(a, -1)


def test_hand_computed_fill_and_confidence():
    # A 5 x 5 map, two observed cells in the middle row; k = 1 (3 x 3 squares).
    counts = np.zeros((5, 5))
    counts[2, 1], counts[2, 3] = 1, 3
    L = layers_from(counts, np.random.default_rng(1))
    L["height_mean"][2, 1], L["height_mean"][2, 3] = 0.0, 0.4
    out = fill_sparse(L, counts, 1, min_confidence=0.05)
    # The centre sees both: count-weighted mean (1 * 0 + 3 * 0.4) / 4 = 0.3, confidence 2/9.
    assert out["height_mean"][2, 2] == pytest.approx(0.3)
    assert out["confidence"][2, 2] == pytest.approx(2 / 9)
    # A corner cell sees neither: stays empty (NaN), unknown, confidence 0.
    assert np.isnan(out["height_mean"][0, 0]) and out["unknown"][0, 0] == 1 and out["confidence"][0, 0] == 0
    # (1, 0) sees only (2, 1): its value, confidence 1/9 (cells beyond the map count as empty).
    assert out["height_mean"][1, 0] == pytest.approx(0.0) and out["confidence"][1, 0] == pytest.approx(1 / 9)
    # Observed cells: untouched, confidence 1.
    assert out["height_mean"][2, 3] == pytest.approx(0.4) and out["confidence"][2, 3] == 1.0
    assert out["unknown"][2, 3] == 0 and out["unknown"][2, 2] == 0
    # min_confidence above 2/9: nothing is filled.
    none = fill_sparse(L, counts, 1, min_confidence=0.25)
    assert np.array_equal(none["unknown"], L["unknown"])
    assert set(np.unique(none["confidence"])) == {0.0, 1.0}


def test_no_fill_is_the_unfilled_map_with_its_confidence():
    counts = np.zeros((4, 6))
    counts[1, 2] = 2
    L = layers_from(counts, np.random.default_rng(2))
    out = fill_sparse(L, counts, 0)
    for n in LAYERS:
        np.testing.assert_array_equal(out[n], L[n])
    np.testing.assert_array_equal(out["confidence"], cell_confidence(L))
    assert FillConfig().enabled is False and FillConfig().cells(0.05) == 0
    assert FillConfig(0.3).cells(0.05) == 6 and FillConfig(0.01).cells(0.05) == 1


def test_bad_input_is_refused_with_a_clear_message():
    counts = np.zeros((3, 3))
    L = layers_from(counts, np.random.default_rng(3))
    with pytest.raises(ValueError, match="counts have shape"):
        fill_sparse(L, np.zeros((2, 3)), 1)
    with pytest.raises(ValueError, match="missing layer"):
        fill_sparse({"unknown": L["unknown"]}, counts, 1)
    with pytest.raises(ValueError, match="finite and >= 0"):
        fill_sparse(L, np.full((3, 3), -1.0), 1)
    with pytest.raises(ValueError, match="radius"):
        FillConfig(-0.1)
    with pytest.raises(ValueError, match="min_confidence"):
        FillConfig(0.3, 0.0)


@settings(max_examples=60, deadline=None)
@given(
    counts=hnp.arrays(np.int64, st.tuples(st.integers(1, 12), st.integers(1, 12)), elements=st.integers(0, 4)),
    k=st.integers(0, 4),
    min_conf=st.floats(0.01, 1.0),
    seed=st.integers(0, 2**16),
)
def test_fill_invariants(counts, k, min_conf, seed):
    """Confidence in [0, 1] and exactly 1 on observed cells; observed cells unchanged; every filled
    value within the range of its layer's observed values (and of its own neighbourhood's);
    unknown = (confidence == 0); a filled cell's confidence < 1."""
    rng = np.random.default_rng(seed)
    counts = counts.astype(np.float64)
    L = layers_from(counts, rng)
    out = fill_sparse(L, counts, k, min_conf)
    conf = out["confidence"]
    observed = counts > 0
    assert conf.dtype == np.float32 and np.all((conf >= 0) & (conf <= 1))
    assert np.all(conf[observed] == 1.0)
    assert np.all(conf[~observed] < 1.0)
    np.testing.assert_array_equal(out["unknown"], (conf <= 0).astype(np.float32))
    filled = ~observed & (conf > 0)
    assert np.all(conf[filled] >= min_conf - 1e-6)
    for n in FILLED_LAYERS:
        np.testing.assert_array_equal(out[n][observed], L[n][observed])
        assert np.all(np.isnan(out[n][~observed & ~filled]))
        if filled.any():
            vals = out[n][filled]
            assert np.all(np.isfinite(vals))
            assert vals.min() >= L[n][observed].min() and vals.max() <= L[n][observed].max()
            for r, c in zip(*np.nonzero(filled)):
                near = L[n][max(r - k, 0) : r + k + 1, max(c - k, 0) : c + k + 1]
                near = near[np.isfinite(near)]
                assert near.min() - 1e-6 <= out[n][r, c] <= near.max() + 1e-6


@settings(max_examples=30, deadline=None)
@given(value=st.floats(-3.0, 3.0, width=32), density=st.floats(0.05, 0.9), seed=st.integers(0, 2**16))
def test_a_uniform_surface_is_filled_with_its_own_value(value, density, seed):
    rng = np.random.default_rng(seed)
    counts = (rng.uniform(size=(15, 15)) < density) * rng.integers(1, 5, (15, 15))
    if not counts.any():
        counts[7, 7] = 1
    L = layers_from(counts, rng)
    L["height_mean"] = np.where(counts > 0, np.float32(value), np.nan).astype(np.float32)
    out = fill_sparse(L, counts, 2)
    filled = (counts == 0) & (out["confidence"] > 0)
    np.testing.assert_array_equal(out["height_mean"][filled], np.float32(value))


def test_window_mean_and_cell_confidence():
    a = np.zeros((5, 5), np.float32)
    a[2, 2] = 1.0
    w = window_mean(a, 1)
    assert w[2, 2] == pytest.approx(1 / 9) and w[0, 0] == 0 and w[1, 1] == pytest.approx(1 / 9)
    assert w.dtype == np.float32
    L = {"unknown": np.array([[0.0, 1.0]], np.float32)}
    np.testing.assert_array_equal(cell_confidence(L), [[1.0, 0.0]])
    L["confidence"] = np.array([[1.0, 0.25]], np.float32)
    np.testing.assert_array_equal(cell_confidence(L), [[1.0, 0.25]])


def test_local_map_counts_follow_the_layers_through_scrolling():
    cfg = LocalMapConfig(resolution=0.5, length_x=4.0, length_y=4.0, lookahead=0.0)
    m = LocalMap(cfg)
    xyz = np.array([[0.1, 0.1, 0.0], [0.1, 0.1, 0.1], [1.3, -0.7, 0.0]], np.float32)
    rgb = np.zeros((3, 3), np.uint8)
    m.insert(xyz, rgb, pose=(0.0, 0.0, 0.0, 0.0))
    m.insert(xyz[2:], rgb[2:], pose=(0.6, -0.4, 0.0, 0.0))  # scrolls by whole cells
    c = m.counts()
    L = m.layers()
    np.testing.assert_array_equal(c > 0, L["unknown"] == 0)
    assert sorted(c[c > 0].tolist()) == [2.0, 2.0]


def test_far_view_config_reaches_speed_times_horizon():
    base = LocalMapConfig(resolution=0.05)
    far, view = far_view_config(base, 3.5, 5.0)
    ahead = far.lookahead + 0.5 * far.length_x
    behind = 0.5 * far.length_x - far.lookahead
    assert ahead == pytest.approx(3.5 * 5.0 + 1.0) and behind == pytest.approx(2.0)
    # Square (the robot may head anywhere in the odom-aligned map); the model's window is the
    # heading-aligned strip as long as the map and as wide as the paper's.
    assert far.resolution == base.resolution and far.length_y == far.length_x and far.rows == far.cols == 410
    assert view == (pytest.approx(20.5), pytest.approx(12.0))
    # Scales with speed x horizon; never shorter than the paper's map.
    assert far_view_config(base, 7.0, 5.0)[0].length_x == pytest.approx(2.0 + 35.0 + 1.0)
    assert far_view_config(base, 1.0, 5.0) == (base, (12.0, 12.0))
    assert far_view_config(LocalMapConfig(), 3.3, 5.0)[0].length_x == pytest.approx(19.5)  # whole 2 cm cells
    with pytest.raises(ValueError, match="speed"):
        far_view_config(base, -1.0, 5.0)
    with pytest.raises(ValueError, match="horizon_s"):
        far_view_config(base, 3.5, math.nan)


def test_costmap_confidence_layer():
    """The published ``confidence`` is the mean input confidence over the 2 m square around each
    cell, 0 where the cost is the unknown fill; with a filled map it takes the fill's values."""
    import torch

    from hdif.grid import GridGeometry
    from hdif.infer import CostmapPredictor
    from hdif.models import build_model

    torch.manual_seed(0)
    pred = CostmapPredictor(
        build_model({"type": "dense-fourier-vel"}), speeds=(3.0,), method="dense", autocast=False, device="cpu"
    )
    g = GridGeometry(0.1, 60, 60, 0.0, 0.0)
    rng = np.random.default_rng(4)
    counts = np.zeros(g.shape)
    counts[:30, :] = 1  # the +x half observed
    L = layers_from(counts, rng)
    out = pred.predict(L, g, (0.0, 0.0, 0.0), 3.0).layers
    conf, unknown = out["confidence"], out["unknown"] > 0.5
    assert conf.shape == g.shape and np.all((conf >= 0) & (conf <= 1))
    assert np.all(conf[unknown] == 0)
    # Deep in the observed half (and 1 m from the map's edges) the whole window is observed.
    assert np.allclose(conf[10:19, 10:50], 1.0)
    # Straddling the edge of the observed half: the observed share of the window.
    k = 10
    expect = window_mean((counts > 0).astype(np.float32), k)
    np.testing.assert_allclose(conf[~unknown], expect[~unknown], atol=1e-6)
    # A filled map: the confidence it carries, window-averaged; the paper's costs where observed.
    filled = fill_sparse(L, counts, 3)
    out_f = pred.predict(filled, g, (0.0, 0.0, 0.0), 3.0).layers
    expect_f = window_mean(filled["confidence"], k)
    ok = out_f["unknown"] < 0.5
    np.testing.assert_allclose(out_f["confidence"][ok], expect_f[ok], atol=1e-6)
    assert out_f["confidence"][ok].max() <= 1.0


def test_view_size_restricts_the_dense_model_to_the_heading_strip():
    """With ``view_size`` the dense path runs on the heading-aligned strip only: inside it the
    costs equal the whole-map run's (same windows), outside they are unknown with confidence 0."""
    import torch

    from hdif.grid import GridGeometry
    from hdif.infer import CostmapPredictor
    from hdif.models import build_model

    torch.manual_seed(1)
    model = build_model({"type": "dense-fourier-vel"})
    g = GridGeometry(0.1, 80, 80, 1.0, -2.0)
    rng = np.random.default_rng(5)
    counts = (rng.uniform(size=g.shape) < 0.8).astype(np.float64)
    L = layers_from(counts, rng)
    L["height_std"] = np.abs(L["height_std"])
    yaw = 0.7
    full = CostmapPredictor(model, speeds=(3.0,), method="dense", autocast=False, device="cpu")
    strip = CostmapPredictor(model, speeds=(3.0,), method="dense", autocast=False, device="cpu", view_size=(8.0, 4.0))
    a = full.predict(L, g, (0.0, 0.0, yaw), 3.0).layers
    b = strip.predict(L, g, (0.0, 0.0, yaw), 3.0).layers
    inside = strip.in_view(g, yaw)
    assert 0.3 < inside.mean() < 0.7
    px, py = g.position(np.arange(80)[:, None], np.arange(80)[None, :])
    lateral = -np.sin(yaw) * (px - g.center_x) + np.cos(yaw) * (py - g.center_y)
    along = np.cos(yaw) * (px - g.center_x) + np.sin(yaw) * (py - g.center_y)
    core = (np.abs(lateral) < 0.9) & (np.abs(along) < 3.0)
    np.testing.assert_allclose(b["cost"][core], a["cost"][core], atol=1e-4)
    assert np.all(b["unknown"][~inside] == 1) and np.all(b["confidence"][~inside] == 0)
    assert np.all(b["cost"][~inside] == strip.unknown_cost)
    with pytest.raises(ValueError, match="view_size"):
        CostmapPredictor(model, speeds=(3.0,), method="dense", view_size=(8.0, -1.0))


def test_fill_region_and_the_cropped_fill():
    """Only eligible cells are filled, each exactly as the whole-map fill fills it (the crop keeps
    every neighbourhood); fill_region: from_m ahead of the robot and inside the view strip."""
    from hdif.grid import GridGeometry
    from hdif.sparse_fill import apply_fill, fill_region

    g = GridGeometry(0.1, 100, 100, 5.0, 0.0)
    rng = np.random.default_rng(6)
    counts = (rng.uniform(size=g.shape) < 0.2) * rng.integers(1, 4, g.shape)
    L = layers_from(counts, rng)
    pose = (0.0, 0.0, 0.0)  # the map centre is 5 m ahead
    region = fill_region(g, pose, from_m=6.0, view=(10.0, 4.0), margin_m=1.0)
    px, py = g.position(np.arange(100)[:, None], np.arange(100)[None, :])
    expect = np.broadcast_to((px >= 6.0) & (np.abs(py) <= 3.0), g.shape)
    np.testing.assert_array_equal(region, expect)
    assert fill_region(g, pose) is None
    whole = fill_sparse(L, counts, 3)
    part = apply_fill(L, counts, FillConfig(0.3, 0.05, 6.0), g, pose, (10.0, 4.0))
    filled = (counts == 0) & (part["confidence"] > 0)
    assert filled.any() and not np.any(filled & ~region)
    for n in FILLED_LAYERS + ("confidence",):
        np.testing.assert_allclose(part[n][region], whole[n][region], rtol=1e-5, atol=1e-6)  # running-sum rounding
        np.testing.assert_array_equal(part[n][~region & (counts > 0)], whole[n][~region & (counts > 0)])
    assert np.all(part["unknown"][~region] == L["unknown"][~region])
