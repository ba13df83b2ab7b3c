"""Models and input features: shapes, ranges, determinism, the dense variant's exactness, baselines."""

import math

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif import features as feat
from hdif import models


def raw_patches(n=3, hw=32, seed=0, unknown_frac=0.2):
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n, 8, hw, hw, generator=g)
    p[:, 3:7] = torch.randn(n, 4, hw, hw, generator=g) * 0.5
    unknown = torch.rand(n, hw, hw, generator=g) < unknown_frac
    p[:, 7] = unknown.float()
    p[:, 3:7] = torch.where(unknown.unsqueeze(1), torch.full_like(p[:, 3:7], float("nan")), p[:, 3:7])
    return p


def randomise_batchnorm(model, seed=0):
    g = torch.Generator().manual_seed(seed)
    for m in model.modules():
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.copy_(torch.rand(m.num_features, generator=g) * 0.2 - 0.1)
            m.running_var.copy_(torch.rand(m.num_features, generator=g) + 0.5)
    return model


# ---- features -----------------------------------------------------------------------------------


def test_normalisation_matches_reference_rules():
    raw = torch.zeros(1, 8, 2, 2)
    raw[0, 0:3] = 0.5
    raw[0, 3] = torch.tensor([[-3.0, -2.0], [0.0, float("nan")]])
    raw[0, 4:7] = 1.0
    raw[0, 7] = torch.tensor([[0.0, 0.0], [0.0, 1.0]])
    x = feat.normalize_patches(raw)
    for c in range(3):
        assert torch.allclose(x[0, c], torch.full((2, 2), (0.5 - feat.IMAGENET_MEAN[c]) / feat.IMAGENET_STD[c]))
    assert x[0, 3].tolist() == [[0.0, 0.0], [0.5, 0.0]]  # clamp to -2 -> 0; 0 m -> 0.5; NaN -> 0
    assert torch.allclose(x[0, 4], torch.full((2, 2), 0.75))
    assert torch.equal(x[0, 7], raw[0, 7])
    assert torch.isfinite(x).all()


@settings(deadline=None, max_examples=60)  # no assertion on time: the machine is shared
@given(seed=st.integers(0, 2**31 - 1), h=st.integers(1, 40), w=st.integers(1, 40), one_weight=st.booleans())
def test_in_place_value_normalisation_is_normalize_patches_bit_for_bit(seed, h, w, one_weight):
    # The dense path normalises its working map in place (hdif.infer); it must be exactly what
    # normalize_patches gives with NaN at the invalid cells, including values beyond the clamp, inf
    # and NaN at valid cells, and a validity mask of one channel or of all seven.
    g = torch.Generator().manual_seed(seed)
    vals = (torch.rand(7, h, w, generator=g) * 8 - 3).float()
    odd = torch.rand(7, h, w, generator=g)
    vals[odd < 0.02] = float("inf")
    vals[(odd >= 0.02) & (odd < 0.04)] = float("nan")
    valid = torch.rand(1 if one_weight else 7, h, w, generator=g) < 0.7
    unknown = (torch.rand(1, h, w, generator=g) < 0.3).float()
    ref = feat.normalize_patches(torch.cat([torch.where(valid, vals, float("nan")), unknown]))
    got = feat.normalize_values_(vals.clone(), valid)
    assert torch.equal(got, ref[:7])


@settings(deadline=None, max_examples=60)
@given(
    seed=st.integers(0, 2**31 - 1),
    h=st.integers(1, 90),
    w=st.integers(1, 90),
    k=st.sampled_from([1, 2, 4, 8, 16, 32, 64, 3, 12]),
    stride=st.integers(1, 5),
    p=st.floats(0, 1),
)
def test_mask_window_fraction_is_the_two_pass_box_mean_bit_for_bit(seed, h, w, k, stride, p):
    u = (torch.rand(1, 1, h, w, generator=torch.Generator().manual_seed(seed)) < p).float()
    if k > min(h, w):
        with pytest.raises(RuntimeError):
            models._box_mean(u, k, stride)
        return
    assert torch.equal(models._mask_box_mean(u, k, stride), models._box_mean(u, k, stride))


def test_normalisation_rejects_wrong_channels():
    with pytest.raises(ValueError, match="expected shape"):
        feat.normalize_patches(torch.zeros(2, 3, 8, 8))


def test_speed_input_norm_and_clamp():
    v = feat.speed_input(torch.tensor([0.0, 10.0, -5.0, 40.0]))
    assert v.tolist() == [0.0, 0.5, 0.25, 1.0]
    vel = feat.speed_input(torch.tensor([[3.0, 4.0, 0.0]]))
    assert vel.tolist() == [0.25]
    with pytest.raises(ValueError, match="NaN"):
        feat.speed_input(torch.tensor([float("nan")]))


def test_fourier_matrix_deterministic_by_seed():
    a, b, c = feat.fourier_matrix(16, 10.0, 3), feat.fourier_matrix(16, 10.0, 3), feat.fourier_matrix(16, 10.0, 4)
    assert a.shape == (16, 1)
    assert torch.equal(a, b) and not torch.equal(a, c)
    # Not tied to the global RNG: drawing from it in between changes nothing.
    torch.rand(10)
    assert torch.equal(feat.fourier_matrix(16, 10.0, 3), a)
    big = feat.fourier_matrix(20000, 10.0, 0)
    assert abs(float(big.std()) - 10.0) < 0.3
    g = feat.fourier_features(torch.tensor([0.0, 0.3]), a)
    assert g.shape == (2, 32)
    assert torch.allclose(g[0], torch.cat([torch.ones(16), torch.zeros(16)]))
    assert torch.allclose(g[1, :16] ** 2 + g[1, 16:] ** 2, torch.ones(16), atol=1e-6)


def test_model_config_stores_B_and_rebuilds_identically():
    m = models.build_model({"type": "patch-fourier-vel", "fourier_seed": 7})
    B = torch.tensor(m.config["fourier_B"])
    assert torch.allclose(B, feat.fourier_matrix(16, 10.0, 7)[:, 0])
    assert torch.equal(m.velocity.fourier_B[:, 0], B)
    again = models.build_model(m.config)
    assert again.config == m.config


@pytest.mark.parametrize(
    "name,fn,factor",
    [
        ("brightness", "adjust_brightness", 1.1),
        ("contrast", "adjust_contrast", 0.9),
        ("saturation", "adjust_saturation", 1.1),
        ("hue", "adjust_hue", 0.05),
    ],
)
def test_color_jitter_matches_torchvision_per_factor(name, fn, factor):
    import torchvision.transforms.v2.functional as TF

    rgb = torch.rand(2, 3, 16, 16, generator=torch.Generator().manual_seed(1))
    neutral = {
        "brightness": torch.ones(2),
        "contrast": torch.ones(2),
        "saturation": torch.ones(2),
        "hue": torch.zeros(2),
    }
    neutral[name] = torch.full((2,), factor)
    ours = feat.color_jitter(rgb, neutral["brightness"], neutral["contrast"], neutral["saturation"], neutral["hue"])
    ref = torch.stack([getattr(TF, fn)(rgb[i], factor) for i in range(2)])
    assert torch.allclose(ours, ref, atol=2e-5)


def test_augment_identity_when_disabled_and_seeded():
    x = feat.normalize_patches(raw_patches(4))
    off = feat.AugmentConfig(jitter_p=0, vflip_p=0, degrees=0, translate=0, scale_min=1, scale_max=1)
    y = feat.augment_batch(x, torch.Generator().manual_seed(0), off)
    assert torch.allclose(y, x, atol=1e-5)
    a = feat.augment_batch(x, torch.Generator().manual_seed(5))
    b = feat.augment_batch(x, torch.Generator().manual_seed(5))
    c = feat.augment_batch(x, torch.Generator().manual_seed(6))
    assert torch.equal(a, b) and not torch.equal(a, c)
    assert a.shape == x.shape and torch.isfinite(a).all()


def test_augment_flip_and_out_of_patch_is_unknown():
    x = feat.normalize_patches(raw_patches(2, unknown_frac=0.0))
    flip = feat.AugmentConfig(jitter_p=0, vflip_p=1, degrees=0, translate=0, scale_min=1, scale_max=1)
    y = feat.augment_batch(x, torch.Generator().manual_seed(0), flip)
    assert torch.allclose(y, x.flip(-2), atol=1e-5)
    shrink = feat.AugmentConfig(jitter_p=0, vflip_p=0, degrees=0, translate=0, scale_min=0.5, scale_max=0.5)
    y = feat.augment_batch(x, torch.Generator().manual_seed(0), shrink)
    assert torch.all(y[:, 7, 0, :] == 1.0) and torch.all(y[:, 7, :, 0] == 1.0)  # brought-in border: unknown
    assert torch.all(y[:, :7, 0, :] == 0.0)
    assert torch.all(y[:, 7, 12:20, 12:20] < 1e-6)  # centre still observed


def test_augment_jitter_only_touches_rgb_of_observed_cells():
    x = feat.normalize_patches(raw_patches(3, unknown_frac=0.3))
    jit = feat.AugmentConfig(jitter_p=1, vflip_p=0, degrees=0, translate=0, scale_min=1, scale_max=1)
    y = feat.augment_batch(x, torch.Generator().manual_seed(0), jit)
    assert torch.allclose(y[:, 3:], x[:, 3:], atol=1e-5)
    assert not torch.allclose(y[:, :3], x[:, :3])
    unknown = x[:, 7:8].expand(-1, 3, -1, -1) > 0.5
    assert torch.all(y[:, :3][unknown] == 0)


# ---- every model --------------------------------------------------------------------------------


@pytest.mark.parametrize("model_type", models.MODEL_TYPES)
def test_shapes_and_sigmoid_range(model_type):
    torch.manual_seed(0)
    m = models.build_model({"type": model_type})
    x = feat.normalize_patches(raw_patches(5, hw=64 if model_type in models.DENSE_TYPES else 32))
    speed = torch.tensor([0.0, 2.0, 5.0, 12.0, 30.0])
    if model_type in models.FITTED_TYPES:
        m.fit(x, speed, torch.rand(5))
    m.eval()
    with torch.no_grad():
        y = m(x, speed)
    assert y.shape == (5,)
    assert torch.isfinite(y).all() and (y >= 0).all() and (y <= 1).all()
    with pytest.raises(ValueError):
        m(x, speed[:3])


def test_paper_default_sizes():
    m = models.build_model({"type": "patch-fourier-vel"})
    assert m.trunk.conv1.in_channels == 8 and m.trunk.conv1.kernel_size == (7, 7) and m.trunk.conv1.stride == (2, 2)
    assert (m.trunk.fc.in_features, m.trunk.fc.out_features) == (512, 512)
    lin = [l for l in m.velocity.mlp if isinstance(l, torch.nn.Linear)]
    assert [(l.in_features, l.out_features) for l in lin] == [(32, 512), (512, 512), (512, 512)]
    assert (m.head.in_features, m.head.out_features) == (1024, 1)
    pv = models.build_model({"type": "patch-vel"})
    assert pv.velocity.mlp[0].in_features == 1
    assert models.build_model({"type": "patch"}).head.in_features == 512
    rgb = models.build_model({"type": "rgb-fourier-vel"})
    assert rgb.trunk.conv1.in_channels == 3 and rgb.config["channels"] == [0, 1, 2]


def test_rgb_model_ignores_height_channels():
    m = models.build_model({"type": "rgb-fourier-vel"}).eval()
    x = feat.normalize_patches(raw_patches(2))
    x2 = x.clone()
    x2[:, 3:] = torch.rand_like(x2[:, 3:])
    s = torch.tensor([1.0, 2.0])
    with torch.no_grad():
        assert torch.equal(m(x, s), m(x2, s))


def test_speed_changes_velocity_models_only():
    x = feat.normalize_patches(raw_patches(1))
    x = x.expand(2, -1, -1, -1)
    s = torch.tensor([1.0, 9.0])
    with torch.no_grad():
        p = models.build_model({"type": "patch"}).eval()(x, s)
        assert p[0] == p[1]
        f = models.build_model({"type": "patch-fourier-vel"}).eval()(x, s)
        assert f[0] != f[1]


@pytest.mark.parametrize(
    "bad,match",
    [
        ({"type": "resnet50"}, "unknown type"),
        ({"type": "patch", "emb": 3}, "unknown keys"),
        ({"type": "patch", "channels": [0, 9]}, "channels"),
        ({"type": "patch-fourier-vel", "fourier_m": 0}, "fourier_m"),
        ({"type": "patch-fourier-vel", "fourier_sigma": -1.0}, "fourier_sigma"),
        ({"type": "sigma-z-v", "sigma_z": "max"}, "sigma_z"),
    ],
)
def test_bad_configs_are_refused(bad, match):
    with pytest.raises(models.ModelConfigError, match=match):
        models.build_model(bad)


# ---- dense variant ------------------------------------------------------------------------------


def test_dense_costmap_cell_equals_patch_model_exactly():
    torch.manual_seed(0)
    m = randomise_batchnorm(models.build_model({"type": "dense-fourier-vel"})).eval()
    res = m.config["patch_size_m"] / m.config["patch_pixels"]  # the patches' own resolution
    g = torch.Generator().manual_seed(2)
    raw = torch.rand(8, 160, 160, generator=g)
    raw[3:7] = torch.randn(4, 160, 160, generator=g) * 0.3
    raw[7] = (torch.rand(160, 160, generator=g) < 0.1).float()
    with torch.no_grad():
        xw, _ = m._to_work(raw, res)
        grid = m.dense_image_logit(xw)[0, 0]
        xn = feat.normalize_patches(raw)
        ds = m.config["downsample"] * m.stride  # raw pixels per grid cell
        half = m.config["patch_pixels"] // 2
        for i, j in [(8, 8), (10, 18), (20, 14), (31, 25)]:  # cells whose whole patch lies inside the map
            ci, cj = ds * i, ds * j  # cell centre in raw pixels (edge coordinates)
            patch = xn[:, ci - half : ci + half, cj - half : cj + half].unsqueeze(0)
            for speed in (0.0, 4.5):
                p = m(patch, torch.tensor([speed]))
                dense = torch.sigmoid(grid[i, j] + m.speed_logit([speed])[0])
                assert abs(float(p) - float(dense)) < 1e-5


def test_dense_costmap_layers_geometry_and_unknown():
    m = models.build_model({"type": "dense-fourier-vel"}).eval()
    raw = torch.rand(8, 300, 300)
    raw[3:7] = 0.05
    raw[7] = 0.0
    raw[7, :, 150:] = 1.0  # columns from 150 (3 m at 0.02 m) on are unknown
    speeds = [1.0, 3.0, 5.0, 10.0]
    out = m.costmap(raw, 0.02, speeds)
    assert sorted(out.costs) == speeds
    for c in out.costs.values():
        assert c.shape == (300, 300) and (c >= 0).all() and (c <= 1).all()
    u = out.unknown_fraction
    # The boundary is where half the 2 m window is unknown: at column 150, no stretch, not transposed.
    assert float(u[150, 140]) < 0.5 < float(u[150, 160])
    # Rows more than 1 m from the map edge do not see the column boundary (the edge itself is unknown).
    assert torch.allclose(u[60:240, 140], u[150, 140].expand(180), atol=0.02)
    assert float(u[0, 140]) > float(u[150, 140]) + 0.2
    assert torch.all(out.costs[3.0][:, 200:] == 0.5)
    # Each speed adds a constant to the logit: the image part is shared.
    d = torch.logit(out.costs[10.0][60:240, 60:100]) - torch.logit(out.costs[1.0][60:240, 60:100])
    assert float(d.max() - d.min()) < 1e-3


def test_dense_costmap_bf16_close_to_fp32():
    m = models.build_model({"type": "dense-fourier-vel"}).eval()
    raw = torch.rand(8, 200, 200)
    raw[7] = 0
    a = m.costmap(raw, 0.02, [3.0]).costs[3.0]
    b = m.costmap(raw, 0.02, [3.0], autocast_dtype=torch.bfloat16).costs[3.0]
    assert float((a - b).abs().max()) < 0.02


def test_dense_costmap_bad_input():
    m = models.build_model({"type": "dense-fourier-vel"}).eval()
    with pytest.raises(ValueError, match="raw"):
        m.costmap(torch.zeros(3, 10, 10), 0.02, [1.0])
    with pytest.raises(ValueError, match="resolution"):
        m.costmap(torch.zeros(8, 10, 10), 0.0, [1.0])


# ---- baselines ----------------------------------------------------------------------------------


def test_linear_baselines_recover_weights():
    n, hw = 200, 16
    g = torch.Generator().manual_seed(0)
    sigma_true = torch.rand(n, generator=g) * 0.4
    raw = torch.zeros(n, 8, hw, hw)
    raw[:, 0:3] = torch.rand(n, 3, 1, 1, generator=g)
    raw[:, 5] = torch.randn(n, hw, hw, generator=g) * sigma_true.view(-1, 1, 1)
    raw[:, 6] = sigma_true.view(-1, 1, 1)
    raw[:, 7, :2] = 1.0  # two unknown rows...
    raw[:, 5, :2] = 50.0  # ...whose heights (clamped to 2 m anyway) must not count
    speed = torch.rand(n, generator=g) * 20
    x = feat.normalize_patches(raw)
    m = models.build_model({"type": "sigma-z-v", "sigma_z": "mean_cell_std"})
    stats = m.statistics(x, speed)
    assert torch.allclose(stats[:, 0], sigma_true, atol=1e-6)
    cost = 0.8 * sigma_true + 0.3 * speed / 20 + 0.05
    m.fit(x, speed, cost)
    assert np.allclose(m.weights.tolist(), [0.8, 0.3, 0.05], atol=1e-4)
    assert float(((m(x, speed) - cost) ** 2).mean()) < 1e-8
    m2 = models.build_model({"type": "sigma-z-rgb-v"})
    rgb_mean = raw[:, 0:3, 0, 0]
    s2 = m2.statistics(x, speed)
    sample_std = s2[:, 0]
    assert torch.allclose(sample_std, sigma_true, atol=0.06)  # patch std of cell heights ~ sigma
    assert torch.allclose(s2[:, 1:4], rgb_mean, atol=1e-5)
    cost2 = (0.5 * sample_std + 0.2 * rgb_mean[:, 1] + 0.1 * speed / 20).clamp(0, 1)
    m2.fit(x, speed, cost2)
    assert float(((m2(x, speed) - cost2) ** 2).mean()) < 1e-8


def test_unfitted_baseline_refuses():
    m = models.build_model({"type": "sigma-z-v"})
    with pytest.raises(RuntimeError, match="not fitted"):
        m(feat.normalize_patches(raw_patches(1)), torch.tensor([1.0]))


def test_random_reference_mse_and_seed():
    m = models.build_model({"type": "random", "seed": 3})
    x = torch.zeros(20000, 8, 1, 1)
    a = m.fit()(x, torch.zeros(20000))
    b = m.fit()(x, torch.zeros(20000))
    assert torch.equal(a, b)
    target = torch.rand(20000, generator=torch.Generator().manual_seed(9))
    assert abs(float(((a - target) ** 2).mean()) - 1 / 6) < 0.01  # E(U - U')^2 = 1/6


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.0, 60.0), min_size=1, max_size=8))
def test_speed_input_in_unit_interval(speeds):
    v = feat.speed_input(torch.tensor(speeds))
    assert ((v >= 0) & (v <= 1)).all()
    assert all(math.isclose(float(a), min(s / 20.0, 1.0), abs_tol=1e-6) for a, s in zip(v, speeds))
