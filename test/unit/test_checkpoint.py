"""Checkpoints: safetensors + JSON round trip, refusal of mismatches and corruption, no pickle."""

import inspect
import json

import pytest
import torch

import hdif
from hdif import features as feat
from hdif import models
from hdif.learning import checkpoint as ckpt


def batch(n=4, hw=64, seed=0):
    g = torch.Generator().manual_seed(seed)
    raw = torch.rand(n, 8, hw, hw, generator=g)
    raw[:, 7] = 0
    return feat.normalize_patches(raw), torch.linspace(0.5, 9.0, n)


@pytest.mark.parametrize("model_type", ["dense-fourier-vel", "patch-fourier-vel", "sigma-z-rgb-v", "random"])
def test_round_trip_same_outputs(tmp_path, model_type):
    torch.manual_seed(1)
    m = models.build_model({"type": model_type, **({"fourier_seed": 5} if "fourier" in model_type else {})})
    x, s = batch(hw=32 if model_type == "patch-fourier-vel" else 64)
    if model_type in models.FITTED_TYPES:
        m.fit(x, s, torch.rand(4))
    m.eval()
    stats = {"min": 1.42586, "max": 15.10279}
    st_path, js_path = ckpt.save_checkpoint(tmp_path / "model", m, cost_statistics=stats, training={"epochs": 3})
    assert st_path.name == "model.safetensors" and js_path.name == "model.json"
    meta = json.loads(js_path.read_text())
    assert meta["model"]["type"] == model_type and meta["hdif_version"] == hdif.__version__
    assert meta["cost_statistics"] == stats and meta["normalization"] == feat.NORMALIZATION
    loaded, meta2, state = ckpt.load_checkpoint(tmp_path / "model.json", expect={"type": model_type})
    loaded.eval()
    assert state is None
    with torch.no_grad():
        if model_type == "random":
            m.fit()
            loaded.fit()
        assert torch.equal(m(x, s), loaded(x, s))
    if "fourier" in model_type:
        assert meta2["model"]["fourier_B"] == m.config["fourier_B"]


def test_optimizer_and_scheduler_state_round_trip(tmp_path):
    torch.manual_seed(0)
    m = models.build_model({"type": "dense-fourier-vel", "embed": 16, "mlp_hidden": 16})
    x, s = batch()
    opt = torch.optim.Adam(m.parameters(), lr=1e-3, weight_decay=1e-7)
    sched = torch.optim.lr_scheduler.ExponentialLR(opt, 0.9)
    for _ in range(2):
        opt.zero_grad()
        m(x, s).sum().backward()
        opt.step()
        sched.step()
    ckpt.save_checkpoint(tmp_path / "ck", m, state={"optimizer": opt.state_dict(), "scheduler": sched.state_dict()})
    m2, _, state = ckpt.load_checkpoint(tmp_path / "ck")
    opt2 = torch.optim.Adam(m2.parameters(), lr=1e-3, weight_decay=1e-7)
    sched2 = torch.optim.lr_scheduler.ExponentialLR(opt2, 0.9)
    opt2.load_state_dict(state["optimizer"])
    sched2.load_state_dict(state["scheduler"])
    assert sched2.get_last_lr() == sched.get_last_lr()
    for model, o in ((m, opt), (m2, opt2)):
        o.zero_grad()
        model(x, s).sum().backward()
        o.step()
    for a, b in zip(m.parameters(), m2.parameters()):
        assert torch.equal(a, b)


def test_flatten_state_handles_nesting():
    tensors = {}
    obj = {"a": {0: torch.ones(2), 3: (1, 2.5, None)}, "b": [torch.zeros(1), "x"]}
    flat = ckpt.flatten_state(obj, "s", tensors)
    json.dumps(flat)
    back = ckpt.unflatten_state(json.loads(json.dumps(flat)), tensors)
    assert torch.equal(back["a"][0], obj["a"][0]) and back["a"][3] == (1, 2.5, None) and back["b"][1] == "x"
    with pytest.raises(ckpt.CheckpointError, match="unsupported"):
        ckpt.flatten_state({"f": object()}, "s", {})


def saved(tmp_path, **cfg):
    m = models.build_model({"type": "dense-fourier-vel", "embed": 16, "mlp_hidden": 16, **cfg})
    ckpt.save_checkpoint(tmp_path / "m", m)
    return tmp_path / "m"


@pytest.mark.parametrize(
    "expect,match",
    [
        ({"type": "patch-fourier-vel"}, "type: checkpoint has 'dense-fourier-vel'"),
        ({"channels": [0, 1, 2]}, "channels"),
        ({"fourier_m": 32}, "fourier_m"),
        ({"embed": 512}, "embed: checkpoint has 16, expected 512"),
    ],
)
def test_mismatch_refused_saying_what_differs(tmp_path, expect, match):
    path = saved(tmp_path)
    with pytest.raises(ckpt.CheckpointError, match=match):
        ckpt.load_checkpoint(path, expect=expect)


def test_tensors_not_matching_config_refused(tmp_path):
    path = saved(tmp_path)
    js = path.with_name("m.json")
    meta = json.loads(js.read_text())
    meta["model"]["embed"] = 32  # config now claims another shape than the stored tensors
    js.write_text(json.dumps(meta))
    with pytest.raises(ckpt.CheckpointError, match=r"img_fc.weight: checkpoint shape \(16, 96\)"):
        ckpt.load_checkpoint(path)


def test_channel_count_mismatch_refused(tmp_path):
    path = saved(tmp_path)
    js = path.with_name("m.json")
    meta = json.loads(js.read_text())
    meta["model"]["channels"] = [0, 1, 2]
    js.write_text(json.dumps(meta))
    with pytest.raises(ckpt.CheckpointError, match="trunk.0.weight"):
        ckpt.load_checkpoint(path)


def test_version_mismatch_refused(tmp_path):
    path = saved(tmp_path)
    js = path.with_name("m.json")
    meta = json.loads(js.read_text())
    meta["hdif_version"] = "9.3.0"
    js.write_text(json.dumps(meta))
    with pytest.raises(ckpt.CheckpointError, match="written by hdif 9.3.0"):
        ckpt.load_checkpoint(path)
    ckpt.load_checkpoint(path, allow_version_mismatch=True)
    meta["format_version"] = 99
    js.write_text(json.dumps(meta))
    with pytest.raises(ckpt.CheckpointError, match="format version 99"):
        ckpt.load_checkpoint(path)


def test_corrupt_truncated_missing_refused(tmp_path):
    path = saved(tmp_path)
    st = path.with_name("m.safetensors")
    blob = bytearray(st.read_bytes())
    blob[len(blob) // 2] ^= 0xFF
    st.write_bytes(bytes(blob))
    with pytest.raises(ckpt.CheckpointError, match="corrupt or truncated"):
        ckpt.load_checkpoint(path)
    st.write_bytes(bytes(blob[:100]))
    with pytest.raises(ckpt.CheckpointError, match="m.safetensors: corrupt or truncated"):
        ckpt.load_checkpoint(path)
    st.unlink()
    with pytest.raises(ckpt.CheckpointError, match="tensor file not found"):
        ckpt.load_checkpoint(path)
    path.with_name("m.json").write_text("{not json")
    with pytest.raises(ckpt.CheckpointError, match="corrupt JSON"):
        ckpt.load_checkpoint(path)
    with pytest.raises(ckpt.CheckpointError, match="not found"):
        ckpt.load_checkpoint(tmp_path / "nothing")


def test_not_a_checkpoint_refused(tmp_path):
    (tmp_path / "x.json").write_text(json.dumps({"format": "other"}))
    (tmp_path / "x.safetensors").write_bytes(b"")
    with pytest.raises(ckpt.CheckpointError, match="not an hdif checkpoint"):
        ckpt.load_checkpoint(tmp_path / "x")


def test_atomic_write_leaves_no_temporaries(tmp_path):
    saved(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["m.json", "m.safetensors"]


def test_no_pickle_in_model_io():
    from hdif.learning import shards, train

    for mod in (ckpt, shards, train, models):
        src = inspect.getsource(mod)
        assert "torch.load(" not in src and "import pickle" not in src


def test_the_same_weights_give_the_same_file_and_checksum(tmp_path):
    # safetensors writes its metadata map in hash order, which differs between maps and processes:
    # without the canonical header the same weights got another tensors_sha256 now and then.
    torch.manual_seed(0)
    model = models.build_model({"type": "sigma-z-v"})
    blobs, sums = set(), set()
    for i in range(24):
        st, js = ckpt.save_checkpoint(tmp_path / f"m{i}", model)
        blobs.add(st.read_bytes())
        sums.add(json.loads(js.read_text())["tensors_sha256"])
    assert len(blobs) == 1 and len(sums) == 1
    loaded, _, _ = ckpt.load_checkpoint(tmp_path / "m0")
    for k, v in model.state_dict().items():
        torch.testing.assert_close(loaded.state_dict()[k], v, rtol=0, atol=0, equal_nan=True)
    from safetensors import safe_open

    with safe_open(str(tmp_path / "m0.safetensors"), "pt") as f:  # still a valid safetensors file
        assert f.metadata() == {"format": ckpt.FORMAT, "format_version": str(ckpt.FORMAT_VERSION)}
