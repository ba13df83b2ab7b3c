#!/usr/bin/env python3
"""PointCloud2 -> numpy throughput: hdif's structured-dtype reader vs sensor_msgs.point_cloud2.

Builds a 500k-point x, y, z, rgb cloud (plus a realistic padded variant with extra fields), then
times `hdif.ros.conversions.pointcloud2_to_xyzrgb` and, as the reference every ROS 1 user has,
`sensor_msgs.point_cloud2.read_points` (on a subset: it is a Python loop), and prints points/s and
the ratio. Run inside the catkin environment: `source tools/env.sh; python3 bench/bench_pointcloud.py`.
"""

import argparse
import time

import numpy as np
from sensor_msgs import point_cloud2
from sensor_msgs.msg import PointField

from hdif.ros.conversions import pointcloud2_to_xyzrgb, xyzrgb_to_pointcloud2


def best_of(fn, repeats):
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def padded_cloud(n, rng):
    """An Ouster-like layout: x y z pad intensity t reflectivity ring rgb, 48-byte points."""
    F = PointField
    fields = [
        F(name="x", offset=0, datatype=F.FLOAT32, count=1),
        F(name="y", offset=4, datatype=F.FLOAT32, count=1),
        F(name="z", offset=8, datatype=F.FLOAT32, count=1),
        F(name="intensity", offset=16, datatype=F.FLOAT32, count=1),
        F(name="t", offset=20, datatype=F.UINT32, count=1),
        F(name="ring", offset=26, datatype=F.UINT16, count=1),
        F(name="rgb", offset=32, datatype=F.FLOAT32, count=1),
    ]
    msg = xyzrgb_to_pointcloud2(np.zeros((0, 3), np.float32), None)
    msg.fields, msg.point_step, msg.width, msg.height = fields, 48, n, 1
    msg.row_step = 48 * n
    msg.data = rng.integers(0, 255, size=48 * n, dtype=np.uint8).tobytes()
    return msg


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--points", type=int, default=500_000)
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument(
        "--reference-points", type=int, default=50_000, help="subset size for the (slow) read_points reference"
    )
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    n = args.points
    xyz = rng.normal(size=(n, 3)).astype(np.float32)
    rgb = rng.integers(0, 256, size=(n, 3), dtype=np.uint8)
    cloud = xyzrgb_to_pointcloud2(xyz, rgb, "lidar")
    padded = padded_cloud(n, rng)

    t_ours = best_of(lambda: pointcloud2_to_xyzrgb(cloud), args.repeats)
    t_pad = best_of(lambda: pointcloud2_to_xyzrgb(padded), args.repeats)
    m = args.reference_points
    sub = xyzrgb_to_pointcloud2(xyz[:m], rgb[:m], "lidar")
    t_ref = best_of(lambda: np.array(list(point_cloud2.read_points(sub, ("x", "y", "z", "rgb")))), 3)
    ours_pps, pad_pps, ref_pps = n / t_ours, n / t_pad, m / t_ref
    print(f"cloud: {n} points, x y z rgb, 16-byte points")
    print(f"hdif pointcloud2_to_xyzrgb : {t_ours * 1e3:7.2f} ms  {ours_pps / 1e6:8.1f} M points/s")
    print(f"  padded 48-byte points    : {t_pad * 1e3:7.2f} ms  {pad_pps / 1e6:8.1f} M points/s")
    print(
        f"sensor_msgs read_points    : {m / ref_pps * n / m * 1e3:7.0f} ms* {ref_pps / 1e6:8.2f} M points/s"
        f"  (*extrapolated from {m} points)"
    )
    print(f"speed-up vs read_points    : {ours_pps / ref_pps:.0f}x")
    print(f"target >= 20 M points/s    : {'met' if ours_pps >= 20e6 else 'NOT met'}")


if __name__ == "__main__":
    main()
