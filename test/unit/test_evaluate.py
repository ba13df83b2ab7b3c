"""hdif eval on tiny synthetic shards and checkpoints: MSE, aggregation, outputs, bad input."""

import csv
import json

import numpy as np
import pytest
import torch

from hdif import models
from hdif.learning import checkpoint as ckpt
from hdif.learning import evaluate as ev
from hdif.learning import shards
from hdif.learning.train import predict

PX = 16  # small patches keep every model's forward pass cheap


def _patches(rng, n, rough):
    """Raw patches whose height spread grows with ``rough`` (so sigma_z predicts cost)."""
    p = np.zeros((n, 8, PX, PX), np.float32)
    p[:, 0:3] = rng.uniform(0.2, 0.8, (n, 3, 1, 1))
    h = rng.normal(0, 1, (n, PX, PX)) * rough[:, None, None]
    p[:, 3], p[:, 4], p[:, 5], p[:, 6] = h - 0.01, h + 0.01, h, 0.005
    p[:, 7] = 0.0
    p[:, :, :2, :2] = np.nan  # a few unknown cells, as in real patches
    p[:, 7, :2, :2] = 1.0
    return p


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("shards")
    rng = np.random.default_rng(0)
    with shards.ShardWriter(root, shard_size=32, metadata={"cost_statistics": {"min": 0.0, "max": 1.0}}) as w:
        for split, n in (("train", 80), ("val", 40)):
            rough = rng.uniform(0, 0.2, n)
            speed = rng.uniform(1, 10, n)
            cost = np.clip(rough * 4 + 0.02 * speed + rng.normal(0, 0.02, n), 0, 1)
            w.add(split, _patches(rng, n, rough), cost, speed)
    return root


def _save(tmp, name, cfg, seed, epochs, fit_data=None):
    torch.manual_seed(seed)
    model = models.build_model({**cfg, "patch_pixels": PX})
    if fit_data is not None:
        raw, speed, cost = fit_data
        from hdif import features as feat

        model.fit(feat.normalize_patches(raw.float()), speed, cost)
    training = {"config": {"seed": seed, "epochs": epochs}, "epoch": epochs}
    if cfg["type"] in models.FITTED_TYPES:
        training["method"] = "closed-form"
    stem = tmp / f"{name}-seed{seed}" / "model"
    ckpt.save_checkpoint(stem, model, training=training)
    return stem


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory, data_dir):
    tmp = tmp_path_factory.mktemp("ckpts")
    train = shards.ShardDataset(data_dir, "train")
    fit_data = train.get_batch(np.arange(len(train)))
    out = []
    for seed in (0, 1):
        out.append(_save(tmp, "random", {"type": "random", "seed": seed}, seed, 1))
        out.append(_save(tmp, "sigma-z-v", {"type": "sigma-z-v"}, seed, 1, fit_data))
        out.append(
            _save(
                tmp,
                "dense",
                {
                    "type": "dense-fourier-vel",
                    "trunk_channels": [4, 4],
                    "trunk_strides": [1, 2],
                    "trunk_features": 4,
                    "embed": 8,
                    "mlp_hidden": 8,
                    "downsample": 1,
                },
                seed,
                3,
            )
        )
    out.append(
        _save(
            tmp,
            "dense-s1",
            {
                "type": "dense-fourier-vel",
                "trunk_channels": [4, 4],
                "trunk_strides": [1, 2],
                "trunk_features": 4,
                "embed": 8,
                "mlp_hidden": 8,
                "downsample": 1,
                "fourier_sigma": 1.0,
            },
            0,
            3,
        )
    )
    return out


def test_mse_matches_a_direct_computation(data_dir, checkpoints):
    train, val, _ = ev.load_splits(data_dir)
    for stem in checkpoints[:3]:
        r = ev.evaluate_checkpoint(stem, train, val)
        model, _, _ = ckpt.load_checkpoint(stem)
        for ds, got in ((train, r.train_mse), (val, r.val_mse)):
            if isinstance(model, models.RandomCost):
                model.fit()
            p, t = predict(model, ds, batch_size=7)  # another batching must not change the result
            assert got == pytest.approx(float(((p.double() - t.double()) ** 2).mean()), rel=1e-5)


def test_random_model_is_reproducible_and_near_its_expectation(data_dir, checkpoints):
    train, val, _ = ev.load_splits(data_dir)
    a = ev.evaluate_checkpoint(checkpoints[0], train, val)
    b = ev.evaluate_checkpoint(checkpoints[0], train, val)
    assert a.val_mse == b.val_mse and a.train_mse == b.train_mse
    # E[(U - c)^2] = 1/3 - c + c^2 for U ~ U(0, 1); 40 samples: loose band.
    c = val.cost.double().numpy()
    expect = float(np.mean(1 / 3 - c + c * c))
    assert abs(a.val_mse - expect) < 0.1


def test_fitted_baseline_beats_random(data_dir, checkpoints):
    train, val, _ = ev.load_splits(data_dir)
    rnd = ev.evaluate_checkpoint(checkpoints[0], train, val)
    lin = ev.evaluate_checkpoint(checkpoints[1], train, val)
    assert lin.val_mse < rnd.val_mse / 3
    assert lin.epochs == 0 and rnd.epochs == 0


def test_variant_names():
    assert ev.variant_name(models.complete_config({"type": "patch-fourier-vel"})) == "patch-fourier-vel"
    assert (
        ev.variant_name(models.complete_config({"type": "patch-fourier-vel", "fourier_sigma": 1}))
        == "patch-fourier-vel[sigma=1]"
    )
    assert (
        ev.variant_name(models.complete_config({"type": "patch-fourier-vel", "fourier_m": 32}))
        == "patch-fourier-vel[m=32]"
    )
    assert ev.variant_name(models.complete_config({"type": "rgb-fourier-vel"})) == "rgb-fourier-vel"
    assert ev.variant_name(models.complete_config({"type": "patch", "channels": [0, 1, 2]})) == "patch[ch=012]"


def test_mean_std_and_aggregate():
    assert ev.mean_std([1.0, 2.0, 3.0]) == pytest.approx((2.0, 1.0))
    assert ev.mean_std([4.0]) == (4.0, 0.0)
    z = np.zeros(1)
    rs = [ev.Result("p", "patch", "patch", {}, s, 2, t, v, z, z, z) for s, t, v in ((0, 0.1, 0.2), (1, 0.3, 0.4))]
    agg = ev.aggregate(rs)
    assert agg["patch"]["n"] == 2 and agg["patch"]["seeds"] == [0, 1]
    assert agg["patch"]["val"][0] == pytest.approx(0.3)
    assert agg["patch"]["val"][1] == pytest.approx(np.std([0.2, 0.4], ddof=1))
    with pytest.raises(ev.EvalError, match="seed given twice"):
        ev.aggregate(rs + [rs[0]])


def test_ordering_checks_report_both_outcomes():
    def agg(vals):
        return {k: {"val": (v, 0.0)} for k, v in vals.items()}

    good = ev.ordering_checks(
        agg(
            {
                "random": 0.22,
                "sigma-z-v": 0.06,
                "sigma-z-rgb-v": 0.059,
                "patch": 0.057,
                "patch-vel": 0.052,
                "patch-fourier-vel": 0.05,
            }
        )
    )
    assert len(good) == 5 and all(ok for _, ok, _ in good)
    bad = dict(
        (c, ok)
        for c, ok, _ in ev.ordering_checks(agg({"random": 0.22, "sigma-z-v": 0.04, "patch": 0.057, "patch-vel": 0.06}))
    )
    assert bad["random is worst"] and not bad["baselines worse than every network"]
    assert not bad["velocity helps (patch-vel < patch)"]


def test_run_writes_csv_doc_plots_and_keeps_hand_written_text(tmp_path, data_dir, checkpoints):
    doc = tmp_path / "learning_results.md"
    doc.write_text(
        "# Results\n\nHand-written intro.\n\n" + ev.BEGIN + "\nSTALE-BLOCK\n" + ev.END + "\n\nHand-written outro.\n"
    )
    timings = tmp_path / "timings.json"
    timings.write_text(
        json.dumps(
            {
                "stages": {"train subset": {"seconds": 6.0}},
                "commands": [
                    {"command": "hdif record-sim --out a.bag", "seconds": 50.0, "rc": 0},
                    {"command": "hdif record-sim --out b.bag", "seconds": 99.0, "rc": 1},  # failed, then redone
                    {"command": "hdif record-sim --out b.bag", "seconds": 70.0, "rc": 0},
                    {"command": "hdif dataset a.bag b.bag --out d", "seconds": 120.0, "rc": 0},
                    {"command": "hdif dataset a.bag b.bag --out d", "seconds": 3.0, "rc": 0},
                ],
            }
        )
    )
    (checkpoints[2].parent / "loss.csv").write_text(
        "epoch,train_mse,val_mse,lr,seconds,samples_per_s\n1,0,0,0,30,1\n2,0,0,0,60,1\n"
    )
    res = ev.run(data_dir, checkpoints, tmp_path, doc=doc, train_samples=50, timings_path=timings)
    text = doc.read_text()
    assert text.startswith("# Results\n\nHand-written intro.") and text.rstrip().endswith("Hand-written outro.")
    assert "STALE-BLOCK" not in text and text.count(ev.BEGIN) == 1
    assert "| random | 2 |" in text and "| 22.0 ± 0.14 | 22.0 ± 0.14 |" in text  # paper numbers beside ours
    assert "dense-fourier-vel[sigma=1]" in text
    assert "| record bags (record-sim) | 2 | 2.0 min |" in text and "| dataset (hdif dataset) | 1 | 2.0 min |" in text
    assert "| train dense-fourier-vel (3 epochs each) | 1 | 1.5 min (1.5 per run) |" in text
    assert res["data"]["train_eval"] == 50 and res["data"]["train"] == 80
    with open(res["csv"]) as f:
        rows = list(csv.reader(f))
    assert tuple(rows[0]) == ev.CSV_COLUMNS and len(rows) == 1 + len(checkpoints)
    by = {(r[0], int(r[1])): r for r in rows[1:]}
    assert by[("dense-fourier-vel", 1)][2] == "3" and by[("sigma-z-v", 0)][2] == "0"
    for r in res["results"]:
        assert float(by[(r.variant, r.seed)][4]) == pytest.approx(r.val_mse, abs=1e-6)
    assert len(res["pngs"]) == 4 + 1  # one per variant + overview
    for p in res["pngs"]:
        with open(p, "rb") as f:
            assert f.read(8) == b"\x89PNG\r\n\x1a\n"
    # A second run replaces the block instead of appending another.
    ev.run(data_dir, checkpoints[:2], tmp_path, doc=doc, plots=False)
    assert doc.read_text().count(ev.BEGIN) == 1


def test_ablation_tables_only_with_two_settings():
    a = {
        "patch-fourier-vel": {"n": 3, "train": (0.03, 0.001), "val": (0.05, 0.002)},
        "patch-fourier-vel[sigma=1]": {"n": 1, "train": (0.04, 0.0), "val": (0.06, 0.0)},
    }
    tables = dict(ev.ablation_tables(a))
    assert list(tables) == ["Fourier scale σ (patch-fourier-vel, m = 16)"]
    assert (
        "| σ = 1 | 1 | 4.00 | 6.00 | 3.8 ± 0.09 | 4.9 ± 0.06 |" in tables["Fourier scale σ (patch-fourier-vel, m = 16)"]
    )


def test_subset_indices():
    assert list(ev.subset_indices(5, 0)) == [0, 1, 2, 3, 4]
    s = ev.subset_indices(100, 10, seed=3)
    assert len(s) == 10 and len(set(s)) == 10 and list(s) == sorted(s)
    assert list(s) == list(ev.subset_indices(100, 10, seed=3))
    with pytest.raises(ev.EvalError):
        ev.subset_indices(5, -1)


# ---- bad input -----------------------------------------------------------------------------------


def test_missing_data_set(tmp_path, checkpoints):
    with pytest.raises(ev.EvalError, match="manifest"):
        ev.run(tmp_path / "nope", checkpoints[:1], tmp_path)


def test_data_set_without_val(tmp_path, checkpoints):
    with shards.ShardWriter(tmp_path / "d") as w:
        w.add("train", np.zeros((2, 8, PX, PX), np.float32), [0.1, 0.2], [1.0, 2.0])
    with pytest.raises(ev.EvalError, match="no shards for split 'val'"):
        ev.run(tmp_path / "d", checkpoints[:1], tmp_path)


def test_corrupt_shard_is_named(tmp_path, data_dir, checkpoints):
    import shutil

    d = tmp_path / "d"
    shutil.copytree(data_dir, d)
    victim = sorted(d.glob("val-*.safetensors"))[0]
    blob = bytearray(victim.read_bytes())
    blob[-5] ^= 0xFF
    victim.write_bytes(bytes(blob))
    with pytest.raises(ev.EvalError, match=victim.name):
        ev.run(d, checkpoints[:1], tmp_path, plots=False)


def test_missing_and_corrupt_checkpoints(tmp_path, data_dir, checkpoints):
    out = tmp_path / "out"
    with pytest.raises(ev.EvalError, match="not found"):
        ev.run(data_dir, [tmp_path / "none" / "model"], out, plots=False)
    st, js = ckpt.checkpoint_paths(checkpoints[1])
    bad = tmp_path / "bad" / "model"
    bad.parent.mkdir()
    (bad.parent / "model.json").write_text(js.read_text())
    (bad.parent / "model.safetensors").write_bytes(st.read_bytes()[:-3])
    with pytest.raises(ev.EvalError, match="corrupt or truncated"):
        ev.run(data_dir, [bad], out, plots=False)
    assert not (out / "results" / "models.csv").exists()  # nothing half-written


def test_checkpoint_given_twice_and_none(tmp_path, data_dir, checkpoints):
    with pytest.raises(ev.EvalError, match="twice"):
        ev.run(data_dir, [checkpoints[0], str(checkpoints[0]) + ".json"], tmp_path)
    with pytest.raises(ev.EvalError, match="no checkpoints"):
        ev.run(data_dir, [], tmp_path)


def test_patch_size_mismatch(tmp_path, data_dir):
    stem = tmp_path / "m" / "model"
    ckpt.save_checkpoint(
        stem, models.build_model({"type": "random", "patch_pixels": 32}), training={"method": "closed-form"}
    )
    with pytest.raises(ev.EvalError, match="32x32 patches, the data set has 16x16"):
        ev.run(data_dir, [stem], tmp_path, plots=False)


def test_malformed_doc_markers(tmp_path, data_dir, checkpoints):
    doc = tmp_path / "doc.md"
    doc.write_text(ev.BEGIN + "\n" + ev.BEGIN + "\n" + ev.END)
    with pytest.raises(ev.EvalError, match="malformed eval markers"):
        ev.run(data_dir, checkpoints[:1], tmp_path, doc=doc, plots=False)
    assert doc.read_text() == ev.BEGIN + "\n" + ev.BEGIN + "\n" + ev.END


def test_cli_errors_and_success(tmp_path, data_dir, checkpoints, capsys):
    assert ev.main(["--data", str(tmp_path / "none"), "--models", str(checkpoints[0]), "--out", str(tmp_path)]) == 2
    assert "hdif eval: error:" in capsys.readouterr().err
    rc = ev.main(
        [
            "--data",
            str(data_dir),
            "--models",
            str(checkpoints[1]),
            str(checkpoints[4]),
            "--out",
            str(tmp_path),
            "--no-plots",
        ]
    )
    assert rc == 0
    assert "| sigma-z-v | 2 | closed form |" in capsys.readouterr().out
    assert (tmp_path / "learning_results.md").exists()


def test_train_mse_on_the_data_a_checkpoint_was_trained_on(tmp_path, data_dir):
    from hdif.experiments.learning import make_train_subset

    sub = tmp_path / "sub"
    man = make_train_subset(data_dir, sub, 30, seed=1)
    assert man["counts"] == {"train": 30, "val": 40}
    # The subset's val is the original val, byte for byte (linked shards).
    v0, v1 = shards.ShardDataset(data_dir, "val"), shards.ShardDataset(sub, "val")
    assert torch.equal(v0.get_array("cost", np.arange(40)), v1.get_array("cost", np.arange(40)))
    sub_train = shards.ShardDataset(sub, "train")
    stem = tmp_path / "lin" / "model"
    from hdif import features as feat

    raw, speed, cost = sub_train.get_batch(np.arange(30))
    model = models.build_model({"type": "sigma-z-v", "patch_pixels": PX}).fit(
        feat.normalize_patches(raw.float()), speed, cost
    )
    ckpt.save_checkpoint(stem, model, training={"method": "closed-form", "config": {"seed": 0, "data": str(sub)}})
    own = ev.run(data_dir, [stem], tmp_path / "a", plots=False)["results"][0]
    other = ev.run(data_dir, [stem], tmp_path / "b", plots=False, own_train=False)["results"][0]
    assert own.train_data == str(sub) and other.train_data == str(data_dir)
    assert own.val_mse == other.val_mse
    p, t = predict(model, sub_train)
    assert own.train_mse == pytest.approx(float(((p.double() - t.double()) ** 2).mean()), rel=1e-5)
    assert own.train_mse != pytest.approx(other.train_mse, rel=1e-3)
    assert "trained on `" in (tmp_path / "a" / "learning_results.md").read_text()
    with pytest.raises(Exception, match="not the subset asked for"):
        make_train_subset(data_dir, sub, 31, seed=1)


def test_publish_best_copies_the_lowest_val_seed(tmp_path, data_dir, checkpoints):
    import shutil

    from hdif.experiments.learning import ExperimentError, publish_best

    runs = tmp_path / "runs"
    for seed, stem in ((0, checkpoints[2]), (1, checkpoints[5])):  # the two dense seeds
        shutil.copytree(stem.parent, runs / f"dense-fourier-vel-seed{seed}")
    res = ev.run(
        data_dir,
        [runs / "dense-fourier-vel-seed0" / "model", runs / "dense-fourier-vel-seed1" / "model"],
        tmp_path / "docs",
        plots=False,
    )
    best = min(res["results"], key=lambda r: r.val_mse)
    pub = publish_best(
        tmp_path / "docs" / "results" / "models.csv", runs, "dense-fourier-vel", tmp_path / "m" / "dense_sim"
    )
    assert pub["seed"] == best.seed and pub["val_mse"] == pytest.approx(best.val_mse, abs=1e-6)
    model, meta, _ = ckpt.load_checkpoint(tmp_path / "m" / "dense_sim")
    assert meta["copied_from"]["seed"] == best.seed and meta["tensors_file"] == "dense_sim.safetensors"
    src, _, _ = ckpt.load_checkpoint(runs / f"dense-fourier-vel-seed{best.seed}" / "model")
    for k, v in src.state_dict().items():
        assert torch.equal(v, model.state_dict()[k])
    with pytest.raises(ExperimentError, match="no patch rows"):
        publish_best(tmp_path / "docs" / "results" / "models.csv", runs, "patch", tmp_path / "m" / "x")


def test_default_out_is_not_the_current_directorys_docs(tmp_path, data_dir, checkpoints, monkeypatch, capsys):
    assert ev.build_parser().parse_args(["--data", "d", "--models", "m"]).out == "runs/eval"
    monkeypatch.chdir(tmp_path)
    rc = ev.main(["--data", str(data_dir), "--models", str(checkpoints[1]), "--no-plots"])
    assert rc == 0
    capsys.readouterr()
    assert (tmp_path / "runs" / "eval" / "learning_results.md").exists()
    assert (tmp_path / "runs" / "eval" / "results" / "models.csv").exists()
    assert not (tmp_path / "docs").exists()


def test_out_docs_when_asked(tmp_path, data_dir, checkpoints, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert ev.main(["--data", str(data_dir), "--models", str(checkpoints[1]), "--no-plots", "--out", "docs"]) == 0
    capsys.readouterr()
    assert (tmp_path / "docs" / "learning_results.md").exists()
