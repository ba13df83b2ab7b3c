"""Costmap inference (hdif.infer): geometry of the per-patch and dense paths, no stretch, no flip."""

import math

import numpy as np
import pytest
import torch

from hdif.grid import GridGeometry
from hdif.infer import CostmapPredictor, interpolation_matrix, speed_layer_name
from hdif.models import build_model


def red_half_map(geom: GridGeometry, axis: str, boundary: float):
    """A flat, fully known map whose red channel is 1 on the x < boundary (or y < boundary) side."""
    rr, cc = np.meshgrid(np.arange(geom.rows), np.arange(geom.cols), indexing="ij")
    x, y = geom.position(rr, cc)
    red = ((x if axis == "x" else y) < boundary).astype(np.float32)
    zeros = np.zeros(geom.shape, np.float32)
    return {
        "r": red,
        "g": zeros + 0.3,
        "b": zeros + 0.3,
        "height_min": zeros,
        "height_max": zeros,
        "height_mean": zeros,
        "height_std": zeros,
        "unknown": zeros.copy(),
    }


def red_model():
    """sigma_z + RGB + v baseline with cost = 0.2 + 0.6 * mean red: a known, linear response."""
    m = build_model({"type": "sigma-z-rgb-v"})
    m.weights.copy_(torch.tensor([0.0, 0.6, 0.0, 0.0, 0.0, 0.2]))
    return m


def crossing(profile: np.ndarray, positions: np.ndarray, level: float) -> float:
    """Position where a monotone profile crosses ``level`` (linear interpolation)."""
    order = np.argsort(positions)
    p, v = positions[order], profile[order]
    k = np.nonzero(np.diff(np.sign(v - level)))[0][0]
    return float(p[k] + (level - v[k]) * (p[k + 1] - p[k]) / (v[k + 1] - v[k]))


def test_interpolation_matrix_is_exact_at_samples_and_linear_between():
    idx = np.array([2.0, 7.0, 12.0])
    W = interpolation_matrix(15, idx)
    vals = np.array([1.0, 3.0, -1.0])
    out = W @ vals
    np.testing.assert_allclose(out[[2, 7, 12]], vals, atol=1e-6)
    np.testing.assert_allclose(out[4], 1.0 + 2 * 2.0 / 5, atol=1e-6)
    np.testing.assert_allclose(out[:2], 1.0)  # held constant outside the samples
    np.testing.assert_allclose(W.sum(axis=1), 1.0, atol=1e-6)


def test_query_lattice_is_centred_and_spaced_by_the_stride():
    p = CostmapPredictor(red_model(), method="patch", stride_m=0.2)
    g = GridGeometry(0.02, 600, 600)
    ri, ci = p.query_lattice(g)
    assert len(ri) == 60 and np.allclose(np.diff(ri), 10.0)  # 0.2 m = 10 cells: 3600 patches
    assert len(CostmapPredictor(red_model(), method="patch", stride_m=0.4).query_lattice(g)[0]) == 30  # reference: 900
    assert math.isclose(ri[0], 599 - ri[-1])  # symmetric: no drift toward an edge (no stretch)


@pytest.mark.parametrize("axis,yaw", [("x", 0.0), ("y", 0.0), ("x", 0.7), ("y", -2.2)])
def test_patch_path_cost_boundary_lies_on_the_terrain_boundary(axis, yaw):
    # 8 x 6 m map at 0.05 m, off-origin; boundary at a non-lattice position.
    g = GridGeometry(0.05, 160, 120, 10.0, -5.0)
    boundary = 10.37 if axis == "x" else -4.63
    layers = red_half_map(g, axis, boundary)
    p = CostmapPredictor(red_model(), speeds=(3.0, 5.0), method="patch", stride_m=0.2, autocast=False)
    out = p.predict(layers, g, (10.0, -5.0, yaw), 4.0).layers
    assert set(out) == {"cost", "cost_v3.0", "cost_v5.0", "unknown", "confidence"}
    cost = out["cost"]
    # Away from the map edge the far-side plateaus are the model's known values.
    rr, cc = np.meshgrid(np.arange(g.rows), np.arange(g.cols), indexing="ij")
    x, y = g.position(rr, cc)
    if axis == "x":
        line, pos = cost[:, g.cols // 2], x[:, g.cols // 2]
    else:
        line, pos = cost[g.rows // 2, :], y[g.rows // 2, :]
    assert np.isclose(line[np.argmin(pos)], 0.8, atol=0.02)  # red side
    assert np.isclose(line[np.argmax(pos)], 0.2, atol=0.02)
    assert abs(crossing(line, pos, 0.5) - boundary) <= 0.2


def red_dense_model():
    """A dense model whose image logit is linear in the window's mean (normalised) red, cost 0.8 on
    pure red and 0.2 on none (as :func:`red_model`), independent of the speed. Every conv is a box
    mean carried through the ReLUs as a (positive part, negative part) channel pair."""
    m = build_model({"type": "dense-fourier-vel"})
    with torch.no_grad():
        for p in m.parameters():
            p.zero_()
        for mod in m.trunk:
            if isinstance(mod, torch.nn.Conv2d):
                k = mod.weight.shape[-1]
                w = 1.0 / (k * k)
                if mod is m.trunk[0]:  # input: channel 0 is red
                    mod.weight[0, 0], mod.weight[1, 0] = w, -w
                else:
                    mod.weight[0, 0], mod.weight[0, 1], mod.weight[1, 0], mod.weight[1, 1] = w, -w, -w, w
            elif isinstance(mod, torch.nn.BatchNorm2d):
                mod.running_mean.zero_()
                mod.running_var.fill_(1.0 - mod.eps)
                mod.weight.fill_(1.0)
        m.img_fc.weight[0, 0], m.img_fc.weight[0, 1] = 1.0, -1.0
        lo, hi = (0.0 - 0.485) / 0.229, (1.0 - 0.485) / 0.229  # normalised red of r = 0 and r = 1
        gain = 2 * math.log(4.0) / (hi - lo)  # logit(0.8) - logit(0.2) across the boundary
        m.head.weight[0, 0] = gain
        m.head.bias[0] = -gain * 0.5 * (lo + hi)
    return m.eval()


def trunk_offcentre_m(m) -> float:
    """How far forward (and left) of the patch centre the dense model's window is centred, in m.

    Its valid convolutions read only the first ``covered`` of a patch's P pixels per axis (each
    trunk output sees ``rf`` pixels, outputs are ``stride`` apart), so the window a cost answers
    for is centred (P - covered) / 2 pixels toward row 0 / column 0 (front / left). The dense value
    at a cell equals the patch model on the patch centred there (test_models), so the costmap
    carries the same offset; it is the model's, not the inference's.
    """
    rf, jump = 1, 1
    for s in m.config["trunk_strides"]:
        rf += 2 * jump
        jump *= s
    covered = m.stride * (m.window - 1) + rf
    return 0.5 * (m.work_pixels - covered) * m.work_resolution_m


@pytest.mark.parametrize("axis,yaw", [("x", 0.0), ("y", 0.0), ("x", 0.7), ("y", -2.2), ("x", 2.9), ("y", 1.3)])
def test_dense_path_cost_boundary_lies_on_the_terrain_boundary(axis, yaw):
    # The dense path resamples the map into the heading frame at the model's working resolution
    # and samples the coarse window grid back: a shift, flip, transposition or stretch in either
    # step moves the crossing (map rows and columns both tested, headings in all 4 quadrants).
    g = GridGeometry(0.05, 160, 120, 10.0, -5.0)
    boundary = 10.37 if axis == "x" else -4.63
    layers = red_half_map(g, axis, boundary)
    # Where the boundary lies in the rasterised map: half-way between the last red cell centre
    # and the first other one (0.02 m before the true line here).
    rr, cc = np.meshgrid(np.arange(g.rows), np.arange(g.cols), indexing="ij")
    x, y = g.position(rr, cc)
    coord = x if axis == "x" else y
    in_map = 0.5 * (coord[layers["r"] > 0.5].max() + coord[layers["r"] < 0.5].min())
    m = red_dense_model()
    d = trunk_offcentre_m(m)
    assert 0.0 < d < 0.1  # 1.5 of 64 pixels for the shipped architecture
    # The cost at a cell answers for the window centred d forward and d left of it: the crossing
    # sits where that window is centred on the boundary.
    fwd_left = np.array([math.cos(yaw) - math.sin(yaw), math.sin(yaw) + math.cos(yaw)]) * d
    expected = in_map - fwd_left[0 if axis == "x" else 1]
    for bf16 in (False, True):
        p = CostmapPredictor(m, speeds=(3.0, 5.0), method="dense", autocast=bf16)
        out = p.predict(layers, g, (10.0, -5.0, yaw), 4.0).layers
        assert set(out) == {"cost", "cost_v3.0", "cost_v5.0", "unknown", "confidence"}
        if axis == "x":
            line, pos = out["cost"][20:-20, g.cols // 2], x[20:-20, g.cols // 2]
        else:
            line, pos = out["cost"][g.rows // 2, 20:-20], y[g.rows // 2, 20:-20]
        assert np.isclose(line[np.argmin(pos)], 0.8, atol=0.03)  # red side
        assert np.isclose(line[np.argmax(pos)], 0.2, atol=0.03)
        err = crossing(line, pos, 0.5) - expected
        assert abs(err) <= 0.01, f"bf16 {bf16}: cost boundary {err:+.3f} m from where it should be"
        np.testing.assert_allclose(out["cost_v3.0"], out["cost_v5.0"])  # this model ignores speed


def test_unknown_patches_get_the_unknown_cost_and_are_flagged():
    g = GridGeometry(0.05, 120, 120)
    layers = red_half_map(g, "x", 0.0)
    layers["unknown"][:, :70] = 1.0  # y > ~0.5 m unknown
    for n in ("r", "g", "b", "height_min", "height_max", "height_mean", "height_std"):
        layers[n][:, :70] = np.nan
    p = CostmapPredictor(red_model(), speeds=(3.0,), method="patch", stride_m=0.2, unknown_cost=0.5)
    out = p.predict(layers, g, (0.0, 0.0, 0.0), 3.0).layers
    assert np.all(out["unknown"][:, :30] == 1) and np.all(out["cost"][:, :30] == 0.5)
    assert np.all(out["unknown"][30:90, 90:] == 0)  # known side, away from the map edge


def test_speed_layers_follow_the_velocity_branch():
    torch.manual_seed(0)
    m = build_model({"type": "patch-fourier-vel", "embed": 16, "mlp_hidden": 16})
    g = GridGeometry(0.05, 41, 41)  # lattice at whole cells 0, 10, ..., 40: samples are exact
    layers = red_half_map(g, "x", 0.0)
    p = CostmapPredictor(m, speeds=(3.0, 7.0), method="patch", stride_m=0.5, autocast=False)
    out = p.predict(layers, g, (0.0, 0.0, 0.3), 7.0).layers
    # The current speed equals a configured one: same layer; shared image features are exact.
    np.testing.assert_allclose(out["cost"], out[speed_layer_name(7.0)], atol=1e-6)
    # And the shared-feature shortcut equals the model's own forward on the same patches.
    from hdif.features import normalize_patches
    from hdif.patches import extract_patches

    ri, ci = p.query_lattice(g)
    px, py = g.position(ri[1], ci[2])
    raw = extract_patches(layers, g, [[float(px), float(py), 0.3]])
    direct = m(normalize_patches(torch.from_numpy(raw)), torch.tensor([3.0])).item()
    assert ri[1] == 10 and ci[2] == 20
    assert abs(out["cost_v3.0"][10, 20] - direct) < 1e-5


def test_dense_path_agrees_with_patch_path_and_keeps_orientation():
    # Same dense model through both paths, heading 0.6 rad: the dense path rotates the map, the
    # patch path rotates each patch; on a textured map they must agree cell for cell.
    torch.manual_seed(1)
    m = build_model({"type": "dense-fourier-vel"})
    with torch.no_grad():
        m.head.weight.mul_(100.0)  # a random trunk's response is weak: amplify it
        m.head.bias.zero_()
    g = GridGeometry(0.04, 150, 150, 1.0, 2.0)
    layers = red_half_map(g, "x", 1.3)
    rr, cc = np.meshgrid(np.arange(g.rows), np.arange(g.cols), indexing="ij")
    x, y = g.position(rr, cc)
    layers["r"] = (0.5 + 0.5 * np.sin(2 * np.pi * x / 2.5) * np.cos(2 * np.pi * y / 3.0)).astype(np.float32)
    layers["height_std"] = (0.05 * (1 + np.sin(2 * np.pi * (x + y) / 2.0))).astype(np.float32)
    pose = (1.0, 2.0, 0.6)
    d = CostmapPredictor(m, speeds=(4.0,), method="dense", autocast=False).predict(layers, g, pose, 4.0).layers["cost"]
    p = (
        CostmapPredictor(m, speeds=(4.0,), method="patch", stride_m=0.2, autocast=False)
        .predict(layers, g, pose, 4.0)
        .layers["cost"]
    )
    inner = (slice(30, 120), slice(30, 120))  # away from the unknown border
    assert np.std(p[inner]) > 1e-3
    assert np.corrcoef(d[inner].ravel(), p[inner].ravel())[0, 1] > 0.95
    assert np.abs(d[inner] - p[inner]).mean() < 0.3 * np.std(p[inner])


def test_bad_arguments_are_rejected():
    with pytest.raises(ValueError, match="method"):
        CostmapPredictor(red_model(), method="fast")
    with pytest.raises(ValueError, match="dense model"):
        CostmapPredictor(red_model(), method="dense")
    with pytest.raises(ValueError, match="strictly increasing"):
        CostmapPredictor(red_model(), speeds=(5.0, 3.0), method="patch")
    p = CostmapPredictor(red_model(), method="patch")
    g = GridGeometry(0.05, 20, 20)
    with pytest.raises(ValueError, match="missing"):
        p.predict({"r": np.zeros((20, 20))}, g, (0, 0, 0), 1.0)
    with pytest.raises(ValueError, match="finite"):
        p.predict(red_half_map(g, "x", 0.0), g, (0, float("nan"), 0), 1.0)


def test_local_map_of_another_resolution_than_the_training_maps_is_refused(tmp_path):
    from hdif.learning.checkpoint import load_checkpoint, map_resolution, save_checkpoint

    g = GridGeometry(0.02, 40, 40)
    p = CostmapPredictor(red_model(), speeds=(3.0,), method="patch", map_resolution=0.05)
    with pytest.raises(
        ValueError, match=r"local map resolution 0\.02 m differs from the model's training map resolution 0\.05 m"
    ):
        p.predict(red_half_map(g, "x", 0.0), g, (0, 0, 0), 1.0)
    g5 = GridGeometry(0.05, 40, 40)
    assert p.predict(red_half_map(g5, "x", 0.0), g5, (0, 0, 0), 1.0).layers["cost"].shape == (40, 40)
    with pytest.raises(ValueError, match="map_resolution"):
        CostmapPredictor(red_model(), method="patch", map_resolution=0.0)
    # The checkpoint carries it; one written without it warns and is accepted (None: not checked).
    m = build_model({"type": "dense-fourier-vel", "embed": 8, "mlp_hidden": 8})
    save_checkpoint(tmp_path / "with", m, map_resolution=0.05)
    save_checkpoint(tmp_path / "without", m)
    _, meta, _ = load_checkpoint(tmp_path / "with")
    assert meta["map_resolution_m"] == 0.05 and map_resolution(meta) == 0.05
    _, meta, _ = load_checkpoint(tmp_path / "without")
    with pytest.warns(UserWarning, match="no map_resolution_m"):
        assert map_resolution(meta, tmp_path / "without") is None
    CostmapPredictor(m, method="dense", map_resolution=None).predict(red_half_map(g, "x", 0.0), g, (0, 0, 0), 1.0)


def test_shipped_model_records_its_training_map_resolution():
    from pathlib import Path

    from hdif.learning.checkpoint import map_resolution, read_checkpoint

    _, meta = read_checkpoint(Path(__file__).resolve().parents[2] / "models" / "dense_sim_atv")
    assert map_resolution(meta) == 0.05  # data/learning/dataset was built at 0.05 m (docs/dataset.md)
