"""Dataset shards: write/read round trip, manifest, resume, and clear errors for bad shards."""

import json

import numpy as np
import pytest
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from hdif.learning import shards


def samples(n, seed=0, hw=8):
    g = torch.Generator().manual_seed(seed)
    p = torch.rand(n, 8, hw, hw, generator=g)
    p[:, 3, 0, 0] = float("nan")
    return p, torch.rand(n, generator=g), torch.rand(n, generator=g) * 10


def write_dataset(root, n_train=10, n_val=4, shard_size=4, seed=0):
    p, c, s = samples(n_train + n_val, seed)
    with shards.ShardWriter(root, shard_size=shard_size, metadata={"cost_statistics": {"min": 0.1, "max": 6.8}}) as w:
        w.add("train", p[:n_train], c[:n_train], s[:n_train], trajectory=torch.arange(n_train))
        w.add("val", p[n_train:], c[n_train:], s[n_train:], trajectory=torch.arange(n_val) + 100)
    return p, c, s


def test_round_trip_and_manifest(tmp_path):
    p, c, s = write_dataset(tmp_path)
    man = shards.read_manifest(tmp_path)
    assert man["complete"] and man["counts"] == {"train": 10, "val": 4}
    assert man["patch_shape"] == [8, 8, 8]
    assert [e["count"] for e in man["shards"] if e["split"] == "train"] == [4, 4, 2]
    assert all(len(e["sha256"]) == 64 for e in man["shards"])
    ds = shards.ShardDataset(tmp_path, "train")
    assert len(ds) == 10 and ds.cost_statistics == {"max": 6.8, "min": 0.1}
    order = [9, 0, 5, 4, 3, 8, 1]
    pb, sb, cb = ds.get_batch(order)
    assert pb.dtype == torch.float16 and pb.shape == (7, 8, 8, 8)
    ref = p[order].to(torch.float16)
    assert torch.equal(torch.isnan(pb), torch.isnan(ref))
    assert torch.equal(torch.nan_to_num(pb), torch.nan_to_num(ref))
    assert torch.equal(sb, s[order]) and torch.equal(cb, c[order])
    assert ds.get_array("trajectory", [9, 2]).tolist() == [9, 2]
    val = shards.ShardDataset(tmp_path, "val")
    patch, speed, cost = val[1]
    assert patch.shape == (8, 8, 8) and float(cost) == float(c[11])
    with pytest.raises(IndexError):
        ds.get_batch([10])


@settings(max_examples=20, deadline=None)
@given(st.lists(st.integers(0, 9), min_size=1, max_size=20))
def test_any_index_order_matches_memory(tmp_path_factory, order):
    root = tmp_path_factory.mktemp("ds")
    p, c, s = write_dataset(root, shard_size=3)
    ds = shards.ShardDataset(root, "train", verify=False)
    mem = shards.TensorPatchDataset(p[:10], s[:10], c[:10])
    a, b = ds.get_batch(order), mem.get_batch(order)
    for x, y in zip(a, b):
        assert torch.equal(torch.nan_to_num(x), torch.nan_to_num(y))


def test_corrupt_shard_is_named(tmp_path):
    write_dataset(tmp_path)
    f = tmp_path / "train-00001.safetensors"
    blob = bytearray(f.read_bytes())
    blob[-10] ^= 0xFF
    f.write_bytes(bytes(blob))
    with pytest.raises(shards.ShardError, match="train-00001.safetensors: SHA-256 mismatch"):
        shards.ShardDataset(tmp_path, "train")


def test_truncated_shard_is_named(tmp_path):
    write_dataset(tmp_path)
    f = tmp_path / "train-00000.safetensors"
    f.write_bytes(f.read_bytes()[:-100])
    with pytest.raises(shards.ShardError, match="train-00000.safetensors: .* bytes, manifest says"):
        shards.ShardDataset(tmp_path, "train", verify=False)
    # Reading the file directly (no manifest) still spots it.
    with pytest.raises(shards.ShardError, match="train-00000.safetensors: truncated"):
        shards.open_shard(f)


def test_garbage_header_and_missing_files(tmp_path):
    bad = tmp_path / "bad.safetensors"
    bad.write_bytes(b"\xff" * 64)
    with pytest.raises(shards.ShardError, match="bad.safetensors: corrupt or truncated header"):
        shards.open_shard(bad)
    with pytest.raises(shards.ShardError, match="no manifest.json"):
        shards.ShardDataset(tmp_path / "nowhere", "train")
    write_dataset(tmp_path / "d")
    val_file = [e["file"] for e in shards.read_manifest(tmp_path / "d")["shards"] if e["split"] == "val"][0]
    (tmp_path / "d" / val_file).unlink()
    with pytest.raises(shards.ShardError, match=f"{val_file}: listed in the manifest but missing"):
        shards.ShardDataset(tmp_path / "d", "val")
    with pytest.raises(shards.ShardError, match="no shards for split 'test'"):
        shards.ShardDataset(tmp_path / "d", "test")
    (tmp_path / "d" / "manifest.json").write_text("{")
    with pytest.raises(shards.ShardError, match="corrupt manifest"):
        shards.read_manifest(tmp_path / "d")


def test_incomplete_manifest_or_a_missing_shard_of_another_split_is_refused(tmp_path):
    # A writer that never finished: its manifest says so, and the data set is refused.
    p, c, s = samples(6)
    w = shards.ShardWriter(tmp_path / "partial", shard_size=4)
    w.add("train", p, c, s)  # one shard written, two samples buffered, no close()
    with pytest.raises(shards.ShardError, match="manifest is incomplete"):
        shards.ShardDataset(tmp_path / "partial", "train")
    # Opening train checks the val shards exist too (their checksums are left to opening val).
    write_dataset(tmp_path / "d")
    val_file = [e["file"] for e in shards.read_manifest(tmp_path / "d")["shards"] if e["split"] == "val"][0]
    (tmp_path / "d" / val_file).unlink()
    with pytest.raises(shards.ShardError, match=f"{val_file}: listed in the manifest but missing"):
        shards.ShardDataset(tmp_path / "d", "train", verify=False)


def test_dataset_exposes_the_map_resolution_of_its_patches(tmp_path):
    p, c, s = samples(5)
    with shards.ShardWriter(tmp_path / "a", shard_size=4, metadata={"config": {"resolution": 0.05}}) as w:
        w.add("train", p, c, s)
    assert shards.ShardDataset(tmp_path / "a", "train").map_resolution == 0.05
    write_dataset(tmp_path / "b")
    assert shards.ShardDataset(tmp_path / "b", "train").map_resolution is None


def test_resume_continues_numbering(tmp_path):
    p, c, s = samples(9)
    w = shards.ShardWriter(tmp_path, shard_size=4)
    w.add("train", p[:6], c[:6], s[:6])  # one shard written, two samples buffered, then "crash"
    man = json.loads((tmp_path / "manifest.json").read_text())
    assert not man["complete"] and man["counts"] == {"train": 4}
    w2 = shards.ShardWriter(tmp_path, shard_size=4)
    w2.add("train", p[4:], c[4:], s[4:])
    man = w2.close()
    assert man["complete"] and man["counts"] == {"train": 9}
    assert [e["file"] for e in man["shards"]] == [
        "train-00000.safetensors",
        "train-00001.safetensors",
        "train-00002.safetensors",
    ]
    ds = shards.ShardDataset(tmp_path, "train")
    assert np.allclose(ds.get_array("cost", range(9)).numpy(), c.numpy())
    assert not list(tmp_path.glob("*.tmp"))


@pytest.mark.parametrize(
    "args,match",
    [
        ((torch.zeros(2, 3, 4, 4), torch.zeros(2), torch.zeros(2)), "patches must be"),
        ((torch.zeros(2, 8, 4, 4), torch.zeros(3), torch.zeros(2)), "2 patches but 3 costs"),
        ((torch.zeros(2, 8, 4, 4), torch.tensor([0.0, float("nan")]), torch.zeros(2)), "finite"),
        ((torch.zeros(0, 8, 4, 4), torch.zeros(0), torch.zeros(0)), "no samples"),
    ],
)
def test_bad_samples_refused(tmp_path, args, match):
    w = shards.ShardWriter(tmp_path)
    with pytest.raises(ValueError, match=match):
        w.add("train", *args)
    with pytest.raises(ValueError, match="split"):
        w.add("training", torch.zeros(1, 8, 4, 4), torch.zeros(1), torch.zeros(1))
    w.add("train", torch.zeros(1, 8, 4, 4), torch.zeros(1), torch.zeros(1))
    with pytest.raises(ValueError, match="patch shape"):
        w.add("train", torch.zeros(1, 8, 5, 5), torch.zeros(1), torch.zeros(1))
