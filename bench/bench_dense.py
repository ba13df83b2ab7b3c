#!/usr/bin/env python3
"""Dense costmap vs per-patch inference on a full 600 x 600 x 8 local map (0.02 m cells), CPU.

Prints end-to-end times through hdif.infer.CostmapPredictor (raw map layers in, every cost layer
out, heading rotation included) for:
  - the dense model (hdif.models.DenseCostNet), fp32 and bf16 autocast,
  - the paper's per-patch ResNet18 model at 0.4 m stride (the reference's 900-patch setting) and
    at 0.2 m stride (the paper's query spacing),
plus the bare model costs (DenseCostNet.costmap; ResNet18 on N patches), and the ratios.
With --mse it instead trains the dense and the per-patch model with the same protocol on a
synthetic terrain patch set (two terrain classes per patch split by a random edge, class-specific
colour, texture and roughness, speed-dependent cost, unknown bands) and prints both validation MSEs
and their ratio (the target: dense within 5 % of per-patch).
Usage: bench/bench_dense.py [--reps N] [--threads T] [--quick] [--mse [--epochs E --train N]]
"""

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import numpy as np  # noqa: E402
import torch  # noqa: E402

from hdif import models  # noqa: E402
from hdif.grid import GridGeometry  # noqa: E402
from hdif.infer import CostmapPredictor  # noqa: E402
from hdif.mapping import LAYERS  # noqa: E402

SPEEDS = (3.0, 5.0, 7.0, 10.0)


def synthetic_layers(n=600, seed=0):
    rng = np.random.default_rng(seed)
    layers = {}
    for name in LAYERS:
        layers[name] = rng.random((n, n), dtype=np.float32)
    for name in ("height_min", "height_max", "height_mean", "height_std"):
        layers[name] = (rng.standard_normal((n, n)) * 0.05).astype(np.float32)
    unknown = np.zeros((n, n), dtype=np.float32)
    unknown[:, :60] = 1.0  # a strip the sensor has not seen
    for name in ("height_min", "height_max", "height_mean", "height_std"):
        layers[name][unknown > 0] = np.nan
    layers["unknown"] = unknown
    return layers


# Terrain classes: base RGB, colour-texture amplitude, texture frequency (cycles per patch),
# height roughness (m), cost at rest, cost slope per 10 m/s.
TERRAIN = [
    ((0.45, 0.35, 0.25), 0.05, 2.0, 0.01, 0.05, 0.05),  # packed dirt
    ((0.25, 0.45, 0.20), 0.15, 6.0, 0.08, 0.30, 0.25),  # grass
    ((0.48, 0.38, 0.28), 0.20, 14.0, 0.03, 0.25, 0.45),  # gravel: dirt's colour, finer texture
    ((0.30, 0.30, 0.28), 0.25, 4.0, 0.20, 0.60, 0.35),  # cobbles
    ((0.22, 0.40, 0.18), 0.10, 9.0, 0.30, 0.20, 0.10),  # tall vegetation: rough-looking, compliant
]


def terrain_patches(n, seed, hw=64):
    """(raw patches (n, 8, hw, hw), speed (n,), cost (n,)) of two-class synthetic terrain."""
    g = torch.Generator().manual_seed(seed)
    k = len(TERRAIN)
    a = torch.randint(0, k, (n,), generator=g)
    b = torch.randint(0, k, (n,), generator=g)
    yy, xx = torch.meshgrid(torch.linspace(-1, 1, hw), torch.linspace(-1, 1, hw), indexing="ij")
    ang = torch.rand(n, generator=g) * 2 * np.pi
    off = (torch.rand(n, generator=g) * 2 - 1) * 1.2
    side = (xx * torch.cos(ang).view(-1, 1, 1) + yy * torch.sin(ang).view(-1, 1, 1)) > off.view(-1, 1, 1)
    cls = torch.where(side, b.view(-1, 1, 1), a.view(-1, 1, 1))  # (n, hw, hw)
    base = torch.tensor([t[0] for t in TERRAIN])
    amp = torch.tensor([t[1] for t in TERRAIN])
    freq = torch.tensor([t[2] for t in TERRAIN])
    rough = torch.tensor([t[3] for t in TERRAIN])
    c0 = torch.tensor([t[4] for t in TERRAIN])
    c1 = torch.tensor([t[5] for t in TERRAIN])
    phase = torch.rand(n, 2, generator=g) * 2 * np.pi
    f = freq[cls] * np.pi
    tex = torch.sin(f * xx + phase[:, 0].view(-1, 1, 1)) * torch.sin(f * yy + phase[:, 1].view(-1, 1, 1))
    tex = tex + 0.5 * torch.randn(n, hw, hw, generator=g)
    rgb = base[cls].permute(0, 3, 1, 2) * (1 + 0.15 * torch.randn(n, 1, 1, 1, generator=g))  # lighting
    rgb = (rgb + amp[cls].unsqueeze(1) * tex.unsqueeze(1)).clamp(0, 1)
    hmean = rough[cls] * (tex + 0.3 * torch.randn(n, hw, hw, generator=g))
    hstd = rough[cls] * (0.5 + 0.5 * torch.rand(n, hw, hw, generator=g))
    raw = torch.cat(
        [
            rgb,
            (hmean - hstd).unsqueeze(1),
            (hmean + hstd).unsqueeze(1),
            hmean.unsqueeze(1),
            hstd.unsqueeze(1),
            torch.zeros(n, 1, hw, hw),
        ],
        dim=1,
    )
    # A third of the patches have an unobserved band along one edge.
    band = (torch.rand(n, generator=g) < 0.33).view(-1, 1, 1) & (xx > 1 - 0.6 * torch.rand(n, 1, 1, generator=g))
    raw[:, 7] = band.float()
    raw[:, 3:7] = torch.where(band.unsqueeze(1), torch.full_like(raw[:, 3:7], float("nan")), raw[:, 3:7])
    speed = torch.rand(n, generator=g) * 10
    # The robot feels its footprint: the cost is the area-weighted mix of the two classes' costs,
    # with a class-specific speed response, plus label noise (IMU costs are noisy).
    frac_b = side.float().mean(dim=(1, 2))
    ca = c0[a] + c1[a] * speed / 10
    cb = c0[b] + c1[b] * speed / 10
    cost = ((1 - frac_b) * ca + frac_b * cb + 0.03 * torch.randn(n, generator=g)).clamp(0, 1)
    return raw, speed, cost


def mse_comparison(args):
    import tempfile

    from hdif.learning import shards, train

    tr = shards.TensorPatchDataset(*terrain_patches(args.train, 0))
    va = shards.TensorPatchDataset(*terrain_patches(args.train // 5, 1))
    print(
        f"synthetic terrain: {len(tr)} train / {len(va)} val patches, {args.epochs} epochs, batch {args.batch}, lr {args.lr}"
    )
    out = {}
    for mtype in ("dense-fourier-vel", "patch-fourier-vel", "sigma-z-rgb-v"):
        t0 = time.perf_counter()
        with tempfile.TemporaryDirectory() as d:
            res = train.train(
                {
                    "model": {"type": mtype},
                    "out": d,
                    "epochs": args.epochs,
                    "batch_size": args.batch,
                    "lr": args.lr,
                    "progress": False,
                    "plot": False,
                    "seed": args.seed,
                },
                tr,
                va,
            )
        h = res["history"]
        out[mtype] = min(r["val_mse"] for r in h)
        print(
            f"{mtype:20s} val MSE per epoch {[round(r['val_mse'], 5) for r in h]}  best {out[mtype]:.5f}  "
            f"({time.perf_counter() - t0:.0f} s)"
        )
    ratio = out["dense-fourier-vel"] / out["patch-fourier-vel"]
    print(f"dense / per-patch best val MSE: {ratio:.3f} ({(ratio - 1) * 100:+.1f} %)")
    return 0


def timeit(fn, reps):
    """(min wall s, min CPU s of this process): on a shared machine others only ever add time."""
    fn()  # warm-up (oneDNN kernels, caches)
    wall, cpu = [], []
    for _ in range(reps):
        t0, c0 = time.perf_counter(), time.process_time()
        fn()
        wall.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    return min(wall), min(cpu)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reps", type=int, default=10, help="repetitions for the dense path (median reported)")
    ap.add_argument("--patch-reps", type=int, default=2, help="repetitions for the per-patch path")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--quick", action="store_true", help="skip the 0.2 m stride per-patch run")
    ap.add_argument("--mse", action="store_true", help="compare validation MSE (dense vs per-patch) instead of time")
    ap.add_argument("--epochs", type=int, default=6)
    ap.add_argument("--train", type=int, default=2500, help="training patches for --mse (val: a fifth)")
    ap.add_argument("--batch", type=int, default=64)
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.mse:
        return mse_comparison(args)
    torch.manual_seed(0)
    geom = GridGeometry(resolution=0.02, rows=600, cols=600)
    layers = synthetic_layers()
    pose = (0.0, 0.0, 0.3)  # a heading off the map axes: the dense path must rotate the map
    dense = models.build_model({"type": "dense-fourier-vel"}).eval()
    patch = models.build_model({"type": "patch-fourier-vel"}).eval()
    raw = torch.from_numpy(np.stack([layers[n] for n in LAYERS]))
    print(f"torch {torch.__version__}, threads {torch.get_num_threads()}, map 600x600x8 @ 0.02 m, speeds {SPEEDS}")
    rows = {}
    with torch.no_grad():
        rows["dense model only, fp32"] = (timeit(lambda: dense.costmap(raw, 0.02, SPEEDS), args.reps), None)
        rows["dense model only, bf16"] = (
            timeit(lambda: dense.costmap(raw, 0.02, SPEEDS, autocast_dtype=torch.bfloat16), args.reps),
            None,
        )
    for amp in (False, True):
        pred = CostmapPredictor(dense, SPEEDS, method="dense", autocast=amp, device="cpu")
        res = pred.predict(layers, geom, pose, 4.0)
        rows[f"dense end-to-end, {'bf16' if amp else 'fp32'}"] = (
            timeit(lambda pred=pred: pred.predict(layers, geom, pose, 4.0), args.reps),
            res.n_queries,
        )
    strides = (0.4,) if args.quick else (0.4, 0.2)
    for stride in strides:
        pred = CostmapPredictor(patch, SPEEDS, method="patch", stride_m=stride, autocast=True, device="cpu")
        res = pred.predict(layers, geom, pose, 4.0)
        rows[f"per-patch ResNet18 end-to-end, stride {stride} m, bf16"] = (
            timeit(lambda pred=pred: pred.predict(layers, geom, pose, 4.0), args.patch_reps),
            res.n_queries,
        )
    x = torch.zeros(900, 8, 64, 64)
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        rows["ResNet18 trunk only, 900 patches, bf16"] = (
            timeit(lambda: [patch.trunk(x[i : i + 256]) for i in range(0, 900, 256)], args.patch_reps),
            900,
        )
    ref = rows["dense end-to-end, bf16"][0]
    print(
        "wall = min wall-clock time; cpu = min CPU time of this process (all its threads); "
        f"ratios on CPU time; load average {os.getloadavg()[0]:.2f}"
    )
    print(f"{'path':58s} {'wall ms':>9s} {'cpu ms':>9s} {'Hz(cpu)':>8s} {'queries':>8s} {'x dense':>8s}")
    for name, ((w, c), n) in rows.items():
        print(
            f"{name:58s} {w * 1e3:9.1f} {c * 1e3:9.1f} {1 / c:8.1f} {n if n is not None else '':>8} {c / ref[1]:8.1f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
