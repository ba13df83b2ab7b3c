"""hdif.online.learner: the held-out split, the step budget, accept/reject, versioned saves,
determinism and resuming, on a tiny dense model and synthetic samples."""

import json

import numpy as np
import pytest
import torch
from hypothesis import example, given, settings
from hypothesis import strategies as st

from hdif import models
from hdif.learning import checkpoint as ckpt
from hdif.learning.shards import TensorPatchDataset
from hdif.learning.train import predict
from hdif.online.learner import LearnerConfig, OnlineLearner, StepBudget, holdout_split
from hdif.online.samples import SampleBatch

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
STATS = {"method": "minmax", "min": 0.0, "max": 1.0}
SEGMENT_M = 10.0


def _patches(n, seed):
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n, 8, 16, 16, generator=g)
    p[:, 3:7] = torch.randn(n, 4, 16, 16, generator=g) * 0.2
    p[:, 7] = 0.0
    return p


class FakeClock:
    """A clock the budget's sleeps advance: steps are counted against simulated time."""

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t

    def sleep(self, s):
        self.t += s


def _budget():
    clock = FakeClock()
    return StepBudget(6000.0, clock=clock, sleep=clock.sleep)


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    """One torch thread, as the learner runs (and less contention on a shared machine)."""
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


@pytest.fixture(scope="module")
def start(tmp_path_factory):
    """A starting checkpoint (batch-norm statistics settled on the prior data, as a trained model's
    are) and the prior splits; the validation targets are the model's own predictions, so any
    change of the weights makes its prior MSE worse."""
    torch.manual_seed(0)
    model = models.build_model(TINY)
    prior_p = _patches(96, 1)
    speed = torch.rand(96, generator=torch.Generator().manual_seed(2)) * 4
    model.train()
    with torch.no_grad():
        for _ in range(20):
            model(prior_p, speed)
    model.eval()
    path = tmp_path_factory.mktemp("start") / "model"
    ckpt.save_checkpoint(path, model, cost_statistics=STATS, map_resolution=0.05)
    provisional = TensorPatchDataset(prior_p, speed, torch.zeros(96))
    pred, _ = predict(model, provisional, 96)
    prior_train = TensorPatchDataset(prior_p[:64], speed[:64], pred[:64])
    prior_val = TensorPatchDataset(prior_p[64:], speed[64:], pred[64:])
    return path, prior_train, prior_val


def _batch(start_travel, n, seed, cost=0.95, step=0.2):
    """n samples every ``step`` m of travel from ``start_travel``, on terrain whose cost is ``cost``."""
    travel = start_travel + step * np.arange(n)
    rng = np.random.default_rng(seed)
    return SampleBatch(
        patches=_patches(n, seed).numpy(),
        cost=np.full(n, cost, np.float32),
        speed=rng.uniform(0.5, 3.0, n).astype(np.float32),
        trajectory=np.floor(travel / SEGMENT_M).astype(np.int64),
        time=travel / 2.0,
        pose=np.zeros((n, 4)),
        bandpower=np.zeros(n, np.float32),
        unknown_fraction=np.zeros(n, np.float32),
        travel=travel,
    )


def _drive(total_m=40.0, per_batch=25, seed=0):
    """Batches covering ``total_m`` of travel: units 0..3 at SEGMENT_M = 10 m."""
    n = int(round(total_m / 0.2))
    return [_batch(0.2 * k, min(per_batch, n - k), seed + k) for k in range(0, n, per_batch)]


def _config(**kw):
    base = dict(
        every_new=60,
        steps=6,
        batch_size=16,
        lr=1e-4,
        holdout_every=4,
        holdout_capacity=100,
        min_holdout=10,
        segment_m=SEGMENT_M,
        guard_m=1.0,
        guard_s=0.0,
        buffer_capacity=200,
        eval_batch_size=64,
        tolerance=1.0,
    )
    return LearnerConfig(**{**base, **kw})


def _run(learner, batches):
    results = []
    for b in batches:
        learner.add(b)
        while learner.due:
            results.append(learner.run_round())
    return results


# ---- the held-out split -------------------------------------------------------------------------


@settings(deadline=None, max_examples=60)
@given(
    travel=st.lists(st.floats(0.0, 500.0), min_size=1, max_size=60),
    speed=st.floats(0.0, 6.0),
    every=st.integers(2, 7),
    seed=st.integers(0, 20),
    guard_m=st.floats(0.0, 4.0),
)
def test_the_split_holds_out_whole_units_and_guards_their_boundaries(travel, speed, every, seed, guard_m):
    cfg = LearnerConfig(holdout_every=every, seed=seed, segment_m=SEGMENT_M, guard_m=guard_m, guard_s=1.0)
    t = np.array(travel)
    batch = _batch(0.0, t.size, 0)
    batch.travel, batch.trajectory = t, np.floor(t / SEGMENT_M).astype(np.int64)
    batch.speed = np.full(t.size, speed, np.float32)
    train, held = holdout_split(batch, cfg)
    assert not (train & held).any()
    # Whole units: a unit's samples are all held out or none is; the stride is the seed's.
    np.testing.assert_array_equal(held, (batch.trajectory + seed) % every == 0)
    # No training sample lies within the guard of a held-out unit's ground.
    guard = max(guard_m, speed * 1.0)
    held_units = {u for u in range(-1, int(t.max() // SEGMENT_M) + 2) if (u + seed) % every == 0}
    for s in t[train]:
        for u in held_units:
            lo, hi = u * SEGMENT_M, (u + 1) * SEGMENT_M
            assert s <= lo - guard + 1e-9 or s >= hi + guard - 1e-9


# ---- the budget ---------------------------------------------------------------------------------


@settings(deadline=None, max_examples=30)
@given(per_minute=st.floats(1.0, 600.0), steps=st.integers(1, 200), work=st.floats(0.0, 2.0))
@example(per_minute=1.0000000000000002, steps=2, work=0.0)  # 60 / per_minute rounds below 60 s
def test_the_budget_allows_no_more_steps_in_any_minute_than_set(per_minute, steps, work):
    clock = FakeClock()
    budget = StepBudget(per_minute, clock=clock, sleep=clock.sleep)
    times = []
    for _ in range(steps):
        budget.take()
        times.append(clock())
        clock.t += work  # the step's own (simulated) work
    times = np.array(times)
    assert budget.taken == steps
    # Counted in steps: any minute holds at most ceil(per_minute) of them (the minute shortened by a
    # relative 1e-9, the round-off of 60 / per_minute summed over the waits).
    for t0 in times:
        in_minute = (times >= t0) & (times < t0 + 60.0 * (1 - 1e-9))
        assert int(in_minute.sum()) <= int(np.ceil(per_minute - 1e-9))


def test_a_round_takes_exactly_its_steps_from_the_budget(start, tmp_path):
    path, prior_train, prior_val = start
    clock = FakeClock()
    budget = StepBudget(30.0, clock=clock, sleep=clock.sleep)
    learner = OnlineLearner(path, tmp_path / "l", prior_train, prior_val, _config(steps=9), budget=budget)
    results = _run(learner, _drive())
    assert results and budget.taken == 9 * len(results)
    assert clock() >= (budget.taken - 1) * 2.0  # 30 a minute: 2 simulated seconds apart


# ---- accept, reject, versions -------------------------------------------------------------------


def test_a_candidate_better_on_new_ground_is_accepted_and_saved_as_a_version(start, tmp_path):
    path, prior_train, prior_val = start
    folder = tmp_path / "l"
    learner = OnlineLearner(path, folder, prior_train, prior_val, _config(), budget=_budget())
    results = _run(learner, _drive())
    assert results, "no round ran"
    first = results[0]
    assert first.accepted and first.new_mse < first.new_mse_incumbent, first.reason
    assert first.version == 1 and first.path == str(folder / "v0001" / "model")
    model, meta, _ = ckpt.load_checkpoint(first.path, expect=TINY)
    assert meta["tensors_sha256"] == first.sha256
    assert meta["cost_statistics"] == STATS and meta["map_resolution_m"] == 0.05
    assert meta["training"]["online"]["version"] == 1
    state = json.loads((folder / "learner.json").read_text())
    accepted = [r for r in results if r.accepted]
    assert state["incumbent"]["version"] == accepted[-1].version == learner.version
    # Versions count up, never reused; each is the incumbent the next round starts from.
    assert [r.version for r in accepted] == list(range(1, len(accepted) + 1))


def test_a_candidate_worse_on_the_prior_set_is_rejected(start, tmp_path):
    path, prior_train, prior_val = start
    learner = OnlineLearner(path, tmp_path / "l", prior_train, prior_val, _config(tolerance=0.0), budget=_budget())
    results = _run(learner, _drive())
    assert results and not any(r.accepted for r in results)
    assert all("prior MSE" in r.reason and r.prior_mse > r.prior_bar for r in results)
    assert learner.version == 0 and not list((tmp_path / "l").glob("v*"))


def test_a_candidate_not_better_on_new_ground_is_rejected(start, tmp_path):
    path, prior_train, prior_val = start
    cfg = _config(min_improvement=1.0)  # no candidate can improve an MSE below 1 by 1
    learner = OnlineLearner(path, tmp_path / "l", prior_train, prior_val, cfg, budget=_budget())
    results = _run(learner, _drive())
    assert results and not any(r.accepted for r in results)
    assert all("held-out MSE" in r.reason for r in results)


def test_no_round_before_the_held_out_slice_can_score(start, tmp_path):
    path, prior_train, prior_val = start
    # holdout_every 4, seed 1: unit 3 (30-40 m) is the first held out; 30 m of drive holds none.
    cfg = _config(seed=1)
    learner = OnlineLearner(path, tmp_path / "l", prior_train, prior_val, cfg, budget=_budget())
    assert _run(learner, _drive(total_m=28.0)) == []
    assert learner.counters.since_round >= cfg.every_new and learner.holdout.n_new == 0


def test_old_versions_beyond_keep_versions_are_removed(start, tmp_path):
    path, prior_train, prior_val = start
    cfg = _config(every_new=30, keep_versions=2)
    learner = OnlineLearner(path, tmp_path / "l", prior_train, prior_val, cfg, budget=_budget())
    results = _run(learner, _drive(total_m=60.0))
    n = sum(r.accepted for r in results)
    assert n >= 3, [r.reason for r in results]
    assert sorted(p.name for p in (tmp_path / "l").glob("v*")) == [f"v{n - 1:04d}", f"v{n:04d}"]


# ---- determinism and resuming -------------------------------------------------------------------


def test_the_same_samples_give_the_same_rounds_and_versions(start, tmp_path):
    path, prior_train, prior_val = start
    runs = []
    for name in ("a", "b"):
        learner = OnlineLearner(path, tmp_path / name, prior_train, prior_val, _config(), budget=_budget())
        runs.append([{k: v for k, v in r.as_dict().items() if k != "path"} for r in _run(learner, _drive())])
    assert runs[0] == runs[1] and runs[0]


def test_a_reopened_learner_resumes_as_if_never_stopped(start, tmp_path):
    path, prior_train, prior_val = start
    batches = _drive(total_m=60.0)
    cfg = _config(every_new=30)
    whole = _run(OnlineLearner(path, tmp_path / "whole", prior_train, prior_val, cfg, budget=_budget()), batches)
    first = OnlineLearner(path, tmp_path / "split", prior_train, prior_val, cfg, budget=_budget())
    # Stop right after a round (the learner persists at each round's end), then reopen.
    done, cut = [], None
    for k, b in enumerate(batches):
        first.add(b)
        while first.due:
            done.append(first.run_round())
        if len(done) >= 2 and cut is None:
            cut = k + 1
            break
    again = OnlineLearner(path, tmp_path / "split", prior_train, prior_val, cfg, budget=_budget())
    assert again.version == first.version and again.counters.rounds == len(done)
    rest = _run(again, batches[cut:])
    strip = lambda rs: [{k: v for k, v in r.as_dict().items() if k != "path"} for r in rs]  # noqa: E731
    assert strip(done + rest) == strip(whole)


def test_a_corrupt_state_file_starts_afresh_with_one_error(start, tmp_path, caplog):
    path, prior_train, prior_val = start
    folder = tmp_path / "l"
    folder.mkdir()
    (folder / "learner.json").write_text("{not json")
    learner = OnlineLearner(path, folder, prior_train, prior_val, _config(), budget=_budget())
    assert learner.version == 0 and learner.counters.rounds == 0
    errors = [r for r in caplog.records if r.levelname == "ERROR"]
    assert len(errors) == 1 and "\n" not in errors[0].getMessage()


def test_settings_outside_the_fine_tuning_range_are_refused():
    for bad in ({"lr": 3e-4}, {"lr": 1e-6}, {"holdout_every": 1}, {"steps": 0}, {"tolerance": -1.0}):
        with pytest.raises(ValueError):
            LearnerConfig(**bad)
    with pytest.raises(ValueError, match="unknown"):
        LearnerConfig.from_dict({"stepz": 3})
