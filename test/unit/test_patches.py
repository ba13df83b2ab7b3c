"""Patch extraction: orientation (no flip/transpose), bilinear exactness, unknown handling, batching."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.grid import GridGeometry
from hdif.mapping import LAYERS, AggregatedMap, LocalMap, LocalMapConfig
from hdif.patches import (
    extract_patches,
    extract_patches_from_aggregated,
    patch_pixel_offsets,
    patch_world_positions,
)

GEOM = GridGeometry(resolution=0.05, rows=120, cols=100, center_x=0.3, center_y=-0.2)  # 6 x 5 m


def linear_layers(geom, fx, fy):
    """Every continuous layer = a different affine function of the cell centre's world position."""
    r, c = np.meshgrid(np.arange(geom.rows), np.arange(geom.cols), indexing="ij")
    x, y = geom.position(r, c)
    L = {k: (fx * (i + 1) * x + fy * y + 0.1 * i).astype(np.float32) for i, k in enumerate(LAYERS[:-1])}
    L["unknown"] = np.zeros(geom.shape, np.float32)
    return L


def hand_pixel_world(pose, i, j, size=2.0, px=64):
    """The documented convention, written out: row 0 = front, column 0 = left."""
    x0, y0, yaw = pose
    u = size / 2 - (i + 0.5) * size / px
    v = size / 2 - (j + 0.5) * size / px
    return x0 + math.cos(yaw) * u - math.sin(yaw) * v, y0 + math.sin(yaw) * u + math.cos(yaw) * v


@settings(max_examples=25, deadline=None, derandomize=True)
@given(
    x=st.floats(-1.0, 1.5),
    y=st.floats(-1.2, 0.8),
    yaw=st.floats(-math.pi, math.pi),
    fx=st.floats(-1, 1),
    fy=st.floats(-1, 1),
)
def test_bilinear_is_exact_on_affine_maps_at_any_yaw(x, y, yaw, fx, fy):
    L = linear_layers(GEOM, fx, fy)
    P = extract_patches(L, GEOM, [(x, y, yaw)])
    assert P.shape == (1, 8, 64, 64) and P.dtype == np.float32
    for i, j in ((0, 0), (0, 63), (63, 0), (17, 42), (63, 63)):
        wx, wy = hand_pixel_world((x, y, yaw), i, j)
        for ch in range(7):
            expected = fx * (ch + 1) * wx + fy * wy + 0.1 * ch
            assert P[0, ch, i, j] == pytest.approx(expected, abs=2e-4)
    assert (P[0, 7] == 0).all()


def test_orientation_marker_no_flip_no_transpose():
    # A 5 x 5 cell marker centred 0.6 m along +x and 0.3 m along +y of the robot, seen at 3 yaws.
    geom = GridGeometry(0.02, 300, 300, 0.0, 0.0)
    m = LocalMap(LocalMapConfig(resolution=0.02, length_x=6.0, length_y=6.0, lookahead=0.0))
    d = np.arange(-2, 3) * 0.02
    xyz = np.array([[0.61 + a, 0.31 + b, 0.5] for a in d for b in d], np.float32)  # cell centres
    m.insert(xyz, np.full((len(xyz), 3), [255, 0, 0], np.uint8), pose=(0, 0, 0, 0))
    L = m.layers()
    assert m.geometry == geom

    def marker_pixel(yaw):
        P = extract_patches(L, geom, [(0.0, 0.0, yaw)])
        known = np.argwhere(P[0, 7] == 0)
        return known.mean(axis=0)

    # yaw 0: forward = +x, left = +y. u = 0.61 -> row (1 - 0.61) * 32 - 0.5 = 11.98 ;
    # v = 0.31 -> column (1 - 0.31) * 32 - 0.5 = 21.58
    np.testing.assert_allclose(marker_pixel(0.0), [11.98, 21.58], atol=0.6)
    # yaw +90 deg (facing +y): the marker is 0.31 m ahead and 0.61 m to the right
    # u = 0.31 -> row 21.58 ; v = -0.61 -> column (1 + 0.61) * 32 - 0.5 = 51.02
    np.testing.assert_allclose(marker_pixel(math.pi / 2), [21.58, 51.02], atol=0.6)
    # yaw 180 deg: 0.61 m behind, 0.31 m to the right: row 51.02, column 41.42
    np.testing.assert_allclose(marker_pixel(math.pi), [51.02, 41.42], atol=0.6)
    # yaw -90 deg (facing -y): 0.31 m behind, 0.61 m to the left: row 41.42, column 11.98
    np.testing.assert_allclose(marker_pixel(-math.pi / 2), [41.42, 11.98], atol=0.6)
    # and the pixel value is the marker's: red, 0.5 m high
    P = extract_patches(L, geom, [(0.0, 0.0, 0.0)])
    r, c = np.argwhere(P[0, 7] == 0)[0]
    assert P[0, 0, r, c] == pytest.approx(1.0) and P[0, 5, r, c] == pytest.approx(0.5)


def test_yaw_zero_patch_is_the_map_subgrid():
    # 2 m patch at 0.05 m map with 40 pixels: pixel centres fall on cell centres exactly.
    rng = np.random.default_rng(11)
    L = {k: rng.random(GEOM.shape).astype(np.float32) for k in LAYERS[:-1]}
    L["unknown"] = np.zeros(GEOM.shape, np.float32)
    r0, c0 = 30, 25
    cx, cy = GEOM.position(r0 + 19.5, c0 + 19.5)  # centre between cells: a 40-cell block
    P = extract_patches(L, GEOM, [(float(cx), float(cy), 0.0)], pixels=40)
    for ch, k in enumerate(LAYERS[:-1]):
        np.testing.assert_allclose(P[0, ch], L[k][r0 : r0 + 40, c0 : c0 + 40], atol=1e-6)


def test_outside_map_is_unknown_not_zero():
    L = linear_layers(GEOM, 0.0, 0.0)
    edge_x = GEOM.center_x + GEOM.length_x / 2
    P = extract_patches(L, GEOM, [(edge_x, 0.0, 0.0)])  # the front half of the patch is off the map
    unk = P[0, 7]
    assert unk[:30].all() and not unk[34:].any()
    assert np.isnan(P[0, :7, :30]).all()
    assert np.isfinite(P[0, :7, 34:]).all()
    # fully outside
    far = extract_patches(L, GEOM, [(100.0, 100.0, 0.3)])
    assert far[0, 7].all() and np.isnan(far[0, :7]).all()


def test_unknown_cells_do_not_bleed_zeros_into_values():
    L = linear_layers(GEOM, 0.0, 0.0)
    for k in LAYERS[:-1]:
        L[k][:] = 0.7
    L["unknown"][:, :50] = 1.0  # left half of the columns (+y side) unknown
    for k in LAYERS[:-1]:
        L[k][:, :50] = np.nan
    P = extract_patches(L, GEOM, [(0.3, -0.2, 0.0)], pixels=64)
    vals = P[0, :7]
    known = P[0, 7] == 0
    assert known.any() and (~known).any()
    np.testing.assert_allclose(vals[:, known], 0.7, atol=1e-6)  # renormalised: no pull toward 0
    assert np.isnan(vals[:, ~known]).all()
    conservative = extract_patches(L, GEOM, [(0.3, -0.2, 0.0)], unknown_mode="any")
    assert conservative[0, 7].sum() >= P[0, 7].sum()


def test_batch_equals_one_by_one_and_height_reference():
    rng = np.random.default_rng(12)
    L = linear_layers(GEOM, 0.3, -0.2)
    L["unknown"][rng.random(GEOM.shape) < 0.2] = 1.0
    for k in LAYERS[:-1]:
        L[k][L["unknown"] == 1] = np.nan
    poses = np.column_stack([rng.uniform(-2, 2, 70), rng.uniform(-2, 2, 70), rng.uniform(-4, 4, 70)])
    href = rng.uniform(-1, 1, 70)
    batch = extract_patches(L, GEOM, poses, height_reference=href, chunk=16)
    for k in (0, 33, 69):
        one = extract_patches(L, GEOM, poses[k], height_reference=href[k])
        np.testing.assert_array_equal(batch[k], one[0])
    plain = extract_patches(L, GEOM, poses[:5])
    np.testing.assert_allclose(batch[:5, 3:6], plain[:, 3:6] - href[:5, None, None, None], atol=1e-5)
    np.testing.assert_array_equal(batch[:5, [0, 1, 2, 6, 7]], plain[:, [0, 1, 2, 6, 7]])  # std not shifted


def test_pixel_offsets_and_world_positions():
    u, v = patch_pixel_offsets(2.0, 4)
    np.testing.assert_allclose(u[:, 0], [0.75, 0.25, -0.25, -0.75])
    np.testing.assert_allclose(v[0], [0.75, 0.25, -0.25, -0.75])
    x, y = patch_world_positions([[1.0, 2.0, math.pi / 2]], 2.0, 4)
    assert (x[0, 0, 0], y[0, 0, 0]) == (pytest.approx(1.0 - 0.75), pytest.approx(2.0 + 0.75))


def test_bad_input():
    L = linear_layers(GEOM, 0.0, 0.0)
    with pytest.raises(ValueError, match=r"shape \(K, 3\)"):
        extract_patches(L, GEOM, np.zeros((3, 2)))
    with pytest.raises(ValueError, match="NaN"):
        extract_patches(L, GEOM, [[0.0, np.nan, 0.0]])
    bad = dict(L)
    del bad["height_std"]
    with pytest.raises(ValueError, match="missing"):
        extract_patches(bad, GEOM, [[0, 0, 0]])
    bad = dict(L, r=np.zeros((3, 3), np.float32))
    with pytest.raises(ValueError, match="layer 'r' has shape"):
        extract_patches(bad, GEOM, [[0, 0, 0]])
    with pytest.raises(ValueError, match="unknown_mode"):
        extract_patches(L, GEOM, [[0, 0, 0]], unknown_mode="max")
    with pytest.raises(ValueError, match="size_m"):
        extract_patches(L, GEOM, [[0, 0, 0]], size_m=0.0)
    with pytest.raises(ValueError, match="height_reference"):
        extract_patches(L, GEOM, [[0, 0, 0]], height_reference=np.nan)


def test_patches_from_aggregated_map_match_a_rendered_window():
    rng = np.random.default_rng(13)
    agg = AggregatedMap(resolution=0.05, tile_cells=32)
    n = 40000
    xyz = np.column_stack([rng.uniform(-1, 12, n), rng.uniform(-3, 3, n), rng.normal(0.5, 0.1, n)]).astype(np.float32)
    agg.insert(xyz, rng.integers(0, 256, (n, 3), dtype=np.uint8), base_z=0.0)
    t = np.linspace(0, 10, 25)
    poses = np.column_stack([t, 0.5 * np.sin(t), np.full_like(t, 0.2)])
    # small windows force several groups
    got = extract_patches_from_aggregated(agg, poses, height_reference=0.5, max_window_cells=120)
    geom = agg.aligned_geometry(5.0, 0.0, 360, 160)
    ref = extract_patches(agg.window(geom), geom, poses, height_reference=0.5)
    np.testing.assert_allclose(got, ref, atol=1e-6, equal_nan=True)
    with pytest.raises(ValueError, match="too small"):
        extract_patches_from_aggregated(agg, poses, max_window_cells=10)


@pytest.mark.parametrize("mode", ["nearest", "any"])
def test_torch_twin_matches_numpy(mode):
    torch = pytest.importorskip("torch")
    from hdif.patches import extract_patches_torch

    rng = np.random.default_rng(15)
    L = linear_layers(GEOM, 0.4, -0.3)
    L["unknown"][rng.random(GEOM.shape) < 0.3] = 1.0
    for k in LAYERS[:-1]:
        L[k][L["unknown"] == 1] = np.nan
    # poses near the edges too, so out-of-map handling is compared; odd yaws
    poses = np.column_stack([rng.uniform(-3.5, 3.5, 40), rng.uniform(-3.0, 2.6, 40), rng.uniform(-4, 4, 40)])
    href = rng.uniform(-1, 1, 40)
    ref = extract_patches(L, GEOM, poses, height_reference=href, unknown_mode=mode)
    got = extract_patches_torch(L, GEOM, poses, height_reference=href, unknown_mode=mode)
    assert isinstance(got, torch.Tensor) and got.shape == ref.shape and got.dtype == torch.float32
    got = got.numpy()
    # float32 sample coordinates: a pixel within ~1e-4 cell of a cell-centre midline may round
    # to the other nearest cell; allow a handful of such pixels, nothing systematic.
    mismatch = (got[:, 7] != ref[:, 7]).mean()
    assert mismatch < 1e-3
    same = (got[:, 7] == ref[:, 7])[:, None] & np.isfinite(ref) & np.isfinite(got)
    np.testing.assert_allclose(got[same], ref[same], atol=5e-4)
    agree = np.broadcast_to((got[:, 7] == ref[:, 7])[:, None], got[:, :7].shape)
    nan_same = np.isnan(got[:, :7]) == np.isnan(ref[:, :7])
    assert nan_same[agree].mean() > 0.999
    assert np.isnan(ref[:, :7]).any() and (ref[:, 7] == 1).any()  # the comparison covers unknowns
