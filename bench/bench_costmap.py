#!/usr/bin/env python3
"""End-to-end costmap timing on the full 600 x 600 (12 m at 0.02 m) local map, both inference paths.

One cycle of costmap_node's work, minus ROS transport: insert a registered cloud into the local
map, read the 8 layers, predict ``cost`` + four ``cost_v<speed>`` layers at the robot's heading,
build and serialise the hdif/GridMap message. Paths, in one process on the same map:

- dense: hdif's one-pass DenseCostNet (bf16 autocast where the CPU supports it);
- patch @ 0.4 m: the reference implementation's setting, 30 x 30 = 900 ResNet18 patches;
- patch @ 0.2 m: the paper's text, 60 x 60 = 3600 patches (timed on a subset, extrapolated).

Weights are random: timing does not depend on them. Prints ms per cycle, Hz and the speed-up of
dense over each per-patch setting. `python3 bench/bench_costmap.py [--repeats N] [--no-bf16]`
"""
import argparse
import io
import math
import time

import numpy as np
import torch

from hdif.infer import CostmapPredictor
from hdif.mapping import LocalMap, LocalMapConfig
from hdif.models import build_model


def synthetic_cloud(rng, n, x, y):
    """A ground cloud ahead of the robot with some texture, in the odom frame."""
    px = x + rng.uniform(-1.5, 10.0, n)
    py = y + rng.uniform(-6.0, 6.0, n)
    pz = 0.05 * np.sin(px * 3.0) * np.cos(py * 2.0) + rng.normal(0, 0.01, n)
    rgb = rng.integers(0, 255, (n, 3), dtype=np.uint8)
    return np.stack([px, py, pz], axis=1).astype(np.float32), rgb


def time_cycle(local_map, predictor, cloud, pose, speed, publish, repeats):
    best = math.inf
    parts = {}
    for k in range(repeats):
        t0 = time.perf_counter()
        local_map.insert(cloud[0], cloud[1], pose=(pose[0] + 0.02 * k, pose[1], pose[2], 0.0))
        t1 = time.perf_counter()
        layers = local_map.layers()
        t2 = time.perf_counter()
        res = predictor.predict(layers, local_map.geometry, (pose[0] + 0.02 * k, pose[1], pose[2]), speed)
        t3 = time.perf_counter()
        if publish is not None:
            publish(res.layers, local_map.geometry)
        t4 = time.perf_counter()
        if t4 - t0 < best:
            best = t4 - t0
            parts = {"insert": t1 - t0, "layers": t2 - t1, "predict": t3 - t2, "message": t4 - t3}
    return best, parts


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--points", type=int, default=100_000, help="points per cloud")
    ap.add_argument("--no-bf16", action="store_true")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--patch-subset", type=int, default=2,
                    help="per-patch @0.2 m is timed on a map 1/N^2 the area and scaled (it is slow)")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = LocalMapConfig()  # 12 x 12 m at 0.02 m: 600 x 600
    pose = (0.0, 0.0, 0.35)
    speeds = (3.0, 5.0, 7.0, 10.0)
    bf16 = None if not a.no_bf16 else False
    cloud = synthetic_cloud(rng, a.points, *pose[:2])

    try:
        from hdif.ros.conversions import gridmap_from_arrays

        def publish(layers, geometry):
            gridmap_from_arrays(layers, geometry, "odom").serialize(io.BytesIO())
    except ImportError:  # no devel space: time without the message
        publish = None

    dense = CostmapPredictor(build_model({"type": "dense-fourier-vel"}), speeds, method="dense", autocast=bf16)
    patch_model = build_model({"type": "patch-fourier-vel"})
    patch04 = CostmapPredictor(patch_model, speeds, method="patch", stride_m=0.4, autocast=bf16)
    patch02 = CostmapPredictor(patch_model, speeds, method="patch", stride_m=0.2, autocast=bf16)

    lm = LocalMap(cfg)
    lm.insert(*cloud, pose=(*pose[:2], pose[2], 0.0))
    print(f"map {cfg.rows} x {cfg.cols} at {cfg.resolution} m, {a.points} points per cloud, "
          f"{len(speeds)} speed layers, torch threads {a.threads}, bf16 {dense.autocast}")
    t_dense, p_dense = time_cycle(lm, dense, cloud, pose, 4.0, publish, a.repeats)
    t_p04, p_p04 = time_cycle(lm, patch04, cloud, pose, 4.0, publish, max(1, a.repeats // 3))
    # 0.2 m stride on a smaller map (same cell size), scaled by the number of patches.
    n = a.patch_subset
    small_cfg = LocalMapConfig(length_x=cfg.length_x / n, length_y=cfg.length_y / n, lookahead=cfg.lookahead / n)
    lm_small = LocalMap(small_cfg)
    lm_small.insert(*cloud, pose=(*pose[:2], pose[2], 0.0))
    t_small, _ = time_cycle(lm_small, patch02, cloud, pose, 4.0, None, 1)
    ri, ci = patch02.query_lattice(lm.geometry)
    ri_s, ci_s = patch02.query_lattice(lm_small.geometry)
    t_p02 = t_small * (len(ri) * len(ci)) / (len(ri_s) * len(ci_s))

    def row(name, t, parts=None):
        extra = "" if not parts else "  (" + ", ".join(f"{k} {v * 1e3:.0f}" for k, v in parts.items()) + " ms)"
        print(f"{name:<34} {t * 1e3:9.1f} ms  {1.0 / t:7.2f} Hz{extra}")

    row("dense (hdif)", t_dense, p_dense)
    row("per-patch, 0.4 m stride (900)", t_p04, p_p04)
    row(f"per-patch, 0.2 m stride ({len(ri) * len(ci)})*", t_p02)
    print("  * extrapolated from a map 1/%d the area" % (n * n))
    print(f"speed-up dense vs 900 patches : {t_p04 / t_dense:.1f}x")
    print(f"speed-up dense vs 0.2 m stride: {t_p02 / t_dense:.1f}x")
    print(f"dense >= 10 Hz end to end     : {'met' if 1.0 / t_dense >= 10 else 'NOT met'}")


if __name__ == "__main__":
    main()
