"""hdif.online.adapt: a received local map reads as the LocalMap it was published from, and the
learner's worker thread (bounded queue, rounds by sample count, accepted versions reported)."""

import threading

import numpy as np
import pytest
import torch
from test_online_learner import _budget, _config, _drive, _run, start  # noqa: F401 (start: a fixture)

from hdif.mapping import LocalMap, LocalMapConfig
from hdif.online.adapt import LearnerWorker, MapView
from hdif.online.learner import OnlineLearner


@pytest.fixture(scope="module", autouse=True)
def one_thread():
    before = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(before)


def test_a_published_map_gives_back_the_local_maps_absolute_heights():
    rng = np.random.default_rng(0)
    local = LocalMap(LocalMapConfig(resolution=0.1, length_x=4.0, length_y=4.0, lookahead=1.0))
    xyz = np.column_stack([rng.uniform(-1, 3, 5000), rng.uniform(-2, 2, 5000), 7.0 + rng.normal(0, 0.05, 5000)])
    local.insert(xyz, rng.integers(0, 255, (5000, 3), dtype=np.uint8), pose=(0.3, -0.2, 0.4, 7.25))
    # As costmap_node publishes it: float32 layers relative to the base height at the newest cloud.
    view = MapView(local.layers(), local.geometry, local.pose[3])
    want, got = local.layers(reference_z=0.0), view.layers(reference_z=0.0)
    for k in want:
        np.testing.assert_allclose(got[k], want[k], atol=2e-6, equal_nan=True)
    rel = view.layers(reference_z=7.0)["height_mean"]
    np.testing.assert_allclose(rel, local.layers(reference_z=7.0)["height_mean"], atol=2e-6, equal_nan=True)
    with pytest.raises(ValueError, match="missing"):
        MapView({"r": want["r"]}, local.geometry, 0.0)


def test_the_worker_thread_gives_the_rounds_that_direct_calls_give(start, tmp_path):  # noqa: F811
    path, prior_train, prior_val = start
    batches = _drive()
    direct = _run(OnlineLearner(path, tmp_path / "a", prior_train, prior_val, _config(), budget=_budget()), batches)
    accepted, done = [], threading.Event()
    learner = OnlineLearner(path, tmp_path / "b", prior_train, prior_val, _config(), budget=_budget())

    def on_accept(result):
        accepted.append(result)

    worker = LearnerWorker(learner, on_accept, queue_size=len(batches))
    for b in batches:  # all queued before the thread starts: the rounds still come by sample count
        assert worker.submit(b)
    worker.start()
    for _ in range(600):
        if worker.report()["batches"] == len(batches) and not worker.report()["busy"]:
            done.set()
            break
        done.wait(0.1)
    worker.stop()
    assert done.is_set(), worker.report()
    strip = lambda rs: [{k: v for k, v in r.as_dict().items() if k != "path"} for r in rs]  # noqa: E731
    assert strip(accepted) == strip([r for r in direct if r.accepted])
    assert worker.report()["rounds"] == len(direct)


def test_a_full_queue_drops_and_counts_batches(start, tmp_path):  # noqa: F811
    path, prior_train, prior_val = start
    learner = OnlineLearner(path, tmp_path / "l", prior_train, prior_val, _config(), budget=_budget())
    worker = LearnerWorker(learner, lambda r: None, queue_size=2)
    kept = [worker.submit(b) for b in _drive()[:5]]
    assert kept == [True, True, False, False, False]
    assert worker.report()["batches dropped (learner busy)"] == 3 and worker.report()["queued"] == 2
