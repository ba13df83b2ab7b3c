"""Uncertainty heads of the dense model (``heads`` K > 1): shapes, the one-head default unchanged,
the folded dense path per head, bootstrap training, the uncertainty layer and the calibration."""

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.stats import spearmanr

from hdif import features as feat
from hdif import models
from hdif.grid import GridGeometry
from hdif.infer import CostmapPredictor
from hdif.learning import calibration as cal
from hdif.learning import checkpoint as ckpt
from hdif.learning.shards import ShardWriter, TensorPatchDataset
from hdif.learning.train import bootstrap_loss, train

# A small dense model: the architecture of the shipped one, narrower, on 16-pixel patches.
TINY = {
    "type": "dense-fourier-vel",
    "patch_pixels": 16,
    "patch_size_m": 0.5,
    "trunk_channels": [4, 8],
    "trunk_strides": [1, 2],
    "trunk_features": 8,
    "embed": 8,
    "mlp_hidden": 8,
    "mlp_layers": 2,
}


def raw(n, hw=16, seed=0):
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n, 8, hw, hw, generator=g)
    p[:, 3:7] = torch.randn(n, 4, hw, hw, generator=g) * 0.2
    p[:, 7] = 0.0
    return p


def test_one_head_is_the_default_model_unchanged():
    default = models.build_model({"type": "dense-fourier-vel"})
    one = models.build_model({"type": "dense-fourier-vel", "heads": 1})
    assert "heads" not in default.config and one.config == default.config  # checkpoints stay as they were
    assert default.heads == 1 and tuple(default.head.weight.shape) == (1, default.config["embed"] + 512)
    assert {k: v.shape for k, v in default.state_dict().items()} == {k: v.shape for k, v in one.state_dict().items()}
    # The forward is the paper's head: sigmoid(Linear(concat(image embedding, speed embedding))).
    torch.manual_seed(0)
    m = models.build_model(TINY).eval()
    x, v = feat.normalize_patches(raw(4)), torch.tensor([0.0, 1.0, 3.0, 7.5])
    with torch.no_grad():
        f = m.trunk(m._select(x)).mean(dim=(2, 3))
        f = torch.cat([m.img_fc(f), m.velocity(v)], dim=1)
        expected = torch.sigmoid(m.head(f).float()).squeeze(1)
        assert torch.equal(m(x, v), expected)
        assert torch.equal(m(x, v, per_head=True)[:, 0], expected)


def test_the_shipped_checkpoint_loads_and_predicts_without_an_uncertainty_layer():
    from pathlib import Path

    path = Path(__file__).resolve().parents[2] / "models" / "dense_sim_atv"
    model, meta, _ = ckpt.load_checkpoint(path, allow_version_mismatch=True)
    assert model.heads == 1 and "heads" not in meta["model"]
    g = GridGeometry(0.02, 150, 150, 0.0, 0.0)
    layers = {k: np.zeros(g.shape, np.float32) for k in ("r", "g", "b", "height_min", "height_max", "height_mean")}
    layers.update(height_std=np.zeros(g.shape, np.float32), unknown=np.zeros(g.shape, np.float32))
    out = CostmapPredictor(model, speeds=(3.0,), method="dense", autocast=False).predict(layers, g, (0, 0, 0.3), 2.0)
    assert set(out.layers) == {"cost", "cost_v3.0", "unknown", "confidence"}


def test_heads_shapes_and_bad_settings():
    m = models.build_model({**TINY, "heads": 5}).eval()
    x, v = feat.normalize_patches(raw(3)), torch.tensor([1.0, 2.0, 3.0])
    per = m(x, v, per_head=True)
    assert per.shape == (3, 5) and torch.allclose(m(x, v), per.mean(dim=1))
    assert m.speed_logit([1.0, 2.0]).shape == (2, 5)
    assert m.config["heads"] == 5
    for bad in (0, -1, 2.5, True):
        with pytest.raises(models.ModelConfigError, match="heads"):
            models.build_model({**TINY, "heads": bad})
    with pytest.raises(models.ModelConfigError, match="heads"):
        models.build_model({"type": "patch-fourier-vel", "heads": 3})  # the option is the dense model's


def test_each_heads_dense_cell_is_that_heads_patch_model():
    torch.manual_seed(1)
    m = models.build_model({**TINY, "heads": 3}).eval()
    res = m.config["patch_size_m"] / m.config["patch_pixels"]
    r = raw(1, hw=64, seed=4)[0]
    with torch.no_grad():
        xw, _ = m._to_work(r, res)
        grid = m.dense_image_logit(xw)[0]  # (K, gh, gw)
        xn = feat.normalize_patches(r)
        half = m.config["patch_pixels"] // 2
        for i, j in [(8, 8), (12, 20), (20, 14)]:
            ci, cj = m.stride * i, m.stride * j
            patch = xn[:, ci - half : ci + half, cj - half : cj + half].unsqueeze(0)
            for speed in (0.5, 4.0):
                per = m(patch, torch.tensor([speed]), per_head=True)[0]
                dense = torch.sigmoid(grid[:, i, j] + m.speed_logit([speed])[0])
                assert torch.allclose(per, dense, atol=1e-5)
        out = m.costmap(r, res, [1.0, 3.0])
        for s in (1.0, 3.0):
            assert out.costs[s].shape == out.uncertainty[s].shape == (64, 64)
            assert float(out.uncertainty[s].min()) >= 0 and float(out.uncertainty[s].max()) <= 0.5


def test_the_predictor_adds_the_uncertainty_layer_and_the_mean_cost():
    torch.manual_seed(2)
    m = models.build_model({**TINY, "heads": 4}).eval()
    g = GridGeometry(0.02, 80, 80, 0.0, 0.0)
    rng = np.random.default_rng(0)
    layers = {k: rng.random(g.shape).astype(np.float32) for k in ("r", "g", "b")}
    for k in ("height_min", "height_max", "height_mean", "height_std"):
        layers[k] = (0.05 * rng.random(g.shape)).astype(np.float32)
    unknown = np.zeros(g.shape, np.float32)
    unknown[:, 50:] = 1.0
    layers["unknown"] = unknown
    out = CostmapPredictor(m, speeds=(2.0,), method="dense", autocast=False).predict(layers, g, (0, 0, 0), 2.0).layers
    u = out["uncertainty"]
    assert u.shape == g.shape and u.dtype == np.float32
    flagged = out["unknown"] > 0.5
    assert flagged.any() and (~flagged).any()
    assert np.all(u[flagged] == models.UNKNOWN_UNCERTAINTY)
    assert np.all((u[~flagged] >= 0) & (u[~flagged] < 0.5)) and u[~flagged].max() > 0
    np.testing.assert_array_equal(out["cost"], out["cost_v2.0"])  # the current speed is a configured one
    with pytest.raises(ValueError, match="dense path"):
        CostmapPredictor(m, method="patch")


def test_bootstrap_weights_make_identical_heads_diverge():
    costs = torch.full((64, 3), 0.4, requires_grad=True)
    target = torch.rand(64, generator=torch.Generator().manual_seed(0))
    loss, mean = bootstrap_loss(costs, target, torch.Generator().manual_seed(5))
    loss.backward()
    g = costs.grad
    # Every head saw its own resample of the batch, so the same predictions get different gradients.
    assert not torch.allclose(g[:, 0], g[:, 1]) and not torch.allclose(g[:, 1], g[:, 2])
    assert torch.allclose(mean, costs.mean(dim=1))
    # The weights are Poisson(1) counts drawn from the generator: seeded, so a resumed run repeats them.
    again, _ = bootstrap_loss(costs.detach(), target, torch.Generator().manual_seed(5))
    assert float(again) == float(loss.detach())


def _tiny_set(n, seed):
    p = raw(n, seed=seed)
    # A cost that the patch shows (mean red) and speed raises, plus label noise.
    speed = torch.rand(n, generator=torch.Generator().manual_seed(seed)) * 5
    cost = (0.6 * p[:, 0].mean(dim=(1, 2)) + 0.05 * speed + 0.05 * torch.randn(n)).clamp(0, 1)
    return p, speed, cost


def test_training_heads_on_a_tiny_set_records_them_and_the_heads_differ(tmp_path):
    torch.manual_seed(0)
    tr, va = TensorPatchDataset(*_tiny_set(96, 0)), TensorPatchDataset(*_tiny_set(32, 1))
    cfg = {
        "model": {**TINY, "heads": 3},
        "out": str(tmp_path / "run"),
        "epochs": 2,
        "batch_size": 16,
        "eval_batch_size": 32,
        "progress": False,
        "plot": False,
        "device": "cpu",
        "amp": "off",
        "num_threads": 1,
    }
    result = train(cfg, tr, va)
    assert all(np.isfinite(r["train_mse"]) and np.isfinite(r["val_mse"]) for r in result["history"])
    meta = json.loads((tmp_path / "run" / "model.json").read_text())
    assert meta["model"]["heads"] == 3
    model, _, _ = ckpt.load_checkpoint(tmp_path / "run" / "model")
    mean, spread, target = cal.head_predictions(model, va)
    assert mean.shape == spread.shape == target.shape == (32,)
    assert spread.min() > 0  # the heads disagree everywhere
    # The same run resumed from its first epoch's checkpoint gives the same model (bootstrap draws seeded).
    (tmp_path / "run" / "model.json").unlink()
    for f in (tmp_path / "run" / "checkpoints").glob("epoch-0002.*"):
        f.unlink()
    again = train(cfg, tr, va)
    for a, b in zip(result["model"].state_dict().values(), again["model"].state_dict().values()):
        assert torch.equal(a, b)


def test_calibration_on_synthetic_predictions():
    rng = np.random.default_rng(0)
    target = rng.random(2000)
    spread = rng.random(2000) * 0.2
    informative = target + rng.standard_normal(2000) * spread  # errors scale with the spread
    blind = target + rng.standard_normal(2000) * 0.1  # errors unrelated to it
    good, bad = cal.calibration(informative, spread, target), cal.calibration(blind, spread, target)
    assert good["spearman"] > 0.5 and abs(bad["spearman"]) < 0.1
    assert good["n"] == 2000 and len(good["bins"]) == 5
    maes = [b["mae"] for b in good["bins"]]
    assert maes == sorted(maes)  # more spread, more error, bin by bin
    assert np.isnan(cal.spearman([1, 2], [3, 4])) and np.isnan(cal.spearman([1, 1, 1], [1, 2, 3]))


@settings(deadline=None, max_examples=60)
@given(st.lists(st.tuples(st.integers(0, 6), st.integers(0, 6)), min_size=3, max_size=40))
def test_spearman_agrees_with_scipy_ties_included(pairs):
    a, b = np.array(pairs, float).T
    ours = cal.spearman(a, b)
    if np.ptp(a) == 0 or np.ptp(b) == 0:
        assert np.isnan(ours)
    else:
        assert ours == pytest.approx(spearmanr(a, b).statistic, abs=1e-12)


def test_calibration_command_prints_the_spearman_and_refuses_one_head(tmp_path, capsys):
    torch.manual_seed(0)
    p, s, c = _tiny_set(40, 3)
    with ShardWriter(tmp_path / "data", shard_size=64) as w:
        w.add("train", p, c, s)
        w.add("val", p[:20], c[:20], s[:20])
    for k in (3, 1):
        m = models.build_model({**TINY, "heads": k})
        ckpt.save_checkpoint(tmp_path / f"m{k}", m)
    assert cal.main([str(tmp_path / "m3"), "--data", str(tmp_path / "data"), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["n"] == 20 and -1 <= out["spearman"] <= 1
    assert cal.main([str(tmp_path / "m1"), "--data", str(tmp_path / "data")]) == 2
