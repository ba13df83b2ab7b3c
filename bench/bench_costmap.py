#!/usr/bin/env python3
"""End-to-end costmap timing on the full 600 x 600 (12 m at 0.02 m) local map, both inference paths.

One cycle of costmap_node's work, minus ROS transport: insert a registered cloud into the local
map, read the 8 layers, predict ``cost`` + four ``cost_v<speed>`` layers at the robot's heading,
build and serialise the hdif/GridMap message. Paths, in one process on the same map:

- dense: hdif's one-pass DenseCostNet (bf16 autocast where the CPU supports it);
- patch @ 0.4 m: the reference implementation's setting, 30 x 30 = 900 ResNet18 patches;
- patch @ 0.2 m: the paper's text, 60 x 60 = 3600 patches (timed on a subset, extrapolated).

Weights are random: timing does not depend on them. Prints, per cycle, wall ms and CPU ms
(time.process_time, all threads), Hz and the speed-up of dense over each per-patch setting, on
CPU time, with the load average before and after: on a shared machine wall time is inflated by
other jobs, while the CPU time of the 1-thread dense row bounds what one idle core would take.
`python3 bench/bench_costmap.py [--repeats N] [--no-bf16] [--threads T] [--int8]`

``--int8``: the far view also with the shipped model (``--model``) in fp32 and in int8 (its
``<model>.int8.json``, ``hdif quantize``), on the same map in this process, rounds alternating
between the two: far-view Hz of each and the int8 / fp32 ratio, at ``--threads`` and at 1 thread.
"""

import argparse
import io
import math
import os
import time

import numpy as np
import torch

from hdif.infer import CostmapPredictor
from hdif.mapping import LocalMap, LocalMapConfig, far_view_config
from hdif.models import build_model
from hdif.sparse_fill import FillConfig, apply_fill


def synthetic_cloud(rng, n, x, y, ahead=10.0):
    """A ground cloud ahead of the robot with some texture, in the odom frame."""
    px = x + rng.uniform(-1.5, ahead, n)
    py = y + rng.uniform(-6.0, 6.0, n)
    pz = 0.05 * np.sin(px * 3.0) * np.cos(py * 2.0) + rng.normal(0, 0.01, n)
    rgb = rng.integers(0, 255, (n, 3), dtype=np.uint8)
    return np.stack([px, py, pz], axis=1).astype(np.float32), rgb


def time_cycle(local_map, predictor, cloud, pose, speed, publish, repeats, fill=None):
    """Best of ``repeats`` cycles: (wall s, CPU s, {part: wall s}); best by CPU time, which other
    jobs on the machine disturb least. ``fill`` (a FillConfig): the far view's sparse-cell fill,
    timed with the layers."""
    best = (math.inf, math.inf)
    parts = {}
    for k in range(repeats):
        c0 = time.process_time()
        t0 = time.perf_counter()
        local_map.insert(cloud[0], cloud[1], pose=(pose[0] + 0.02 * k, pose[1], pose[2], 0.0))
        t1 = time.perf_counter()
        layers = local_map.layers()
        if fill is not None:
            layers = apply_fill(layers, local_map.counts(), fill, local_map.geometry, pose, predictor.view_size)
        t2 = time.perf_counter()
        # The heading changes every cycle, as it does on a robot (no sampling grid is reused).
        res = predictor.predict(layers, local_map.geometry, (pose[0] + 0.02 * k, pose[1], pose[2] + 0.01 * k), speed)
        t3 = time.perf_counter()
        if publish is not None:
            publish(res.layers, local_map.geometry)
        t4 = time.perf_counter()
        cpu = time.process_time() - c0
        if cpu < best[1]:
            best = (t4 - t0, cpu)
            parts = {"insert": t1 - t0, "layers": t2 - t1, "predict": t3 - t2, "message": t4 - t3}
    return best[0], best[1], parts


def parse_args():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--points", type=int, default=100_000, help="points per cloud")
    ap.add_argument("--no-bf16", action="store_true")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--resolution", type=float, default=0.02, help="map cell (m): 0.02 the paper's, 0.05 the sim's")
    ap.add_argument("--fill-radius", type=float, default=0.3, help="far view's sparse-cell fill radius (m)")
    ap.add_argument("--fill-from", type=float, default=6.0, help="far view: fill only cells this far ahead (m)")
    ap.add_argument("--no-patch", action="store_true", help="skip the (slow) per-patch rows")
    ap.add_argument("--int8", action="store_true", help="far view: the shipped model in fp32 and int8, and the ratio")
    ap.add_argument("--model", default=None, help="--int8: checkpoint with a <model>.int8.json (default: shipped)")
    ap.add_argument("--rounds", type=int, default=2, help="--int8: alternating fp32 / int8 rounds (best of each)")
    ap.add_argument(
        "--patch-subset",
        type=int,
        default=2,
        help="per-patch @0.2 m is timed on a map 1/N^2 the area and scaled (it is slow)",
    )
    return ap.parse_args()


def message_publisher():
    """A function that builds and serialises the hdif/GridMap message, or None without a devel space."""
    try:
        from hdif.ros.conversions import gridmap_from_arrays
    except ImportError:  # no devel space: time without the message
        return None

    def publish(layers, geometry):
        gridmap_from_arrays(layers, geometry, "odom").serialize(io.BytesIO())

    return publish


def time_both_thread_counts(lm, predictor, cloud, pose, publish, a, fill=None):
    """A warm-up cycle, then the best cycle with a.threads torch threads and with 1 (threads restored)."""
    time_cycle(lm, predictor, cloud, pose, 4.0, publish, 1, fill)  # warm-up (oneDNN kernel selection, shapes)
    many = time_cycle(lm, predictor, cloud, pose, 4.0, publish, a.repeats, fill)
    torch.set_num_threads(1)
    one = time_cycle(lm, predictor, cloud, pose, 4.0, publish, a.repeats, fill)
    torch.set_num_threads(a.threads)
    return many, one


def time_patches(lm, cfg, cloud, pose, publish, a, patch04, patch02):
    """The per-patch rows: 0.4 m stride on the map; 0.2 m stride on a map 1/N^2 the area, scaled by
    the number of patches. ((wall, CPU, parts) at 0.4 m, (wall, CPU) at 0.2 m, 0.2 m patch count)."""
    p04 = time_cycle(lm, patch04, cloud, pose, 4.0, publish, max(1, a.repeats // 3))
    n = a.patch_subset
    small_cfg = LocalMapConfig(
        resolution=cfg.resolution, length_x=cfg.length_x / n, length_y=cfg.length_y / n, lookahead=cfg.lookahead / n
    )
    lm_small = LocalMap(small_cfg)
    lm_small.insert(*cloud, pose=(*pose[:2], pose[2], 0.0))
    t_small, c_small, _ = time_cycle(lm_small, patch02, cloud, pose, 4.0, None, 1)
    ri, ci = patch02.query_lattice(lm.geometry)
    ri_s, ci_s = patch02.query_lattice(lm_small.geometry)
    scale = (len(ri) * len(ci)) / (len(ri_s) * len(ci_s))
    return p04, (t_small * scale, c_small * scale), len(ri) * len(ci)


def row(name, t, c, parts=None):
    extra = "" if not parts else "  (wall: " + ", ".join(f"{k} {v * 1e3:.0f}" for k, v in parts.items()) + " ms)"
    print(f"{name:<36} wall {t * 1e3:8.1f} ms  CPU {c * 1e3:8.1f} ms  {1.0 / t:6.2f} Hz{extra}")


def main():
    a = parse_args()
    torch.set_num_threads(a.threads)
    torch.manual_seed(0)
    rng = np.random.default_rng(0)
    cfg = LocalMapConfig(resolution=a.resolution)  # 12 x 12 m at 0.02 m: 600 x 600
    pose = (0.0, 0.0, 0.35)
    speeds = (3.0, 5.0, 7.0, 10.0)
    bf16 = None if not a.no_bf16 else False
    cloud = synthetic_cloud(rng, a.points, *pose[:2])
    publish = message_publisher()

    dense = CostmapPredictor(build_model({"type": "dense-fourier-vel"}), speeds, method="dense", autocast=bf16)
    patch_model = build_model({"type": "patch-fourier-vel"})
    patch04 = CostmapPredictor(patch_model, speeds, method="patch", stride_m=0.4, autocast=bf16)
    patch02 = CostmapPredictor(patch_model, speeds, method="patch", stride_m=0.2, autocast=bf16)

    lm = LocalMap(cfg)
    lm.insert(*cloud, pose=(*pose[:2], pose[2], 0.0))
    load0 = os.getloadavg()[0]
    print(
        f"map {cfg.rows} x {cfg.cols} at {cfg.resolution} m, {a.points} points per cloud, "
        f"{len(speeds)} speed layers, torch threads {a.threads}, bf16 {dense.autocast}, "
        f"load average {load0:.2f} on {os.cpu_count()} cores"
    )
    (t_dense, c_dense, p_dense), (t_dense1, c_dense1, p_dense1) = time_both_thread_counts(
        lm, dense, cloud, pose, publish, a
    )
    # The far view: the map reaching 3.5 m/s x 5 s (+ 1 m) ahead, sparse cells filled (0.3 m), the
    # same number of points spread over it; timed right after the reference, in this process.
    far_cfg, far_view = far_view_config(cfg, 3.5, 5.0)
    dense_far = CostmapPredictor(dense.model, speeds, method="dense", autocast=bf16, view_size=far_view)
    far_fill = FillConfig(a.fill_radius, 0.01, a.fill_from)
    far_cloud = synthetic_cloud(rng, a.points, *pose[:2], ahead=far_cfg.length_x - 2.0)
    lm_far = LocalMap(far_cfg)
    lm_far.insert(*far_cloud, pose=(*pose[:2], pose[2], 0.0))
    (t_far, c_far, p_far), (t_far1, c_far1, p_far1) = time_both_thread_counts(
        lm_far, dense_far, far_cloud, pose, publish, a, far_fill
    )

    row(f"dense (hdif), {a.threads} threads", t_dense, c_dense, p_dense)
    row("dense (hdif), 1 thread", t_dense1, c_dense1, p_dense1)
    far_name = f"far {far_cfg.rows}x{far_cfg.cols}, view {far_view[0]:g}x{far_view[1]:g} m, fill"
    row(f"{far_name}, {a.threads} thr", t_far, c_far, p_far)
    row(f"{far_name}, 1 thr", t_far1, c_far1, p_far1)
    print(
        f"far view / reference ({a.threads} threads): wall {t_far / t_dense:.2f}x, CPU {c_far / c_dense:.2f}x; "
        f"(1 thread): wall {t_far1 / t_dense1:.2f}x, CPU {c_far1 / c_dense1:.2f}x"
    )
    print(
        f"far view >= 10 Hz end to end: wall {'met' if t_far <= 0.1 else 'NOT met'} ({1.0 / t_far:.1f} Hz, "
        f"{a.threads} threads); 1 thread, CPU time {c_far1 * 1e3:.0f} ms: {'met' if c_far1 <= 0.1 else 'NOT met'}"
    )
    if a.int8:
        print_int8_rows(lm_far, dense_far, far_cloud, pose, publish, a, far_fill)
    if not a.no_patch:
        print_patch_rows(lm, cfg, cloud, pose, publish, a, patch04, patch02, t_dense, c_dense)
    print(
        f"dense >= 10 Hz end to end: wall {'met' if t_dense <= 0.1 else 'NOT met'} at load {load0:.2f}; "
        f"1 thread, CPU time {c_dense1 * 1e3:.0f} ms per cycle: {'met' if c_dense1 <= 0.1 else 'NOT met'} on one core"
    )
    print(f"load average after: {os.getloadavg()[0]:.2f}")


def print_int8_rows(lm, reference, cloud, pose, publish, a, fill):
    """The far view with the shipped model in fp32 (the default precision on this CPU: bf16 where
    it has it) and in int8, alternating rounds on the same map: rows, Hz and the ratios."""
    from pathlib import Path

    from hdif.learning.checkpoint import load_checkpoint
    from hdif.quantize import calibration_path

    path = a.model or str(Path(__file__).resolve().parents[1] / "models" / "dense_sim_atv")
    model, _, _ = load_checkpoint(path)
    kw = {"speeds": reference.speeds, "method": "dense", "view_size": reference.view_size}
    base = CostmapPredictor(model, autocast=reference.autocast, **kw)
    int8 = CostmapPredictor(model, precision="int8", int8_calibration=calibration_path(path), **kw)
    best = {}
    for _ in range(max(1, a.rounds)):
        for name, p in ((base.precision, base), ("int8", int8)):
            got = time_both_thread_counts(lm, p, cloud, pose, publish, a, fill)
            prev = best.get(name)
            # Best by CPU time, per thread count, over the rounds.
            best[name] = got if prev is None else tuple(min(x, y, key=lambda r: r[1]) for x, y in zip(got, prev))
    for name, ((t, c, parts), (t1, c1, parts1)) in best.items():
        row(f"far, shipped model, {name}, {a.threads} thr", t, c, parts)
        row(f"far, shipped model, {name}, 1 thr", t1, c1, parts1)
    (t32, c32, p32), (t32_1, c32_1, p32_1) = best[base.precision]
    (t8, c8, p8), (t8_1, c8_1, p8_1) = best["int8"]
    print(
        f"far view int8 / {base.precision} ({a.threads} threads): {1 / t8:.2f} Hz vs {1 / t32:.2f} Hz wall, "
        f"speed-up {t32 / t8:.2f}x wall, {c32 / c8:.2f}x CPU, predict {p32['predict'] / p8['predict']:.2f}x; "
        f"(1 thread): {t32_1 / t8_1:.2f}x wall, {c32_1 / c8_1:.2f}x CPU, predict {p32_1['predict'] / p8_1['predict']:.2f}x"
    )
    print(
        f"far view >= 10 Hz end to end with int8: wall {'met' if t8 <= 0.1 else 'NOT met'} ({1.0 / t8:.1f} Hz, "
        f"{a.threads} threads, load {os.getloadavg()[0]:.2f}); 1 thread, CPU time {c8_1 * 1e3:.0f} ms: "
        f"{'met' if c8_1 <= 0.1 else 'NOT met'}"
    )


def print_patch_rows(lm, cfg, cloud, pose, publish, a, patch04, patch02, t_dense, c_dense):
    """Time the per-patch settings and print their rows and dense's speed-up over them."""
    (t_p04, c_p04, p_p04), (t_p02, c_p02), n02 = time_patches(lm, cfg, cloud, pose, publish, a, patch04, patch02)
    r4, c4 = patch04.query_lattice(lm.geometry)
    n = a.patch_subset
    row(f"per-patch, 0.4 m stride ({len(r4) * len(c4)})", t_p04, c_p04, p_p04)
    row(f"per-patch, 0.2 m stride ({n02})*", t_p02, c_p02)
    print(f"  * extrapolated from a map 1/{n * n} the area")
    print(f"speed-up dense vs 900 patches (CPU time) : {c_p04 / c_dense:.1f}x   (wall {t_p04 / t_dense:.1f}x)")
    print(f"speed-up dense vs 0.2 m stride (CPU time): {c_p02 / c_dense:.1f}x   (wall {t_p02 / t_dense:.1f}x)")


if __name__ == "__main__":
    main()
