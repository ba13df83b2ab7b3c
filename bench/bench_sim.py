"""Offline generation speed of the simulated proving ground, as "N x real time".

Drives the ATV at about 5 m/s along the Blue course (hills, gravel, cobbles, vegetation, trees) with
everything a bag needs switched on: dynamics, IMU, odometry, the colourised lidar, the safety driver
and pure pursuit. Prints simulated seconds per CPU second and per wall second, and, as in-run
references, the same drive without lidar and the lidar's ray casting alone.

    OPENBLAS_NUM_THREADS=1 PYTHONPATH=src python bench/bench_sim.py [--seconds 60] [--robot atv]

(One core: BLAS is pinned to one thread below; the 10x target is for one core.)
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from hdif.sim import PurePursuit, RobotProfile, SafetyDriver, Simulator, World, drive  # noqa: E402
from hdif.sim.sensors import ImuSample, LidarScan  # noqa: E402


def run(robot, seconds, lidar, speed, seed=0):
    world = World.from_course("blue", seed=seed)
    sim = Simulator(world, robot, seed=seed, lidar=lidar)
    ctrl = PurePursuit(world.course.route, robot, target_speed=speed)
    safety = SafetyDriver(sim)
    # Warm up the first tiles and caches so the figure is the steady state of a long drive.
    for _ in drive(sim, ctrl, duration_s=2.0, safety=safety):
        pass
    n_pts = n_scans = n_imu = 0
    w0, c0 = time.perf_counter(), time.process_time()
    t0 = sim.t
    tiles0 = world.tiles_generated
    for e in drive(sim, ctrl, duration_s=seconds, safety=safety):
        if isinstance(e, LidarScan):
            n_scans += 1
            n_pts += len(e.xyz)
        elif isinstance(e, ImuSample):
            n_imu += 1
    wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    sim_s = sim.t - t0
    dist = np.hypot(*(np.array([sim.truth().x, sim.truth().y]) - world.course.route[0]))
    return dict(
        sim_s=sim_s,
        wall=wall,
        cpu=cpu,
        scans=n_scans,
        points=n_pts,
        imu=n_imu,
        tiles=world.tiles_generated - tiles0,
        interventions=safety.count,
        sim=sim,
        world=world,
        dist=dist,
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="simulated seconds to time")
    ap.add_argument("--robot", default="atv")
    ap.add_argument("--speed", type=float, default=5.0)
    a = ap.parse_args()
    robot = RobotProfile.load(a.robot)
    full = run(robot, a.seconds, True, a.speed)
    nolidar = run(robot, a.seconds, False, a.speed)
    # Ray casting alone at the final pose of the full run (cached tiles: the pure cost of a scan).
    sim, world = full["sim"], full["world"]
    xyz, R, _ = sim.base_pose
    sim.lidar.scan(world, 0.0, xyz, R, sim.rng)
    n = 50
    c0 = time.process_time()
    for _ in range(n):
        sim.lidar.scan(world, 0.0, xyz, R, sim.rng)
    scan_ms = (time.process_time() - c0) / n * 1e3
    print(f"bench_sim: {robot.name} on the Blue course at {a.speed:g} m/s, {a.seconds:g} simulated s")
    for name, r in (("lidar + IMU + odometry + dynamics + safety", full), ("same without lidar", nolidar)):
        print(
            f"  {name:<44} {r['sim_s'] / r['cpu']:6.1f} x real time (CPU)   "
            f"{r['sim_s'] / r['wall']:6.1f} x real time (wall)   tiles {r['tiles']}"
        )
    pts = full["points"] / max(full["scans"], 1)
    print(
        f"  lidar: {full['scans']} scans, {pts:.0f} coloured points/scan, {full['points'] / full['sim_s']:.0f} points/s; "
        f"one scan {scan_ms:.2f} ms CPU = {scan_ms * robot.lidar.rate_hz / 10:.1f} % of real time"
    )
    print(f"  IMU {full['imu'] / full['sim_s']:.0f} Hz; interventions {full['interventions']}")
    print(
        f"  offline generation with the lidar on: {full['sim_s'] / full['cpu']:.1f} x real time "
        f"(target >= 10 on one core)"
    )


if __name__ == "__main__":
    main()
