#!/usr/bin/env python3
"""hdif's C++ MPPI against pytorch_mppi (PyPI) on the same problem, in the same run.

Same K samples x T steps, same dt, the same bicycle model with first-order lag and the same
integrator, the same 600 x 600 cost volume at 0.02 m with four speed layers read bilinearly at
each rollout's own speed (dumped by the C++ benchmark, so both read identical numbers), lethal
cells, and the goal term K_g ||p(s_T) - g||. pytorch_mppi runs on the CPU with torch's intra-op
threads set to the same count as hdif's worker threads.

Differences that are inherent, not chosen: pytorch_mppi cannot stop a rollout at a lethal cell,
so a lethal step adds the blocked cost each time instead of once; it has no warm-start shift by
elapsed time, no Savitzky-Golay step and draws white noise. Those make its per-solve work no
larger than hdif's.

Usage: bench/bench_mppi_vs_pytorch.py [--bench-binary PATH] [--samples 2048] [--horizon 50]
       [--threads 1 2] [--iters 15]
Without --bench-binary the C++ benchmark is compiled into a temporary directory with g++.
Prints ms per solve (minimum over iterations: the machine is shared; median in brackets) and
the ratio pytorch_mppi / hdif.
"""

import argparse
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

REPO = pathlib.Path(__file__).resolve().parent.parent

# Must match bench_mppi.cpp's problem (makeConfig and the defaults of MppiConfig / BicycleParams).
WHEELBASE, K_V, K_DELTA = 2.0, 1.0, 4.0
V_MAX, DELTA_MAX = 3.5, 0.5
SIGMA_V, SIGMA_DELTA = 0.5, 0.3
TEMPERATURE, GOAL_WEIGHT, BLOCKED_COST = 0.3, 5.0, 1e6
GOAL = (40.0, 0.0)
START_SPEED = 0.8 * V_MAX


def build_binary(tmp):
    exe = pathlib.Path(tmp) / "bench_mppi"
    sources = sorted(str(p) for p in (REPO / "src" / "core").glob("*.cpp"))
    cmd = [
        "g++",
        "-O2",
        "-std=c++17",
        "-I",
        str(REPO / "include"),
        "-I",
        "/usr/include/eigen3",
        *sources,
        str(REPO / "bench" / "bench_mppi.cpp"),
        "-pthread",
        "-o",
        str(exe),
    ]
    subprocess.run(cmd, check=True)
    return exe


def run_hdif(exe, samples, horizon, dt, threads, iters):
    out = subprocess.run(
        [
            str(exe),
            "--solve",
            "--samples",
            str(samples),
            "--horizon",
            str(horizon),
            "--dt",
            str(dt),
            "--threads",
            str(threads),
            "--iters",
            str(iters),
            "--speed",
            str(V_MAX),
        ],
        check=True,
        capture_output=True,
        text=True,
    ).stdout
    fields = dict(kv.split("=") for kv in out.split())
    return float(fields["ms_per_solve_min"]), float(fields["ms_per_solve_median"])


class TorchProblem:
    """The benchmark's dynamics and costs as batched torch functions."""

    def __init__(self, map_dir, dt):
        meta = json.loads((map_dir / "meta.json").read_text())
        rows, cols, ns = meta["rows"], meta["cols"], meta["nspeeds"]
        vol = np.fromfile(map_dir / "volume.f32", dtype=np.float32).reshape(cols, rows, ns)
        lethal = np.fromfile(map_dir / "lethal.u8", dtype=np.uint8).reshape(cols, rows)
        self.volume = torch.from_numpy(vol.reshape(-1).copy())
        self.lethal = torch.from_numpy(lethal.reshape(-1).astype(np.float32))
        self.rows, self.cols, self.ns = rows, cols, ns
        self.res = meta["resolution"]
        cx, cy = meta["center"]
        self.row_origin = cx + 0.5 * rows * self.res
        self.col_origin = cy + 0.5 * cols * self.res
        self.speeds = torch.tensor(meta["speeds"], dtype=torch.float32)
        self.unknown = meta["unknown"]
        self.dt = dt
        self.decay_v, self.decay_d = math.exp(-K_V * dt), math.exp(-K_DELTA * dt)
        self.mean_v = -math.expm1(-K_V * dt) / (K_V * dt)
        self.mean_d = -math.expm1(-K_DELTA * dt) / (K_DELTA * dt)

    def dynamics(self, s, a):
        x, y, th, v, d = s.unbind(1)
        v_des = a[:, 0].clamp(0.0, V_MAX)
        d_des = a[:, 1].clamp(-DELTA_MAX, DELTA_MAX)
        dv, dd = v - v_des, d - d_des
        v_bar = v_des + dv * self.mean_v
        d_bar = d_des + dd * self.mean_d
        dth = v_bar * torch.tan(d_bar) / WHEELBASE * self.dt
        half = 0.5 * dth
        sinc = torch.where(half.abs() > 1e-4, torch.sin(half) / half, 1.0 - half * half / 6.0)
        chord = v_bar * self.dt * sinc
        x = x + chord * torch.cos(th + half)
        y = y + chord * torch.sin(th + half)
        v = (v_des + dv * self.decay_v).clamp(0.0, V_MAX)
        d = (d_des + dd * self.decay_d).clamp(-DELTA_MAX, DELTA_MAX)
        return torch.stack((x, y, th + dth, v, d), dim=1)

    def running_cost(self, s, a):
        x, y, v = s[:, 0], s[:, 1], s[:, 3]
        r = (self.row_origin - x) / self.res - 0.5
        c = (self.col_origin - y) / self.res - 0.5
        inside = (r >= -0.5) & (c >= -0.5) & (r < self.rows - 0.5) & (c < self.cols - 0.5)
        rc = r.clamp(0, self.rows - 1)
        cc = c.clamp(0, self.cols - 1)
        r0 = rc.floor().clamp(max=self.rows - 2)
        c0 = cc.floor().clamp(max=self.cols - 2)
        wr, wc = rc - r0, cc - c0
        seg = (v.unsqueeze(1) > self.speeds[1:-1]).sum(1)
        knot = self.speeds[seg]
        ws = ((v - knot) / (self.speeds[seg + 1] - knot)).clamp(0, 1)
        base = (c0.long() * self.rows + r0.long()) * self.ns + seg
        col = self.rows * self.ns

        def at(offset):
            lo = self.volume[base + offset]
            hi = self.volume[base + offset + 1]
            return lo + ws * (hi - lo)

        a00, a10, a01, a11 = at(0), at(self.ns), at(col), at(col + self.ns)
        top = a00 + wr * (a10 - a00)
        bottom = a01 + wr * (a11 - a01)
        cost = torch.where(inside, top + wc * (bottom - top), torch.full_like(x, self.unknown))
        nearest = (cc + 0.5).long() * self.rows + (rc + 0.5).long()
        lethal = torch.where(inside, self.lethal[nearest], torch.zeros_like(x))
        return cost + BLOCKED_COST * lethal

    def terminal_cost(self, states, actions):
        p = states[..., -1, :2]
        g = torch.tensor(GOAL, dtype=p.dtype)
        return GOAL_WEIGHT * torch.linalg.norm(p - g, dim=-1)


def run_pytorch(problem, samples, horizon, threads, iters):
    from pytorch_mppi import MPPI

    torch.set_num_threads(threads)
    torch.manual_seed(0)
    ctrl = MPPI(
        problem.dynamics,
        problem.running_cost,
        5,
        noise_sigma=torch.diag(torch.tensor([SIGMA_V**2, SIGMA_DELTA**2])),
        num_samples=samples,
        horizon=horizon,
        device="cpu",
        terminal_state_cost=problem.terminal_cost,
        lambda_=TEMPERATURE,
        u_min=torch.tensor([0.0, -DELTA_MAX]),
        u_max=torch.tensor([V_MAX, DELTA_MAX]),
        u_init=torch.tensor([START_SPEED, 0.0]),
    )
    state = torch.tensor([0.0, 0.0, 0.0, START_SPEED, 0.0])
    times = []
    with torch.no_grad():
        for i in range(iters + 3):
            t0 = time.perf_counter()
            action = ctrl.command(state)
            t1 = time.perf_counter()
            if not torch.isfinite(action).all():
                raise RuntimeError("pytorch_mppi returned a non-finite action")
            if i >= 3:
                times.append(1000.0 * (t1 - t0))
    times.sort()
    return times[0], times[len(times) // 2]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--bench-binary", type=pathlib.Path)
    ap.add_argument("--samples", type=int, default=2048)
    ap.add_argument("--horizon", type=int, default=50)
    ap.add_argument("--dt", type=float, default=0.1)
    ap.add_argument("--threads", type=int, nargs="+", default=[1, 2])
    ap.add_argument("--iters", type=int, default=15)
    args = ap.parse_args()

    with tempfile.TemporaryDirectory() as tmp:
        exe = args.bench_binary or build_binary(tmp)
        map_dir = pathlib.Path(tmp) / "map"
        map_dir.mkdir()
        subprocess.run([str(exe), "--dump-map", str(map_dir)], check=True)
        problem = TorchProblem(map_dir, args.dt)
        print(
            f"problem: K={args.samples} T={args.horizon} dt={args.dt}, 600x600 cost volume at 0.02 m, "
            f"4 speed layers, bicycle model with lag; torch {torch.__version__}, {os.cpu_count()} CPUs"
        )
        for threads in args.threads:
            ours = run_hdif(exe, args.samples, args.horizon, args.dt, threads, args.iters)
            theirs = run_pytorch(problem, args.samples, args.horizon, threads, args.iters)
            print(
                f"threads={threads}: hdif {ours[0]:.3f} ms ({ours[1]:.3f}), "
                f"pytorch_mppi {theirs[0]:.2f} ms ({theirs[1]:.2f}), "
                f"ratio pytorch_mppi/hdif = {theirs[0] / ours[0]:.1f}x (medians {theirs[1] / ours[1]:.1f}x)"
            )
    return 0


if __name__ == "__main__":
    sys.exit(main())
