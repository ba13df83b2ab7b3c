"""Training: learning happens, resume equals an uninterrupted run, fit path, outputs, CLI."""

import csv
import json

import pytest
import torch

from hdif.learning import checkpoint as ckpt
from hdif.learning import shards, train

SMALL = {
    "type": "dense-fourier-vel",
    "embed": 32,
    "mlp_hidden": 32,
    "trunk_channels": [8, 16, 16, 32],
    "trunk_features": 32,
    "patch_pixels": 32,
    "downsample": 2,
}


def synthetic(n, seed, hw=32):
    """A learnable task: cost grows with visible roughness (height noise + darker colour) and speed."""
    g = torch.Generator().manual_seed(seed)
    rough = torch.rand(n, generator=g)
    p = torch.zeros(n, 8, hw, hw)
    p[:, 0:3] = (0.7 - 0.5 * rough).view(-1, 1, 1, 1) + 0.05 * torch.rand(n, 3, hw, hw, generator=g)
    noise = torch.randn(n, 1, hw, hw, generator=g) * (0.02 + 0.3 * rough).view(-1, 1, 1, 1)
    p[:, 3:7] = noise.expand(-1, 4, -1, -1)
    p[:, 6] = noise[:, 0].abs()
    speed = torch.rand(n, generator=g) * 10
    cost = (0.6 * rough + 0.03 * speed).clamp(0, 1)
    return shards.TensorPatchDataset(p, speed, cost)


def base(tmp_path, **kw):
    cfg = {
        "model": dict(SMALL),
        "out": str(tmp_path / "run"),
        "epochs": 2,
        "batch_size": 32,
        "progress": False,
        "plot": False,
        "num_threads": 2,
    }
    cfg.update(kw)
    return cfg


def test_training_reduces_loss_on_learnable_task(tmp_path):
    tr, va = synthetic(256, 0), synthetic(64, 1)
    res = train.train(base(tmp_path, epochs=6, lr=3e-3, augment=False), tr, va)
    hist = res["history"]
    constant_mse = float(((va.cost - tr.cost.mean()) ** 2).mean())
    assert len(hist) == 6
    assert hist[-1]["train_mse"] < 0.5 * hist[0]["train_mse"]
    assert hist[-1]["val_mse"] < 0.35 * constant_mse
    assert [round(h["lr"], 10) for h in hist[:3]] == [round(3e-3 * 0.99**k, 10) for k in range(3)]


def test_resume_gives_same_result_as_uninterrupted(tmp_path):
    tr, va = synthetic(96, 2), synthetic(32, 3)
    full = train.train(base(tmp_path / "a", epochs=3, augment=True), tr, va)
    train.train(base(tmp_path / "b", epochs=1, augment=True), tr, va)  # "interrupted" after epoch 1
    resumed = train.train(base(tmp_path / "b", epochs=3, augment=True), tr, va)
    for a, b in zip(full["history"], resumed["history"]):
        assert a["train_mse"] == pytest.approx(b["train_mse"], rel=1e-6)
        assert a["val_mse"] == pytest.approx(b["val_mse"], rel=1e-6)
    for (ka, a), (kb, b) in zip(full["model"].state_dict().items(), resumed["model"].state_dict().items()):
        assert ka == kb and torch.allclose(a.float(), b.float(), atol=1e-6), ka
    ckpts = sorted(p.name for p in (tmp_path / "b" / "run" / "checkpoints").glob("*.json"))
    assert ckpts == ["epoch-0002.json", "epoch-0003.json"]  # keep_checkpoints = 2


def test_resume_refuses_changed_training_config(tmp_path):
    tr, va = synthetic(32, 0), synthetic(16, 1)
    train.train(base(tmp_path, epochs=1), tr, va)
    with pytest.raises(train.TrainConfigError, match="lr: checkpoint 0.0003, now 0.001"):
        train.train(base(tmp_path, epochs=2, lr=1e-3), tr, va)
    other = dict(SMALL, embed=16)
    with pytest.raises(ckpt.CheckpointError, match="embed"):
        train.train(base(tmp_path, epochs=2, model=other), tr, va)
    train.train(base(tmp_path, epochs=2, lr=1e-3, resume=False), tr, va)  # explicit fresh start works


def test_outputs_curves_and_model(tmp_path):
    tr, va = synthetic(64, 0), synthetic(16, 1)
    res = train.train(base(tmp_path, epochs=2, plot=True, amp="bf16"), tr, va)
    out = tmp_path / "run"
    rows = list(csv.DictReader((out / "loss.csv").open()))
    assert [int(r["epoch"]) for r in rows] == [1, 2]
    assert all(float(r["train_mse"]) > 0 for r in rows)
    assert (out / "loss.png").stat().st_size > 1000
    model, meta, _ = ckpt.load_checkpoint(out / "model", expect={"type": "dense-fourier-vel"})
    assert meta["training"]["history"][-1]["val_mse"] == pytest.approx(res["history"][-1]["val_mse"])
    # What amp and device resolved to is in the checkpoint (amp bf16 is refused where unsupported).
    resolved = meta["training"]["resolved"]
    assert resolved["precision"] == "bf16 autocast" and resolved["device"] == "cpu"
    assert resolved["threads"] == torch.get_num_threads() and resolved["torch"] == torch.__version__
    train.train(base(tmp_path / "fp32", epochs=1, amp="off"), tr, va)
    _, meta32, _ = ckpt.load_checkpoint(tmp_path / "fp32" / "run" / "model")
    assert meta32["training"]["resolved"]["precision"] == "fp32"
    p, t = train.predict(model, va)
    assert p.shape == t.shape == (16,)


@pytest.mark.parametrize("model_type", ["sigma-z-v", "sigma-z-rgb-v", "random"])
def test_fit_path_for_baselines(tmp_path, model_type):
    tr, va = synthetic(256, 0, hw=16), synthetic(128, 1, hw=16)
    res = train.train(base(tmp_path, model={"type": model_type}), tr, va)
    (row,) = res["history"]
    assert set(row) >= {"epoch", "train_mse", "val_mse"}
    constant_mse = float(((va.cost - tr.cost.mean()) ** 2).mean())
    if model_type == "random":
        assert row["val_mse"] > constant_mse
    else:
        assert row["val_mse"] < 0.5 * constant_mse  # roughness + speed explain most of this cost
    model, _, _ = ckpt.load_checkpoint(tmp_path / "run" / "model", expect={"type": model_type})
    assert train.evaluate(model, va) == pytest.approx(row["val_mse"], rel=1e-5) or model_type == "random"


def test_default_paper_network_trains(tmp_path):
    tr, va = synthetic(16, 0, hw=32), synthetic(8, 1, hw=32)
    res = train.train(base(tmp_path, model={"type": "patch-fourier-vel"}, epochs=1, batch_size=8), tr, va)
    assert res["history"][0]["train_mse"] > 0
    model, meta, state = ckpt.load_checkpoint(tmp_path / "run" / "checkpoints" / "epoch-0001")
    assert meta["model"]["embed"] == 512 and "optimizer" in state


def test_train_from_shard_directory_and_cli(tmp_path, capsys):
    tr, va = synthetic(48, 0), synthetic(16, 1)
    with shards.ShardWriter(tmp_path / "data", shard_size=20) as w:
        w.add("train", tr.patches, tr.cost, tr.speed)
        w.add("val", va.patches, va.cost, va.speed)
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(
        "model:\n  type: dense-fourier-vel\n  embed: 16\n  mlp_hidden: 16\n  patch_pixels: 32\n  downsample: 2\nplot: false\n"
    )
    rc = train.main(
        [
            "--data",
            str(tmp_path / "data"),
            "--out",
            str(tmp_path / "out"),
            "--config",
            str(cfg),
            "--model",
            "dense-fourier-vel",
            "--epochs",
            "2",
            "--batch-size",
            "16",
            "--no-progress",
        ]
    )
    assert rc == 0
    lines = [json.loads(l) for l in capsys.readouterr().out.strip().splitlines()]
    assert [l["epoch"] for l in lines] == [1, 2]
    _, meta, _ = ckpt.load_checkpoint(tmp_path / "out" / "model")
    assert meta["model"]["embed"] == 16
    # A corrupt shard is a clear CLI error, not a traceback.
    shard = tmp_path / "data" / "train-00000.safetensors"
    shard.write_bytes(shard.read_bytes()[:-8])
    rc = train.main(["--data", str(tmp_path / "data"), "--out", str(tmp_path / "out2"), "--no-progress"])
    assert rc == 2
    assert "train-00000.safetensors" in capsys.readouterr().err


def test_cli_seed_reaches_the_random_model_and_checkpoints_carry_the_map_resolution(tmp_path, capsys):
    tr, va = synthetic(40, 0, hw=16), synthetic(24, 1, hw=16)
    with shards.ShardWriter(tmp_path / "data", shard_size=32, metadata={"config": {"resolution": 0.05}}) as w:
        w.add("train", tr.patches, tr.cost, tr.speed)
        w.add("val", va.patches, va.cost, va.speed)
    preds = {}
    for seed in (3, 4):
        out = tmp_path / f"r{seed}"
        assert (
            train.main(
                [
                    "--data",
                    str(tmp_path / "data"),
                    "--out",
                    str(out),
                    "--model",
                    "random",
                    "--seed",
                    str(seed),
                    "--no-progress",
                ]
            )
            == 0
        )
        model, meta, _ = ckpt.load_checkpoint(out / "model")
        assert meta["model"]["seed"] == seed and meta["map_resolution_m"] == 0.05
        preds[seed] = model.fit()(va.patches, va.speed)
    assert not torch.equal(preds[3], preds[4])  # different seeds, different draws
    # A YAML model seed that contradicts --seed is a clear error, not a silent pick.
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text("model:\n  type: random\n  seed: 5\n")
    assert (
        train.main(
            [
                "--data",
                str(tmp_path / "data"),
                "--out",
                str(tmp_path / "r5"),
                "--config",
                str(cfg),
                "--seed",
                "3",
                "--no-progress",
            ]
        )
        == 2
    )
    assert "conflicts with the random model's seed 5" in capsys.readouterr().err
    # Through the Python API the run's seed is the random model's unless its config has one.
    res = train.train(base(tmp_path / "api", model={"type": "random"}, seed=7), tr, va)
    assert res["model"].config["seed"] == 7


def test_cli_help(capsys):
    with pytest.raises(SystemExit) as e:
        train.main(["--help"])
    assert e.value.code == 0
    text = capsys.readouterr().out
    assert "torchrun" in text and "--batch-size" in text and "patch-fourier-vel" in text


@pytest.mark.parametrize(
    "bad,match",
    [
        ({"epochs": 0}, "epochs"),
        ({"amp": "fp16"}, "amp"),
        ({"learning_rate": 1}, "unknown keys"),
        ({"augment_params": {"vflip_p": 2}}, "vflip_p"),
    ],
)
def test_bad_train_config(tmp_path, bad, match):
    with pytest.raises(ValueError, match=match):
        train.train(base(tmp_path, **bad), synthetic(8, 0), synthetic(8, 1))


def test_no_data_is_clear_error(tmp_path):
    with pytest.raises(train.TrainConfigError, match="no data"):
        train.train(base(tmp_path))


# --- fine-tuning (--init-from) ---------------------------------------------------------------------


def test_init_from_starts_at_the_checkpoint_and_fine_tunes(tmp_path):
    tr, va = synthetic(128, 0), synthetic(32, 1)
    base_run = train.train(base(tmp_path / "a", epochs=3, lr=3e-3, augment=False), tr, va)
    start = ckpt.checkpoint_paths(tmp_path / "a" / "run" / "model")[0]
    # A run started from the checkpoint begins where it ended: its first epoch at lr 0 changes
    # nothing but batch-norm statistics, so its val MSE is the checkpoint's, not a fresh model's.
    frozen = train.train(base(tmp_path / "b", epochs=1, lr=0.0, augment=False, init_from=str(start)), tr, va)
    fresh = train.train(base(tmp_path / "c", epochs=1, lr=0.0, augment=False), tr, va)
    final = base_run["history"][-1]["val_mse"]
    assert abs(frozen["history"][0]["val_mse"] - final) < 0.25 * abs(fresh["history"][0]["val_mse"] - final)
    for k, v in base_run["model"].state_dict().items():
        if "running" not in k and "num_batches" not in k:
            assert torch.equal(v, frozen["model"].state_dict()[k]), k
    # The saved model records where it started; the model type came from the checkpoint.
    tuned = train.train(base(tmp_path / "d", epochs=1, lr=1e-4, model=None, init_from=str(start)), tr, va)
    _, meta, _ = ckpt.load_checkpoint(tmp_path / "d" / "run" / "model")
    assert meta["training"]["init_from"]["checkpoint"] == str(start)
    assert (
        meta["training"]["init_from"]["tensors_sha256"]
        == json.loads(start.with_suffix(".json").read_text())["tensors_sha256"]
    )
    assert meta["model"] == base_run["model"].config and len(tuned["history"]) == 1


def test_init_from_refuses_other_model_type_channels_or_settings(tmp_path):
    tr, va = synthetic(32, 0), synthetic(16, 1)
    train.train(base(tmp_path / "a", epochs=1), tr, va)
    start = str(tmp_path / "a" / "run" / "model")
    with pytest.raises(train.TrainConfigError, match="is a dense-fourier-vel model, this run trains patch-fourier-vel"):
        train.train(base(tmp_path / "b", model={"type": "patch-fourier-vel"}, init_from=start), tr, va)
    with pytest.raises(
        train.TrainConfigError, match=r"input channels \[r, g, b, height_min.*differ from this run's \[r, g, b\]"
    ):
        train.train(base(tmp_path / "b", model=dict(SMALL, channels=[0, 1, 2]), init_from=start), tr, va)
    with pytest.raises(train.TrainConfigError, match="fourier_m: checkpoint has 16, expected 8"):
        train.train(base(tmp_path / "b", model={"type": "dense-fourier-vel", "fourier_m": 8}, init_from=start), tr, va)
    with pytest.raises(train.TrainConfigError, match="JSON sidecar not found"):
        train.train(base(tmp_path / "b", init_from=str(tmp_path / "nothing")), tr, va)
    train.train(base(tmp_path / "fit", model={"type": "sigma-z-v"}), tr, va)
    with pytest.raises(train.TrainConfigError, match="fitted in closed form"):
        train.train(base(tmp_path / "b", model=None, init_from=str(tmp_path / "fit" / "run" / "model")), tr, va)
    assert not (tmp_path / "b").exists()  # refused before anything was written


def test_init_from_resume_refuses_another_start_checkpoint(tmp_path):
    tr, va = synthetic(32, 0), synthetic(16, 1)
    train.train(base(tmp_path / "a", epochs=1), tr, va)
    train.train(base(tmp_path / "a2", epochs=1, seed=1), tr, va)
    start = str(tmp_path / "a" / "run" / "model")
    train.train(base(tmp_path / "b", epochs=1, init_from=start), tr, va)
    # Same path, other weights behind it: the resumed run would not be the one that was started.
    for suffix in (".safetensors", ".json"):
        (tmp_path / "a" / "run" / ("model" + suffix)).write_bytes(
            (tmp_path / "a2" / "run" / ("model" + suffix)).read_bytes()
        )
    with pytest.raises(train.TrainConfigError, match="init_from: .* not the checkpoint the run started from"):
        train.train(base(tmp_path / "b", epochs=2, init_from=start), tr, va)


def test_init_from_cli(tmp_path, capsys):
    tr, va = synthetic(48, 0), synthetic(16, 1)
    with shards.ShardWriter(tmp_path / "data", shard_size=64) as w:
        w.add("train", tr.patches, tr.cost, tr.speed)
        w.add("val", va.patches, va.cost, va.speed)
    train.train(base(tmp_path / "a", epochs=1), tr, va)
    start = str(tmp_path / "a" / "run" / "model.json")
    rc = train.main(
        [
            "--data",
            str(tmp_path / "data"),
            "--out",
            str(tmp_path / "ft"),
            "--init-from",
            start,
            "--epochs",
            "1",
            "--batch-size",
            "16",
            "--lr",
            "1e-4",
            "--no-progress",
        ]
    )
    assert rc == 0
    _, meta, _ = ckpt.load_checkpoint(tmp_path / "ft" / "model")
    assert meta["model"]["type"] == "dense-fourier-vel" and meta["model"]["embed"] == SMALL["embed"]
    capsys.readouterr()
    rc = train.main(
        [
            "--data",
            str(tmp_path / "data"),
            "--out",
            str(tmp_path / "ft2"),
            "--init-from",
            start,
            "--model",
            "patch-vel",
            "--no-progress",
        ]
    )
    assert rc == 2
    assert "fine-tuning needs the same model type (pass --model dense-fourier-vel)" in capsys.readouterr().err
