#!/usr/bin/env python3
"""The simulated world's memory along a course, without ROS: the lidar's lookups alone.

    python3 tools/world_rss.py --course proving_ground_laps --distance 1400
    MALLOC_MMAP_THRESHOLD_=131072 python3 tools/world_rss.py ...   (as the launch files run sim_node)

Walks the course's route at the lidar's step (3.5 m/s at 10 Hz), asking the world for the lidar's
box (the range on every side) and the wheels' box at every step, as sim_node's lidar and vehicle
do, and prints the process's RSS (with the brk heap, where the tiles live, and the anonymous
mappings, where the windows live, from /proc/self/smaps), the tiles generated so far and those
cached every ``--every`` m. Tells the world's caches (the tile LRU, the lazily filled windows) from
the allocator's high-water (docs/reliability.md, soak test). ``--window-pool 0`` maps every window
afresh (hdif.sim.world.WindowMemory), ``--presize`` sizes them for the largest box at the start
(WindowMemory.presize). ``--drive S`` drives the route instead for S simulated
seconds under pure pursuit with the lidar and the safety driver, as sim_node's simulator does.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "src"))
sys.path.insert(0, str(Path(__file__).resolve().parent))


def rss_mib() -> float:
    with open("/proc/self/status") as f:
        return next(int(line.split()[1]) for line in f if line.startswith("VmRSS:")) / 1024.0


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--course", default="proving_ground_laps")
    p.add_argument("--distance", type=float, default=1400.0, help="m along the route (a lap is ~680 m)")
    p.add_argument("--step", type=float, default=0.35, help="m between lookups (3.5 m/s, lidar at 10 Hz)")
    p.add_argument("--range", type=float, default=35.0, help="the lidar's range (m): half the box's side")
    p.add_argument("--every", type=float, default=70.0, help="m between printed rows")
    p.add_argument("--window-pool", type=int, default=4, help="window mappings kept for reuse (0: none)")
    p.add_argument(
        "--drive",
        type=float,
        default=0.0,
        help="simulated s: drive the route under pure pursuit with the lidar (sim_node's lookups) instead "
        "of walking it; --every is then simulated s between rows",
    )
    p.add_argument(
        "--presize",
        action="store_true",
        help="size the window mappings for the largest box at the start and make them resident "
        "(--drive: the lidar's boxes, as sim_node's ~presize_windows; else the box of --range)",
    )
    args = p.parse_args(argv)
    if not (args.distance > 0 and args.step > 0 and args.range > 0 and args.every > 0):
        p.error("--distance, --step, --range and --every must be > 0")
    if args.window_pool < 0 or args.drive < 0:
        p.error("--window-pool and --drive must be >= 0")

    from soak import smaps_split

    from hdif.sim.course import resample
    from hdif.sim.world import World

    world = World.from_course(args.course, window_pool=args.window_pool)
    if args.presize and not args.drive:
        world.presize_windows([(2 * args.range, 2 * args.range)])

    def row(label):
        split = smaps_split(os.getpid())
        print(
            f"{label:7.0f} {rss_mib():8.0f} {split['heap']:6.0f} {split['anon']:6.0f} "
            f"{world.tiles_generated:10d} {world.tiles_cached:6d} {world.window_memory.mapped:5d} "
            f"{time.process_time() - cpu0:6.0f}",
            flush=True,
        )

    cpu0 = time.process_time()
    if args.drive > 0:
        return drive_route(world, args, row)
    pts = resample(world.course.route, args.step)
    n = min(len(pts), int(args.distance / args.step))
    every = max(1, int(round(args.every / args.step)))
    r = args.range
    print(
        f"{'m':>7s} {'RSS MiB':>8s} {'heap':>6s} {'anon':>6s} {'tiles made':>10s} {'cached':>6s} {'maps':>5s} {'CPU s':>6s}"
    )
    for k in range(n):
        x, y = float(pts[k][0]), float(pts[k][1])
        world.window_for_box(x - r, y - r, x + r, y + r)
        world.window_for_box(x - 2.0, y - 2.0, x + 2.0, y + 2.0)
        if k % every == 0 or k == n - 1:
            row(k * args.step)
    return 0


def drive_route(world, args, row) -> int:
    """Drive the course's route for ``args.drive`` simulated s under pure pursuit with the lidar
    and the safety driver (no ROS), a row every ``args.every`` simulated s."""
    from hdif.sim.offline import drive, make_controller
    from hdif.sim.robot import RobotProfile
    from hdif.sim.safety import SafetyDriver
    from hdif.sim.simulator import Simulator

    sim = Simulator(world, RobotProfile.load("atv"), seed=world.seed, lidar=True, presize_windows=args.presize)
    ctrl = make_controller("pure_pursuit", sim, target_speed=3.5, path="route")
    print(
        f"{'sim s':>7s} {'RSS MiB':>8s} {'heap':>6s} {'anon':>6s} {'tiles made':>10s} {'cached':>6s} {'maps':>5s} {'CPU s':>6s}"
    )
    t_next = sim.t
    for _ in drive(sim, ctrl, duration_s=args.drive, safety=SafetyDriver(sim)):
        if sim.t >= t_next:
            row(sim.t)
            t_next += args.every
    row(sim.t)
    return 0


if __name__ == "__main__":
    sys.exit(main())
