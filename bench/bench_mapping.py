#!/usr/bin/env python3
"""BEV mapping and patch extraction throughput, against straightforward references in the same run.

- Local map: a robot drives at 5 m/s with a 10 Hz, 200k-point colourised cloud in its 12 x 12 m,
  0.02 m (600 x 600) local map; every frame scrolls the map and inserts the cloud. Reported as
  points/s (insert + scroll) against the textbook NumPy version (np.add.at for count / sums / sums of
  squares, min/max via ufunc.at), which is also numerically unstable for the variance.
- Aggregated map: the same clouds into the tiled map.
- Patches: 900 rotated 2 x 2 m, 64 x 64 patches (the reference inference's 30 x 30 grid) from one
  local map, against a per-patch, per-channel scipy.ndimage.map_coordinates loop (run on a subset).

Single core: BLAS/OpenMP threads are pinned to 1 (the mapping code is single-threaded NumPy anyway).
Run: `PYTHONPATH=src .venv/bin/python bench/bench_mapping.py` (or via tools/bench.sh).
"""

import os

for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ.setdefault(var, "1")

import argparse  # noqa: E402
import math  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402
from scipy.ndimage import map_coordinates  # noqa: E402

from hdif.mapping import AggregatedMap, LocalMap  # noqa: E402
from hdif.patches import extract_patches, extract_patches_torch, patch_world_positions  # noqa: E402


def make_frames(n_frames, n_points, rng, speed=5.0, rate=10.0):
    """Robot poses along a gentle curve and clouds in front of it (odom frame)."""
    frames = []
    for k in range(n_frames):
        s = k * speed / rate
        yaw = 0.05 * s
        x, y = s * math.cos(0.5 * yaw), s * math.sin(0.5 * yaw)
        fwd = rng.uniform(-1.5, 9.5, n_points)
        left = rng.uniform(-5.5, 5.5, n_points)
        xyz = np.empty((n_points, 3), np.float32)
        xyz[:, 0] = x + fwd * math.cos(yaw) - left * math.sin(yaw)
        xyz[:, 1] = y + fwd * math.sin(yaw) + left * math.cos(yaw)
        xyz[:, 2] = rng.normal(0.0, 0.2, n_points)
        rgb = rng.integers(0, 256, (n_points, 3), dtype=np.uint8)
        frames.append(((x, y, yaw, 0.0), xyz, rgb))
    return frames


class NaiveLocalMap:
    """The textbook version: ufunc.at everywhere, variance from sums of squares, copy-scroll."""

    def __init__(self, res=0.02, n=600, lookahead=4.0):
        self.res, self.n, self.lookahead = res, n, lookahead
        self.a = np.zeros((7, n * n))  # count, r, g, b, sum z, sum z^2, (unused)
        self.mn = np.full(n * n, np.inf)
        self.mx = np.full(n * n, -np.inf)
        self.ex = self.ey = None

    def insert(self, pose, xyz, rgb):
        x, y, yaw, _ = pose
        ex = round((x + self.lookahead * math.cos(yaw)) / self.res + self.n / 2)
        ey = round((y + self.lookahead * math.sin(yaw)) / self.res + self.n / 2)
        if self.ex is not None and (ex, ey) != (self.ex, self.ey):
            dr, dc = ex - self.ex, ey - self.ey
            for arr, fill in ((self.a, 0.0), (self.mn, np.inf), (self.mx, -np.inf)):
                v = arr.reshape(-1, self.n, self.n)
                v[:] = np.roll(v, (dr, dc), axis=(1, 2))
                if dr > 0:
                    v[:, :dr] = fill
                elif dr < 0:
                    v[:, dr:] = fill
                if dc > 0:
                    v[:, :, :dc] = fill
                elif dc < 0:
                    v[:, :, dc:] = fill
        self.ex, self.ey = ex, ey
        ok = np.isfinite(xyz).all(axis=1)
        p = xyz[ok].astype(np.float64)
        r = np.floor(ex - p[:, 0] / self.res).astype(np.int64)
        c = np.floor(ey - p[:, 1] / self.res).astype(np.int64)
        ins = (r >= 0) & (r < self.n) & (c >= 0) & (c < self.n)
        idx = r[ins] * self.n + c[ins]
        z = p[ins, 2]
        col = rgb[ok][ins]
        np.add.at(self.a[0], idx, 1.0)
        for ch in range(3):
            np.add.at(self.a[1 + ch], idx, col[:, ch])
        np.add.at(self.a[4], idx, z)
        np.add.at(self.a[5], idx, z * z)
        np.minimum.at(self.mn, idx, z)
        np.maximum.at(self.mx, idx, z)


def naive_patches(layers, geom, poses, size_m=2.0, px=64):
    """One map_coordinates call per patch and channel (order 1), NaN -> propagate as the map has."""
    x, y = patch_world_positions(poses, size_m, px)
    out = np.empty((len(poses), 8, px, px), np.float32)
    names = list(layers)
    for k in range(len(poses)):
        fr = (geom.center_x + 0.5 * geom.length_x - x[k]) / geom.resolution - 0.5
        fc = (geom.center_y + 0.5 * geom.length_y - y[k]) / geom.resolution - 0.5
        for ch, name in enumerate(names):
            out[k, ch] = map_coordinates(layers[name], [fr, fc], order=1, mode="constant", cval=np.nan)
    return out


CPU_TIME = {}


def timed(fn, repeats=1):
    """Best of ``repeats`` runs: the machine is shared, the minimum is the least disturbed run.

    Returns wall time; the best process CPU time of the same runs is kept in CPU_TIME[fn] too: with
    every library single-threaded it is the time on one core, which other users' load inflates
    far less than wall time (they take the core away, they do not add to our CPU time)."""
    best, best_cpu, out = float("inf"), float("inf"), None
    for _ in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        out = fn()
        best = min(best, time.perf_counter() - t0)
        best_cpu = min(best_cpu, time.process_time() - c0)
    CPU_TIME["last"] = best_cpu
    return best, out


def run_local(frames):
    m = LocalMap()
    for pose, xyz, rgb in frames:
        m.insert(xyz, rgb, pose=pose)
    return m


def run_naive(frames):
    m = NaiveLocalMap()
    for pose, xyz, rgb in frames:
        m.insert(pose, xyz, rgb)
    return m


def run_agg(frames):
    m = AggregatedMap(tile_cells=256)
    for pose, xyz, rgb in frames:
        m.insert(xyz, rgb, base_z=pose[3])
    return m


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=20)
    ap.add_argument("--points", type=int, default=200_000)
    ap.add_argument("--patches", type=int, default=900)
    ap.add_argument("--repeats", type=int, default=3, help="best of this many runs per measurement")
    args = ap.parse_args()
    rng = np.random.default_rng(0)
    frames = make_frames(args.frames, args.points, rng)

    print(
        f"load average before: {os.getloadavg()[0]:.2f} on {os.cpu_count()} cores "
        "(throughput by wall time; [by process CPU time] in brackets)"
    )
    local, layers = bench_maps(frames, args)
    g = local.geometry
    poses = patch_poses(frames[-1][0], args.patches)
    P, R, n_ref = bench_patches(layers, g, poses, args.repeats)
    bench_torch_patches(layers, g, poses, args.repeats)
    # bilinear channels only: the reference interpolates the unknown mask, hdif takes the nearest cell
    R, Pc = R[:, :7], P[:n_ref, :7]
    both = np.isfinite(R) & np.isfinite(Pc)
    print(
        f"  agreement where both defined: max |diff| = {np.max(np.abs(R[both] - Pc[both])):.2e}; "
        f"reference leaves {np.isnan(R[:, 0]).mean() * 100:.1f}% NaN pixels, hdif {np.isnan(Pc[:, 0]).mean() * 100:.1f}%"
    )


def bench_maps(frames, args):
    """Time and print the local map, its reference and the aggregated map; returns (local map, its layers)."""
    n_pts = args.frames * args.points
    rep = args.repeats
    t_local, local = timed(lambda: run_local(frames), rep)
    c_local = CPU_TIME["last"]
    t_naive, _ = timed(lambda: run_naive(frames), rep)
    c_naive = CPU_TIME["last"]
    t_agg, agg = timed(lambda: run_agg(frames), rep)
    c_agg = CPU_TIME["last"]
    t_layers, layers = timed(local.layers, rep)

    print(f"mapping ({args.frames} frames x {args.points} points, 600 x 600 local map, 1 core)")
    print(
        f"  hdif LocalMap insert+scroll : {n_pts / t_local / 1e6:7.2f} M points/s [{n_pts / c_local / 1e6:6.2f}]"
        f"  ({local.n_scrolls} scrolls)"
    )
    print(
        f"  naive ufunc.at reference    : {n_pts / t_naive / 1e6:7.2f} M points/s [{n_pts / c_naive / 1e6:6.2f}]"
        f"  -> hdif is {t_naive / t_local:.1f}x [{c_naive / c_local:.1f}x] faster"
    )
    print(
        f"  hdif AggregatedMap insert   : {n_pts / t_agg / 1e6:7.2f} M points/s [{n_pts / c_agg / 1e6:6.2f}]"
        f"  ({len(agg.tiles)} tiles, {agg.memory_bytes / 2**20:.0f} MiB)"
    )
    print(f"  LocalMap.layers() 8 layers  : {t_layers * 1e3:7.1f} ms [{CPU_TIME['last'] * 1e3:.1f}]")
    return local, layers


def patch_poses(pose, n_patches):
    """A square grid of about n_patches patch poses, 0.4 m apart, ahead of and beside the robot, at its heading."""
    c, s = math.cos(pose[2]), math.sin(pose[2])
    side = int(round(math.sqrt(n_patches)))
    fwd, left = np.meshgrid(-1.0 + 0.4 * np.arange(side), -5.8 + 0.4 * np.arange(side), indexing="ij")
    fwd, left = fwd.ravel(), left.ravel()
    return np.column_stack([pose[0] + c * fwd - s * left, pose[1] + s * fwd + c * left, np.full(fwd.size, pose[2])])


def bench_patches(layers, g, poses, rep):
    """Time and print extract_patches against the per-patch reference (on a subset); returns
    (hdif's patches, the reference's, how many the reference did)."""
    extract_patches(layers, g, poses[:8])  # warm-up
    t_patch, P = timed(lambda: extract_patches(layers, g, poses), rep)
    c_patch = CPU_TIME["last"]
    n_ref = min(60, len(poses))
    t_ref, R = timed(lambda: naive_patches(layers, g, poses[:n_ref]), rep)
    c_ref = CPU_TIME["last"]
    print(f"patches ({len(poses)} x 8 x 64 x 64 from the local map, 1 core)")
    print(
        f"  hdif extract_patches        : {len(poses) / t_patch:7.0f} patches/s [{len(poses) / c_patch:5.0f}]"
        f"  ({t_patch * 1e3:.0f} ms for {len(poses)})"
    )
    print(
        f"  per-patch map_coordinates   : {n_ref / t_ref:7.0f} patches/s [{n_ref / c_ref:5.0f}]"
        f"  -> hdif is {(len(poses) / t_patch) / (n_ref / t_ref):.2f}x [{(len(poses) / c_patch) / (n_ref / c_ref):.2f}x] the speed"
    )
    return P, R, n_ref


def bench_torch_patches(layers, g, poses, rep):
    """Time and print extract_patches_torch on the CPU (and CUDA where there is one)."""
    try:
        import torch
    except ImportError:
        print("  extract_patches_torch       : torch not installed")
        return
    torch.set_num_threads(1)
    devices = ["cpu"] + (["cuda"] if torch.cuda.is_available() else [])
    for dev in devices:

        def run_torch(dev=dev):
            out = extract_patches_torch(layers, g, poses, device=dev)
            if dev == "cuda":
                torch.cuda.synchronize()
            return out

        run_torch()  # warm-up (CUDA context, kernels)
        t_t, _ = timed(run_torch, rep)
        print(
            f"  extract_patches_torch ({dev:4s}): {len(poses) / t_t:7.0f} patches/s [{len(poses) / CPU_TIME['last']:5.0f}]"
            "  "
            f"({t_t * 1e3:.0f} ms for {len(poses)}, map upload included)"
        )


if __name__ == "__main__":
    main()
