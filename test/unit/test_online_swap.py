"""hdif.online.swap: the swap between two costmaps, the rollback, refused versions, and the
checks an announced checkpoint must pass (ROS-free)."""

import logging
import threading

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif import models
from hdif.grid import GridGeometry
from hdif.infer import CostmapPredictor
from hdif.learning import checkpoint as ckpt
from hdif.online.swap import Announcement, ModelSwap, load_announced, mean_known_cost

SHA = "0" * 64


class Fake:
    """A predictor standing for a version: its costmaps are ``cost`` on the known cells."""

    def __init__(self, version, cost=0.3):
        self.version, self.cost = version, cost

    def layers(self, nan=False):
        cost = np.full((4, 4), np.nan if nan else self.cost, np.float32)
        unknown = np.zeros((4, 4), np.float32)
        unknown[0] = 1.0
        return {"cost": cost, "cost_v2.0": cost.copy(), "unknown": unknown}


def _loader(costs=None, fail=()):
    costs = costs or {}

    def load(ann):
        if ann.version in fail:
            raise RuntimeError(f"checkpoint {ann.path}: corrupt or truncated\nsecond line never shown")
        return Fake(ann.version, costs.get(ann.version, 0.3))

    return load


def _ann(v):
    return Announcement(v, f"/tmp/v{v:04d}/model", SHA)


def _cycles(swap, n, nan=False):
    """n costmaps: (version used, verdict) each."""
    out = []
    for _ in range(n):
        c = swap.begin_cycle()
        assert c.predictor.version == c.version  # one model per costmap, the one it says
        out.append((c.version, swap.end_cycle(c, c.predictor.layers(nan))))
    return out


def test_a_loaded_version_comes_in_at_the_next_costmap_and_not_before():
    swap = ModelSwap(Fake(0), _loader(), probation=3)
    assert [v for v, _ in _cycles(swap, 2)] == [0, 0]
    assert swap.announce(_ann(1)) == "version 1 queued"
    assert [v for v, _ in _cycles(swap, 1)] == [0]  # queued, not loaded: the old model runs
    assert swap.load_pending()
    assert "swapping at the next costmap" in swap.status()["state"]
    assert [v for v, _ in _cycles(swap, 5)] == [1] * 5
    assert swap.status()["swaps"] == 1 and swap.status()["state"] == "running"


def test_a_non_finite_costmap_in_probation_rolls_back_and_refuses_the_version(caplog):
    swap = ModelSwap(Fake(0), _loader(), probation=3)
    _cycles(swap, 3)
    swap.announce(_ann(1))
    swap.load_pending()
    ((version, verdict),) = _cycles(swap, 1, nan=True)
    assert version == 1 and verdict.recompute_with.version == 0 and "non-finite" in verdict.reason
    assert [v for v, _ in _cycles(swap, 3)] == [0, 0, 0]
    assert "refused before" in swap.announce(_ann(1))  # the same version again: ignored
    assert swap.status()["rollbacks"] == 1
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "\n" not in errors[0]


def test_a_mean_cost_shift_beyond_the_bound_rolls_back_one_within_it_stays():
    swap = ModelSwap(Fake(0, 0.30), _loader({1: 0.40, 2: 0.90}), probation=4, max_mean_shift=0.15)
    _cycles(swap, 4)
    swap.announce(_ann(1))
    swap.load_pending()
    assert all(verdict.recompute_with is None for _, verdict in _cycles(swap, 6))  # 0.10 moved: kept
    swap.announce(_ann(2))
    swap.load_pending()
    ((version, verdict),) = _cycles(swap, 1)
    assert version == 2 and verdict.recompute_with.version == 1 and "moved 0.500" in verdict.reason
    assert swap.version == 1


def test_after_probation_the_new_model_is_not_judged_any_more():
    swap = ModelSwap(Fake(0, 0.3), _loader(), probation=2)
    _cycles(swap, 2)
    swap.announce(_ann(1))
    swap.load_pending()
    _cycles(swap, 2)
    ((version, verdict),) = _cycles(swap, 1, nan=True)
    assert version == 1 and verdict.recompute_with is None


def test_a_version_that_fails_to_load_is_refused_in_one_line_and_the_old_model_runs(caplog):
    swap = ModelSwap(Fake(0), _loader(fail={1}), probation=2)
    swap.announce(_ann(1))
    assert swap.load_pending()
    assert [v for v, _ in _cycles(swap, 3)] == [0, 0, 0]
    status = swap.status()
    assert (
        status["refused"] == 1 and "did not load" in status["last event"] and "second line" not in status["last event"]
    )
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "corrupt" in errors[0] and "\n" not in errors[0]


def test_older_versions_are_ignored_and_a_newer_one_replaces_a_queued_one():
    swap = ModelSwap(Fake(0), _loader(), version=3)
    assert "not newer" in swap.announce(_ann(2))
    swap.announce(_ann(4))
    swap.announce(_ann(6))
    swap.load_pending()
    assert not swap.load_pending()  # 4 was replaced by 6 before it loaded
    assert [v for v, _ in _cycles(swap, 1)] == [6]


def test_costmaps_go_on_while_a_version_loads_on_the_worker_thread():
    release, entered = threading.Event(), threading.Event()

    def slow(ann):
        entered.set()
        assert release.wait(30.0)
        return Fake(ann.version)

    swap = ModelSwap(Fake(0), slow, probation=1)
    swap.start()
    try:
        swap.announce(_ann(1))
        assert entered.wait(30.0)
        assert "loading version 1" in swap.status()["state"]
        assert [v for v, _ in _cycles(swap, 5)] == [0] * 5  # no costmap waits for the load
        release.set()
        seen = []
        for _ in range(100_000):
            seen.append(_cycles(swap, 1)[0][0])
            if seen[-1] == 1:
                break
        assert seen[-1] == 1 and set(seen) <= {0, 1}
    finally:
        release.set()
        swap.stop()


OPS = st.lists(
    st.one_of(
        st.tuples(st.just("announce"), st.integers(1, 8)),
        st.tuples(st.just("load"), st.just(0)),
        st.tuples(st.just("cycle"), st.sampled_from([0.2, 0.3, 0.9, float("nan")])),
    ),
    max_size=40,
)


@settings(deadline=None, max_examples=150)
@given(ops=OPS, fail=st.sets(st.integers(1, 8), max_size=3))
def test_every_costmap_has_one_model_and_a_refused_version_never_runs_again(ops, fail):
    swap = ModelSwap(Fake(0), _loader(fail=fail), probation=2, max_mean_shift=0.15)
    costs = {}
    for op, arg in ops:
        if op == "announce":
            swap.announce(_ann(arg))
        elif op == "load":
            swap.load_pending()
        else:
            c = swap.begin_cycle()
            assert c.predictor is not None and c.predictor.version == c.version
            assert c.version not in swap.refused
            costs.setdefault(c.version, arg)
            layers = c.predictor.layers(nan=not np.isfinite(arg))
            layers["cost"][1:] = arg if np.isfinite(arg) else np.nan
            verdict = swap.end_cycle(c, layers)
            if verdict.recompute_with is not None:
                assert c.version in swap.refused and verdict.recompute_with.version == swap.version
    assert not (set(swap.refused) & {swap.version})


def test_mean_known_cost_ignores_unknown_cells():
    layers = {"cost": np.array([[0.5, 0.1], [0.3, 0.9]]), "unknown": np.array([[1.0, 0.0], [0.0, 1.0]])}
    assert mean_known_cost(layers) == pytest.approx(0.2)
    assert np.isnan(mean_known_cost({"cost": layers["cost"], "unknown": np.ones((2, 2))}))


# ---- load_announced on real checkpoints ---------------------------------------------------------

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


def _save(path, config=TINY, resolution=0.05, seed=0):
    torch.manual_seed(seed)
    model = models.build_model(config).eval()
    _, json_path = ckpt.save_checkpoint(path, model, map_resolution=resolution)
    meta = ckpt.read_checkpoint(path)[1]
    return model, Announcement(1, str(path), meta["tensors_sha256"])


def test_an_announced_checkpoint_must_match_checksum_architecture_and_resolution(tmp_path):
    running, _ = _save(tmp_path / "start" / "model")
    expect = dict(running.config)
    _, good = _save(tmp_path / "v0001" / "model", seed=1)
    model, meta = load_announced(good, expect, 0.05)
    assert meta["tensors_sha256"] == good.sha256
    bad = [
        (Announcement(1, good.path, "f" * 64), "not the announced"),
        (_save(tmp_path / "wide" / "model", {**TINY, "trunk_features": 16})[1], "not the expected model"),
        (_save(tmp_path / "coarse" / "model", resolution=0.1)[1], "resolution"),
        (Announcement(1, str(tmp_path / "missing" / "model"), SHA), "not found"),
    ]
    for ann, words in bad:
        with pytest.raises(ckpt.CheckpointError, match=words) as e:
            load_announced(ann, expect, 0.05)
        assert "\n" not in str(e.value)


def test_a_corrupt_announced_checkpoint_is_refused_and_the_running_costmap_goes_on(tmp_path, caplog):
    running, _ = _save(tmp_path / "start" / "model")
    _, ann = _save(tmp_path / "v0001" / "model", seed=1)
    st_path = tmp_path / "v0001" / "model.safetensors"
    blob = bytearray(st_path.read_bytes())
    blob[-10] ^= 0xFF  # one flipped byte in the weights
    st_path.write_bytes(bytes(blob))
    settings_ = dict(speeds=(2.0,), method="dense", autocast=False)
    old = CostmapPredictor(running, **settings_)

    def loader(a):
        model, meta = load_announced(a, dict(running.config), 0.05)
        return CostmapPredictor(model, **settings_)

    swap = ModelSwap(old, loader)
    swap.announce(ann)
    swap.load_pending()
    g = GridGeometry(0.05, 40, 40, 0.0, 0.0)
    rng = np.random.default_rng(0)
    layers = {k: rng.random(g.shape).astype(np.float32) for k in ("r", "g", "b")}
    for k in ("height_min", "height_max", "height_mean", "height_std"):
        layers[k] = (0.05 * rng.random(g.shape)).astype(np.float32)
    layers["unknown"] = np.zeros(g.shape, np.float32)
    for _ in range(2):
        c = swap.begin_cycle()
        assert c.predictor is old and c.version == 0
        out = c.predictor.predict(layers, g, (0.0, 0.0, 0.0), 2.0)
        assert swap.end_cycle(c, out.layers).recompute_with is None
    assert 1 in swap.refused and "corrupt" in swap.refused[1]
    errors = [r.getMessage() for r in caplog.records if r.levelno >= logging.ERROR]
    assert len(errors) == 1 and "\n" not in errors[0]
