#!/usr/bin/env python3
"""Dataset build throughput (``hdif dataset``) on a generated bag, against just reading that bag.

The bag (test/unit/bagfixtures.py) is a drive at the paper's 3.5 m/s target speed with the proving
ground ATV's sensor rates: 10 Hz clouds of 7200 colourised points (32 beams x 225 azimuths),
100 Hz IMU, 50 Hz odometry. The build uses the sim_atv profile's defaults (0.02 m cells, 64 x 64
patches every 20 cm, 2:1 balance, 20 % val). Reported: samples written per second, bag seconds per
second (overall, planning included) and the ratio of the build time to the time it takes only to
read every cloud out of the bag (rosbag + PointCloud2 decoding), the floor for any builder.

Single core: BLAS/OpenMP threads are pinned to 1. Run: `source tools/env.sh && python3
bench/bench_dataset.py [--seconds 60]` (or via tools/bench.sh).
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test" / "unit"))

import bagfixtures as bf  # noqa: E402

from hdif.learning import dataset as ds  # noqa: E402
from hdif.ros.bags import TopicConfig, iter_clouds  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="drive duration (s)")
    ap.add_argument("--points", type=int, default=7200, help="points per cloud")
    ap.add_argument("--bags", type=int, default=1, help="bags (drives with different seeds) to build from")
    ap.add_argument("--jobs", type=int, default=1, help="hdif dataset --jobs")
    args = ap.parse_args()
    torch_threads()
    with tempfile.TemporaryDirectory() as tmp:
        bags = [Path(tmp) / f"drive{k}.bag" for k in range(max(args.bags, 1))]
        bag = bags[0]
        t0 = time.perf_counter()
        for k, b in enumerate(bags):
            drive = bf.Drive(
                duration_s=args.seconds, speed=3.5, yaw_rate=0.03, imu_hz=100.0, points_per_cloud=args.points, seed=k
            )
            bf.write_drive_bag(b, drive)
        t_write = time.perf_counter() - t0
        size_mb = bag.stat().st_size / 1e6

        t0 = time.perf_counter()
        n_clouds = n_points = 0
        for c in iter_clouds(bag, TopicConfig()):
            n_clouds += 1
            n_points += len(c.xyz)
        t_read = time.perf_counter() - t0

        profile = ds.load_dataset_profile("sim_atv")
        t0 = time.perf_counter()
        man = ds.build_dataset(
            [str(b) for b in bags],
            profile,
            Path(tmp) / "out",
            profile.dataset,
            show_progress=False,
            log=lambda m: None,
            jobs=args.jobs,
        )
        t_build = time.perf_counter() - t0
        n = sum(man["counts"].values())
        timing = man["_timing"]
        print(
            f"{len(bags)} bag(s), --jobs {args.jobs}; each: {args.seconds:.0f} s drive at {drive.speed} m/s, {n_clouds} clouds x {args.points} points, "
            f"{size_mb:.0f} MB (written in {t_write:.1f} s)"
        )
        print(
            f"read clouds only (first bag):  {t_read:6.2f} s  ({n_points / t_read / 1e6:.2f} M points/s, "
            f"{args.seconds / t_read:.1f} bag-s/s)"
        )
        print(
            f"hdif dataset:      {t_build:6.2f} s  (plan {timing['plan_s']:.2f} s, crop+write {timing['crop_s']:.2f} s)"
        )
        print(f"  samples written: {n} ({man['counts']}); candidates {man['metadata']['plan']['candidates']}")
        print(f"  throughput:      {n / t_build:.1f} samples/s, {len(bags) * args.seconds / t_build:.2f} bag-s/s")
        print(f"  build / read-only time: {t_build / (len(bags) * t_read):.2f}x")
        rep = man["metadata"]["bags"][0]["report"]
        print(f"  aggregated maps: {rep['chunks']} chunks, at most {rep['peak_map_mib']:.0f} MiB live at once")


def torch_threads():
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:  # pragma: no cover
        pass


if __name__ == "__main__":
    main()
