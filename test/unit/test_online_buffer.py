"""hdif.online.buffer: the bound, FIFO eviction, the prior:new mix, and crash-safe persistence."""

import json
import logging

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from scipy.stats import binom

from hdif.learning.shards import ShardDataset, ShardWriter, TensorPatchDataset
from hdif.online import buffer as rb
from hdif.online.buffer import BufferError, ReplayBuffer

SHAPE = (8, 4, 4)  # small patches: the buffer does not care about their size
FS = settings(deadline=None, max_examples=25, suppress_health_check=[HealthCheck.function_scoped_fixture])


def _prior(n=50):
    rng = np.random.default_rng(0)
    return TensorPatchDataset(rng.random((n, *SHAPE)).astype(np.float32), rng.random(n) * 5, rng.random(n))


def _batch(start, n):
    """n samples whose cost is their serial number (identifies them after eviction)."""
    ids = np.arange(start, start + n, dtype=np.float64)
    patches = np.broadcast_to(ids[:, None, None, None] % 7, (n, *SHAPE)).astype(np.float16)
    return patches, ids % 11, ids


def _equal(a: ReplayBuffer, b: ReplayBuffer):
    assert (a.capacity, a.prior_fraction, a.seed, a.total_added) == (
        b.capacity,
        b.prior_fraction,
        b.seed,
        b.total_added,
    )
    np.testing.assert_array_equal(a.prior_index, b.prior_index)
    for x, y in zip(a.new_samples(), b.new_samples()):
        np.testing.assert_array_equal(x, y)


@FS
@given(
    capacity=st.integers(1, 40),
    fraction=st.floats(0.0, 0.95),
    sizes=st.lists(st.integers(0, 30), min_size=1, max_size=8),
    with_prior=st.booleans(),
)
def test_size_never_exceeds_the_bound_and_the_newest_are_kept(capacity, fraction, sizes, with_prior):
    buf = ReplayBuffer(capacity, fraction, _prior() if with_prior else None, patch_shape=SHAPE)
    added = 0
    for n in sizes:
        buf.add(*_batch(added, n))
        added += n
        assert len(buf) <= capacity and buf.n_new <= buf.new_capacity
        assert buf.n_prior <= capacity * fraction
        # FIFO: the new pool is exactly the newest samples, oldest first.
        ids = buf.new_samples()[2]
        np.testing.assert_array_equal(ids, np.arange(max(0, added - buf.new_capacity), added))
    assert buf.total_added == added


@FS
@given(fraction=st.floats(0.05, 0.95), n=st.integers(50, 2000), seed=st.integers(0, 2**31))
def test_the_mix_ratio_holds_within_a_binomial_interval(fraction, n, seed):
    buf = ReplayBuffer(100, fraction, _prior(), patch_shape=SHAPE)
    buf.add(*_batch(0, 30))
    _, _, cost, from_prior = buf.sample(n, np.random.default_rng(seed))
    lo, hi = binom.interval(1 - 1e-6, n, fraction)
    assert lo <= int(from_prior.sum()) <= hi
    # The flag tells the truth: new samples carry their serial numbers (0..29), the prior's are in [0, 1).
    new_costs = cost[~from_prior].numpy()
    assert np.all(new_costs == np.round(new_costs)) and np.all(new_costs < 30)


def test_one_empty_pool_gives_every_draw_to_the_other():
    buf = ReplayBuffer(10, 0.5, _prior(), patch_shape=SHAPE)
    assert buf.sample(20, np.random.default_rng(0))[3].all()
    only_new = ReplayBuffer(10, 0.5, None, patch_shape=SHAPE)
    only_new.add(*_batch(0, 3))
    assert not only_new.sample(20, np.random.default_rng(0))[3].any()
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(10, 0.5, None, patch_shape=SHAPE).sample(1, np.random.default_rng(0))


@FS
@given(capacity=st.integers(1, 30), fraction=st.floats(0.0, 0.9), n=st.integers(0, 50), seed=st.integers(0, 99))
def test_save_load_round_trip_is_identical(tmp_path_factory, capacity, fraction, n, seed):
    folder = tmp_path_factory.mktemp("buf")
    prior = _prior()
    buf = ReplayBuffer(capacity, fraction, prior, seed=seed, patch_shape=SHAPE)
    buf.add(*_batch(0, n))
    buf.save(folder)
    back = ReplayBuffer.load(folder, prior)
    _equal(buf, back)
    if len(buf):
        a, b = buf.sample(16, np.random.default_rng(1)), back.sample(16, np.random.default_rng(1))
        for x, y in zip(a, b):
            assert torch_equal(x, y)
    # Saving again moves to the next generation and removes the old one.
    back.add(*_batch(n, 2))
    back.save(folder)
    assert len(list(folder.glob("samples-*.safetensors"))) == 1
    _equal(back, ReplayBuffer.load(folder, prior))


def torch_equal(x, y):
    return bool((x == y).all())


class Crash(Exception):
    pass


@FS
@given(crash_at=st.integers(0, 3), n_before=st.integers(1, 12), n_after=st.integers(1, 12))
def test_a_crash_at_any_step_of_a_save_leaves_a_loadable_buffer(
    tmp_path_factory, monkeypatch, crash_at, n_before, n_after
):
    folder = tmp_path_factory.mktemp("crash")
    buf = ReplayBuffer(10, 0.3, _prior(), patch_shape=SHAPE)
    buf.add(*_batch(0, n_before))
    buf.save(folder)
    committed = ReplayBuffer.load(folder, buf.prior)
    buf.add(*_batch(n_before, n_after))
    # Steps of a save: write the tensors, write the JSON, fsync the folder, remove the old tensors.
    real_write, real_sync, real_remove = rb.atomic_write_bytes, rb._fsync_dir, rb._remove_stale
    calls = {"write": 0}

    def write(path, data):
        calls["write"] += 1
        if crash_at == calls["write"] - 1:  # 0: before the tensors land, 1: before the JSON lands
            # A crash mid-write leaves a temporary file (never renamed) behind.
            (path.parent / f".{path.name}.crash.tmp").write_bytes(data[: len(data) // 2])
            raise Crash
        real_write(path, data)

    def sync(path):
        if crash_at == 2:
            raise Crash
        real_sync(path)

    def remove(path, keep):
        if crash_at == 3:
            raise Crash
        real_remove(path, keep)

    monkeypatch.setattr(rb, "atomic_write_bytes", write)
    monkeypatch.setattr(rb, "_fsync_dir", sync)
    monkeypatch.setattr(rb, "_remove_stale", remove)
    with pytest.raises(Crash):
        buf.save(folder)
    monkeypatch.setattr(rb, "atomic_write_bytes", real_write)
    monkeypatch.setattr(rb, "_fsync_dir", real_sync)
    monkeypatch.setattr(rb, "_remove_stale", real_remove)
    back = ReplayBuffer.load(folder, buf.prior)
    # Before the JSON is replaced the last save holds; after it, the new one.
    _equal(back, committed if crash_at < 2 else buf)
    # And the next save cleans up whatever the crash left.
    back.save(folder)
    assert len(list(folder.glob("samples-*.safetensors"))) == 1 and not list(folder.glob(".*.tmp"))


@pytest.mark.parametrize("damage", ["json", "truncate", "flip", "missing", "shape"])
def test_a_corrupt_buffer_is_one_error_then_a_fresh_buffer_with_the_old_files_kept(tmp_path, caplog, damage):
    buf = ReplayBuffer(10, 0.5, None, patch_shape=SHAPE)
    buf.add(*_batch(0, 5))
    buf.save(tmp_path)
    st_path = next(tmp_path.glob("samples-*.safetensors"))
    state = json.loads((tmp_path / rb.STATE).read_text())
    if damage == "json":
        (tmp_path / rb.STATE).write_text('{"format": "hdif-replay-buf')
    elif damage == "truncate":
        st_path.write_bytes(st_path.read_bytes()[:100])
    elif damage == "flip":
        b = bytearray(st_path.read_bytes())
        b[-1] ^= 0xFF
        st_path.write_bytes(bytes(b))
    elif damage == "missing":
        st_path.unlink()
    else:
        state["n_new"] = 4
        (tmp_path / rb.STATE).write_text(json.dumps(state))
    with pytest.raises(BufferError) as e:
        ReplayBuffer.load(tmp_path)
    assert "\n" not in str(e.value) and str(tmp_path) in str(e.value)
    with caplog.at_level(logging.ERROR, logger="hdif.online.buffer"):
        fresh = ReplayBuffer.open(tmp_path, capacity=10, prior_fraction=0.5, patch_shape=SHAPE)
    assert len(fresh) == 0 and "starting a fresh buffer" in caplog.text
    aside = tmp_path / "corrupt-1"
    assert (aside / rb.STATE).exists()
    assert not (tmp_path / rb.STATE).exists()
    fresh.save(tmp_path)  # the folder is usable again
    assert len(ReplayBuffer.load(tmp_path)) == 0


def test_the_prior_comes_from_shards_and_a_changed_prior_is_redrawn(tmp_path, caplog):
    rng = np.random.default_rng(2)
    with ShardWriter(tmp_path / "prior", shard_size=16) as w:
        w.add("train", rng.random((40, *SHAPE)), rng.random(40), rng.random(40) * 3)
        w.add("val", rng.random((4, *SHAPE)), rng.random(4), rng.random(4))
    prior = ShardDataset(tmp_path / "prior", "train")
    buf = ReplayBuffer(20, 0.5, prior, seed=3, patch_shape=SHAPE)
    assert buf.n_prior == 10 and len(set(buf.prior_index.tolist())) == 10
    buf.save(tmp_path / "buf")
    _equal(buf, ReplayBuffer.load(tmp_path / "buf", ShardDataset(tmp_path / "prior", "train")))
    with caplog.at_level(logging.WARNING, logger="hdif.online.buffer"):
        other = ReplayBuffer.load(tmp_path / "buf", _prior(30))
    assert "not the one it was saved with" in caplog.text and other.prior_index.max() < 30


def test_bad_settings_and_samples_are_refused():
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(0)
    with pytest.raises(ValueError, match="prior_fraction"):
        ReplayBuffer(10, 1.0)
    buf = ReplayBuffer(10, 0.0, None, patch_shape=SHAPE)
    with pytest.raises(ValueError, match="expected patches"):
        buf.add(np.zeros((2, 8, 3, 3)), [1, 1], [0, 0])
    with pytest.raises(ValueError, match="finite"):
        buf.add(np.zeros((1, *SHAPE)), [np.nan], [0])
