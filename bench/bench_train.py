#!/usr/bin/env python3
"""Training throughput (samples/s), fp32 vs bf16 autocast, for the paper's network and the dense one.

One timed "step" is exactly what hdif.learning.train does per batch: fetch raw float16 patches, normalise,
augment (per-sample colour jitter, flip, affine), forward, MSE, backward, Adam step. Also times the
input pipeline alone (normalise + augment) so its share is visible.

Reports samples per wall-clock second and per CPU-second of this process (time.process_time): on
a machine shared with other jobs the wall figure drops with the load, the CPU figure much less
(run with --threads 1 for a clean single-core number). The load average is printed.
Usage: bench/bench_train.py [--batch B] [--steps S] [--threads T]
"""

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))

import torch  # noqa: E402
import torch.nn.functional as F  # noqa: E402

from hdif import features as feat  # noqa: E402
from hdif import models
from hdif.learning import train  # noqa: E402


def run(model_type, batch, steps, amp, raw, speed, cost):
    torch.manual_seed(0)
    model = models.build_model({"type": model_type}).train()
    opt = torch.optim.Adam(model.parameters(), lr=3e-4, weight_decay=1e-7)
    gen = torch.Generator().manual_seed(0)
    times, cpu = [], []
    for i in range(steps + 1):  # step 0 warms up oneDNN
        t0, c0 = time.perf_counter(), time.process_time()
        x = feat.augment_batch(feat.normalize_patches(raw.float()), gen)
        with torch.autocast("cpu", dtype=torch.bfloat16, enabled=amp):
            pred = model(x, speed)
        loss = F.mse_loss(pred.float(), cost)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        if i:
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return batch / min(times), batch / min(cpu)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=64, help="per-step batch (the paper's 1024 works, just slowly)")
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--threads", type=int, default=None)
    args = ap.parse_args(argv)
    if args.threads:
        torch.set_num_threads(args.threads)
    g = torch.Generator().manual_seed(0)
    raw = torch.rand(args.batch, 8, 64, 64, generator=g).half()
    raw[:, 7] = 0
    speed = torch.rand(args.batch, generator=g) * 10
    cost = torch.rand(args.batch, generator=g)
    print(
        f"torch {torch.__version__}, threads {torch.get_num_threads()}, batch {args.batch}, 8x64x64 patches, "
        f"CPU bf16 native: {train.cpu_supports_bf16()}"
    )
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    gen = torch.Generator().manual_seed(0)
    t, c = [], []
    for _ in range(args.steps + 1):
        t0, c0 = time.perf_counter(), time.process_time()
        feat.augment_batch(feat.normalize_patches(raw.float()), gen)
        t.append(time.perf_counter() - t0)
        c.append(time.process_time() - c0)
    print(f"{'':44s} {'samples/s':>10s} {'per CPU-s':>10s}")
    print(
        f"{'input pipeline only (normalise + augment)':44s} {args.batch / min(t[1:]):10.0f} {args.batch / min(c[1:]):10.0f}"
    )
    for mtype in ("patch-fourier-vel", "dense-fourier-vel"):
        fp32 = run(mtype, args.batch, args.steps, False, raw, speed, cost)
        bf16 = run(mtype, args.batch, args.steps, True, raw, speed, cost)
        print(f"{mtype + ' fp32':44s} {fp32[0]:10.0f} {fp32[1]:10.0f}")
        print(f"{mtype + ' bf16':44s} {bf16[0]:10.0f} {bf16[1]:10.0f}   bf16/fp32 (CPU) = {bf16[1] / fp32[1]:.2f}")
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
