"""Drive a course under a controller with the safety driver, print the scorer's table.

python -m hdif.sim.run --course blue --controller pure_pursuit [--robot atv] [--seed 0]
    [--speed 3.5] [--no-lidar] [--csv out.csv] [--png out.png]
"""

from __future__ import annotations

import argparse
import logging
import sys
import time

from hdif.log_setup import configure_logging

from .course import CourseError, available_courses
from .offline import CONTROLLERS, run_course
from .robot import RobotError
from .scorer import scores_csv

log = logging.getLogger(__name__)


def main(argv=None) -> int:
    """Drive one course offline, print its score table and interventions; 2 with a one-line error."""
    ap = argparse.ArgumentParser(prog="python -m hdif.sim.run", description=__doc__.split("\n")[0])
    ap.add_argument("--course", required=True, help=f"course name ({', '.join(available_courses())}) or YAML path")
    ap.add_argument("--controller", default="pure_pursuit", choices=CONTROLLERS)
    ap.add_argument("--robot", default="atv", help="robot profile name or YAML path")
    ap.add_argument("--seed", type=int, default=None, help="world + sensor seed (default: the course's)")
    ap.add_argument("--speed", type=float, default=3.5, help="target speed, m/s (paper: 3.5)")
    ap.add_argument(
        "--path",
        default="waypoints",
        choices=("waypoints", "route"),
        help="what pure pursuit follows: the waypoints (as the paper's stacks) or the dense route",
    )
    ap.add_argument("--no-lidar", action="store_true", help="skip lidar ray casting (faster; nothing needs it here)")
    ap.add_argument("--max-time", type=float, default=None, help="simulated seconds before giving up")
    ap.add_argument("--csv", default=None, help="write the score as CSV here")
    ap.add_argument("--png", default=None, help="write a top-down picture with the trajectory here")
    a = ap.parse_args(argv)
    configure_logging()
    try:
        from .course import load_course

        course = load_course(a.course)
        seed = course.seed if a.seed is None else a.seed
        t0 = time.perf_counter()
        run = run_course(
            a.course,
            robot=a.robot,
            controller=a.controller,
            seed=seed,
            lidar=not a.no_lidar,
            target_speed=a.speed,
            max_time_s=a.max_time,
            path=a.path,
        )
        wall = time.perf_counter() - t0
    except (CourseError, RobotError, ValueError) as e:
        log.error("error: %s", e)
        return 2
    s = run.score
    print(s.table())
    print(
        f"(simulated {s.time_s:.1f} s in {wall:.1f} s wall: {s.time_s / max(wall, 1e-9):.1f} x real time; "
        f"tiles generated {run.sim.world.tiles_generated}, lidar scans {run.sim.stats['scans']})"
    )
    for iv in run.interventions:
        print(
            f"  intervention t={iv.t:7.1f} s  {iv.reason:<16} at ({iv.x:8.1f}, {iv.y:8.1f}) "
            f"-> reset ({iv.reset_x:8.1f}, {iv.reset_y:8.1f}), next waypoint {iv.waypoint}"
        )
    if a.csv:
        scores_csv([s], a.csv)
    if a.png:
        from .plot import course_picture

        course_picture(
            run.sim.world,
            a.png,
            trajectories=[run.trajectory],
            interventions=run.interventions,
            title=f"{s.course}: {s.controller}, {s.interventions} interventions",
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
