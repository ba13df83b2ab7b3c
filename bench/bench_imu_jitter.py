#!/usr/bin/env python3
"""What IMU stamp jitter does to the bandpower label (docs/dataset.md, "IMU rate").

A unit 27 Hz tone sampled at exactly 200 Hz, its stamps jittered by a uniform +-J ms (what a
driver that stamps on arrival does), windows of 1 s every 0.5 s through hdif.cost as the dataset
reads them: resampled to a pinned 100 Hz (rate_hz 100) and at the stream's own rate (rate_hz null).
Printed: the 1-30 Hz bandpower relative to the same samples read at their true stamps, and the
true-stamp reading relative to the tone's power (0.5).

    python3 bench/bench_imu_jitter.py [--tone-hz 27] [--jitter-ms 0 1 3]
"""

import argparse
import warnings

import numpy as np

from hdif.cost import ImuCostProfile, imu_window_costs


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--tone-hz", type=float, default=27.0)
    ap.add_argument("--native-hz", type=float, default=200.0)
    ap.add_argument("--jitter-ms", type=float, nargs="+", default=[0.0, 1.0, 3.0])
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    rng = np.random.default_rng(a.seed)
    t_true = np.arange(0.0, 60.0, 1.0 / a.native_hz)
    accel = np.sin(2 * np.pi * a.tone_hz * t_true)
    q = np.arange(2.0, 59.0, 0.5)
    print("| profile rate_hz | stamp jitter | bandpower / true-stamp bandpower |")
    print("|---|---|---|")
    for rate in (100.0, None):
        prof = ImuCostProfile("bench", 1.0, (1.0, 30.0), rate, 3.0)
        ref = np.nanmean(imu_window_costs(t_true, accel, q, prof).bandpower)
        for j in a.jitter_ms:
            stamps = t_true + rng.uniform(-j, j, t_true.size) * 1e-3
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")  # jitter above half the period reorders stamps: sorted, counted
                bp = imu_window_costs(stamps, accel, q, prof, sort=True).bandpower
            print(f"| {rate} | ±{j:g} ms | {np.nanmean(bp) / ref:.3f} |")
        print(f"| {rate} | true stamps vs the tone's power | {ref / 0.5:.3f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
