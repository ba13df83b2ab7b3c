"""hdif adapt (hdif.online.replay): a synthetic drive bag replayed through the learner gives
samples, rounds and a summary, the same on a second run, and bad input is one line and rc 2."""

import json

import numpy as np
import pytest
import torch
from test_online_learner import TINY

from hdif import models
from hdif.learning import checkpoint as ckpt
from hdif.learning.shards import ShardWriter
from hdif.online import replay

try:
    import rosbag  # noqa: F401

    HAVE_BAGS = True
except ImportError:
    HAVE_BAGS = False

import bagfixtures as bf  # noqa: E402

pytestmark = pytest.mark.skipif(not HAVE_BAGS, reason="needs rosbag")

LEARNER = """
every_new: 20
steps: 2
batch_size: 8
lr: 1.0e-4
holdout_every: 2
segment_m: 5.0
guard_m: 0.2
guard_s: 0.0
min_holdout: 5
prior_val_limit: 16
buffer_capacity: 128
tolerance: 1.0
"""


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    root = tmp_path_factory.mktemp("replay")
    bag = root / "drive.bag"
    bf.write_drive_bag(bag, bf.Drive(duration_s=10.0, points_per_cloud=1500))
    torch.manual_seed(0)
    model = models.build_model(TINY).eval()
    stats = {"method": "minmax", "min": 0.0, "max": 5.0}
    ckpt.save_checkpoint(root / "start" / "model", model, cost_statistics=stats, map_resolution=0.05)
    rng = np.random.default_rng(0)
    with ShardWriter(root / "prior", shard_size=32) as w:
        for split, n in (("train", 32), ("val", 16)):
            w.add(split, rng.random((n, 8, 16, 16)).astype(np.float32), rng.random(n), rng.uniform(0, 3, n))
    (root / "learner.yaml").write_text(LEARNER)
    return root


def _args(root, folder):
    return [
        str(root / "drive.bag"),
        "--model",
        str(root / "start" / "model"),
        "--prior-data",
        str(root / "prior"),
        "--folder",
        str(folder),
        "--config",
        str(root / "learner.yaml"),
    ]


def _rounds(out: str):
    rows = [json.loads(line) for line in out.splitlines() if line.startswith("{")]
    return [r for r in rows if "round" in r], [r["summary"] for r in rows if "summary" in r][0]


def test_a_replayed_drive_gives_rounds_and_the_same_again(inputs, tmp_path, capsys):
    assert replay.main(_args(inputs, tmp_path / "a")) == 0
    rounds, summary = _rounds(capsys.readouterr().out)
    assert summary["train samples"] > 0 and summary["held-out samples"] > 0
    assert rounds and summary["rounds"] == len(rounds)
    assert summary["steps taken"] == 2 * len(rounds)
    assert replay.main(_args(inputs, tmp_path / "b")) == 0
    again, _ = _rounds(capsys.readouterr().out)
    keep = ("round", "new_mse", "new_mse_incumbent", "prior_mse", "accepted", "version", "sha256", "drive_time")
    assert [{k: r[k] for k in keep} for r in again] == [{k: r[k] for k in keep} for r in rounds]


def test_a_missing_prior_data_set_is_one_line_and_rc_2(inputs, tmp_path, caplog):
    args = _args(inputs, tmp_path / "l")
    args[args.index("--prior-data") + 1] = str(tmp_path / "nowhere")
    assert replay.main(args) == 2
    errors = [r.getMessage() for r in caplog.records if r.levelname == "ERROR"]
    assert len(errors) == 1 and "\n" not in errors[0] and "hdif adapt" in errors[0]
