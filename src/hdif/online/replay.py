"""``hdif adapt``: replay recorded drives through the online learner, as the adapt node would
have learned while driving them (no ROS master).

Each bag's odometry, IMU and clouds go into a :class:`~hdif.online.samples.SampleStream` in stamp
order; the clouds fill the stream's own :class:`~hdif.mapping.LocalMap` through
:meth:`~hdif.online.samples.SampleStream.insert_cloud` (the costmap node's map, built the same
way), the extrinsics come from the bag's static transforms as in ``hdif dataset``. The learner's
rounds run in *drive time*: a round that is due starts only when the learner would be free, its
steps paced by the :class:`~hdif.online.learner.StepBudget` on a clock that the drive's stamps and
the budget's waits advance (evaluation is taken as instantaneous). So the versions that come out
are those the node would accept on the same drive with a learner as fast as this machine's, and
the wall time of each round is measured and printed with it.

Prints one JSON line per round and a summary; the learner's folder holds the versions, the
buffer and its state (a second run on the same folder resumes).
"""

from __future__ import annotations

import argparse
import heapq
import json
import logging
import math
import sys
import time
from pathlib import Path

import numpy as np

log = logging.getLogger(__name__)


class DriveClock:
    """Drive time: the newest stamp fed, or later while the learner's budget waits."""

    def __init__(self):
        self.stamp = -math.inf  # the drive's newest stamp
        self.busy_until = -math.inf  # when the learner's last round ended (budget waits included)

    def __call__(self) -> float:
        return max(self.stamp, self.busy_until)

    def sleep(self, seconds: float) -> None:
        self.busy_until = self() + seconds


def _events(motion, clouds):
    """Odometry, IMU and cloud records merged by stamp (each stream in its bag order)."""
    odom = (
        (float(t), 0, ("odom", i)) for i, t in enumerate(motion.odom_stamps)
    )  # ties: odometry first, so a cloud on an odometry stamp is covered
    imu = ((float(t), 1, ("imu", i)) for i, t in enumerate(motion.imu_stamps))
    cl = ((c.stamp, 2, ("cloud", c)) for c in clouds)
    for t, _, (kind, item) in heapq.merge(odom, imu, cl, key=lambda e: (e[0], e[1])):
        yield t, kind, item


def _extrinsics(motion, where: str):
    from hdif.learning.dataset import FrameTree

    tree = FrameTree(list(motion.static_transforms) + list(motion.tf_transforms), where)
    base = motion.base_frame
    if not motion.cloud_frame or motion.cloud_frame == motion.odom_frame:
        R_bc = t_bc = None
    else:
        R_bc, t_bc = tree.lookup(base, motion.cloud_frame)
    R_bi = tree.lookup(base, motion.imu_frame)[0] if motion.imu_frame else np.eye(3)
    return R_bc, t_bc, R_bi


def replay_bag(path, learner, profile, delay_m: float, clock: DriveClock, on_round) -> dict:
    """Feed one bag through a fresh stream and map into ``learner``; ``on_round(result, wall_s)``
    after each round. Returns the stream's report."""
    from hdif.cost import CostStats
    from hdif.mapping import LocalMap, LocalMapConfig
    from hdif.online.samples import SampleStream
    from hdif.ros import bags as bagio

    motion = bagio.read_motion(path, profile.topics)
    R_bc, t_bc, R_bi = _extrinsics(motion, str(path))
    cfg = learner.stream_config(profile.dataset)
    map_config = LocalMapConfig(resolution=cfg.resolution)
    stats = CostStats.from_dict(learner.cost_statistics)
    stream = SampleStream(profile.imu, stats, cfg, delay_m, map_config, R_base_imu=R_bi)
    local = LocalMap(map_config)
    waiting = []  # clouds the odometry does not cover yet (the node waits for odometry too)
    # Drive time runs on across bags (a simulator's bags may all start at the same stamp).
    first = float(motion.odom_stamps.min()) if motion.odom_stamps.size else 0.0
    offset = 0.0 if not math.isfinite(clock.stamp) else clock.stamp - first
    for t, kind, item in _events(motion, bagio.iter_clouds(path, profile.topics)):
        clock.stamp = max(clock.stamp, t + offset)
        if kind == "odom":
            stream.add_odometry(
                t, motion.odom_position[item], motion.odom_orientation[item], motion.odom_linear_velocity[item]
            )
        elif kind == "imu":
            stream.add_imu(t, motion.imu_linear_acceleration[item])
        else:
            waiting.append(item)
        if kind != "odom" or not waiting:
            continue
        # A cloud goes in once the odometry reaches past its stamp (the node waits for it too);
        # one the odometry does not cover then (a gap) is counted by the stream and dropped.
        due = [c for c in waiting if c.stamp < t]
        waiting = [c for c in waiting if c.stamp >= t]
        for c in due:
            stream.insert_cloud(local, c.xyz, c.rgb, c.stamp, R_bc, t_bc)
        _feed(learner, stream.cut(local), clock, on_round)
    _feed(learner, stream.cut(local, flush=True), clock, on_round, final=True)
    return dict(stream.report)


def _feed(learner, batch, clock: DriveClock, on_round, final: bool = False) -> None:
    learner.add(batch)
    while learner.due and (final or clock.stamp >= clock.busy_until):
        clock.busy_until = max(clock.busy_until, clock.stamp)
        t0 = time.perf_counter()
        result = learner.run_round()
        on_round(result, time.perf_counter() - t0, clock())


def build_parser() -> argparse.ArgumentParser:
    """The ``hdif adapt`` argument parser."""
    p = argparse.ArgumentParser(
        prog="hdif adapt",
        description="Replay drives (bags) through the online learner as the adapt node would learn "
        "while driving them; one JSON line per round, then a summary.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    p.add_argument("bags", nargs="+", metavar="BAG", help="ROS 1 bags, replayed in this order")
    p.add_argument("--model", required=True, help="starting checkpoint (the model the costmap runs)")
    p.add_argument("--prior-data", required=True, help="shard folder of the prior data set (train and val splits)")
    p.add_argument("--folder", required=True, help="the learner's folder: versions, buffer, state (resumed)")
    p.add_argument("--profile", default="sim_atv", help="data set profile (topics, IMU cost band)")
    p.add_argument("--config", help="YAML mapping of learner settings (hdif.online.learner.LearnerConfig keys)")
    p.add_argument("--delay-m", type=float, default=0.5, help="travel a sample waits before its patch is cut")
    p.add_argument("--threads", type=int, default=1, help="torch CPU threads (the node uses 1)")
    return p


def main(argv=None) -> int:
    """``hdif adapt``: 0, or 2 with a one-line error."""
    import torch

    from hdif.learning.checkpoint import CheckpointError
    from hdif.learning.dataset import DatasetError, load_dataset_profile
    from hdif.learning.shards import ShardDataset, ShardError
    from hdif.online.learner import LearnerConfig, OnlineLearner, StepBudget
    from hdif.ros.bags import BagError
    from hdif.yaml_files import YamlFileError, load_yaml_file

    args = build_parser().parse_args(argv)
    torch.set_num_threads(args.threads)
    clock = DriveClock()
    rounds = []

    def on_round(result, wall_s, drive_s):
        timing = {k: round(v, 3) for k, v in learner.last_timing.items()}
        row = dict(result.as_dict(), wall_s=round(wall_s, 3), drive_time=round(drive_s, 2), **timing)
        rounds.append(row)
        print(json.dumps(row), flush=True)

    try:
        cfg = LearnerConfig.from_dict(load_yaml_file(args.config) if args.config else None)
        profile = load_dataset_profile(args.profile)
        budget = StepBudget(cfg.steps_per_minute, clock=clock, sleep=clock.sleep)
        prior = (ShardDataset(args.prior_data, "train"), ShardDataset(args.prior_data, "val"))
        learner = OnlineLearner(args.model, args.folder, *prior, cfg, budget=budget)
        reports = [replay_bag(Path(b), learner, profile, args.delay_m, clock, on_round) for b in args.bags]
    except (ValueError, CheckpointError, ShardError, BagError, DatasetError, YamlFileError, OSError) as e:
        log.error("hdif adapt: error: %s", str(e).splitlines()[0] if str(e) else e)
        return 2
    learner.save()
    summary = dict(
        learner.report(), bags=len(args.bags), stream=reports, rounds_wall_s=sum(r["wall_s"] for r in rounds)
    )
    print(json.dumps({"summary": summary}), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
