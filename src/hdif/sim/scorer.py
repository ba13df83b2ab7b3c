"""Scorer: interventions, ride roughness, cross-track error, time and distance; table and CSV.

- ride roughness: IMU cost per metre, i.e. the distance-weighted mean of the cost of each 1 s
  window (1-30 Hz bandpower of z-acceleration, :func:`hdif.cost.bandpower`, normalised with the
  robot's ``safety.cost_min``/``cost_max``), plus the mean raw bandpower;
- cross-track error: distance of the true base_link position to the straight line from the
  course's start to its goal (the paper's CTE, a deviation measure, not an error to minimise) and,
  separately, to the route;
- distance: true path length driven (teleports by the safety driver excluded); time: simulated s.
"""

from __future__ import annotations

import csv
import io
import math
from array import array
from dataclasses import dataclass

import numpy as np

from ..cost import bandpower
from .course import dist_to_polyline
from .safety import Intervention
from .sensors import ImuSample
from .simulator import TruthState


@dataclass
class Score:
    course: str
    robot: str
    controller: str
    seed: int
    completed: bool
    interventions: int
    by_reason: dict
    distance_m: float
    time_s: float
    mean_speed_mps: float
    roughness_cost_per_m: float
    mean_bandpower: float
    cte_straight_mean_m: float
    cte_straight_max_m: float
    cte_route_mean_m: float
    course_length_m: float

    FIELDS = (
        "course",
        "robot",
        "controller",
        "seed",
        "completed",
        "interventions",
        "waypoint_missed",
        "collision",
        "damage",
        "stuck",
        "distance_m",
        "time_s",
        "mean_speed_mps",
        "roughness_cost_per_m",
        "mean_bandpower",
        "cte_straight_mean_m",
        "cte_straight_max_m",
        "cte_route_mean_m",
        "course_length_m",
    )

    def row(self) -> dict:
        r = {k: getattr(self, k) for k in self.FIELDS if hasattr(self, k) and k != "FIELDS"}
        for reason in ("waypoint_missed", "collision", "damage", "stuck"):
            r[reason] = self.by_reason.get(reason, 0)
        return {k: r[k] for k in self.FIELDS}

    def table(self) -> str:
        r = self.row()
        width = max(len(k) for k in r)
        lines = []
        for k, v in r.items():
            s = f"{v:.4g}" if isinstance(v, float) else str(v)
            lines.append(f"{k:<{width}}  {s}")
        return "\n".join(lines)


def scores_csv(scores, path=None) -> str:
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=Score.FIELDS)
    w.writeheader()
    for s in scores:
        w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in s.row().items()})
    text = buf.getvalue()
    if path is not None:
        with open(path, "w", newline="") as f:
            f.write(text)
    return text


def scores_table(scores) -> str:
    cols = (
        "course",
        "controller",
        "seed",
        "completed",
        "interventions",
        "waypoint_missed",
        "collision",
        "damage",
        "stuck",
        "distance_m",
        "time_s",
        "roughness_cost_per_m",
        "cte_straight_mean_m",
    )
    rows = [[(f"{v:.3g}" if isinstance(v, float) else str(v)) for v in (s.row()[c] for c in cols)] for s in scores]
    widths = [max(len(c), *(len(r[i]) for r in rows)) for i, c in enumerate(cols)]
    out = ["  ".join(c.ljust(w) for c, w in zip(cols, widths))]
    out += ["  ".join(v.ljust(w) for v, w in zip(r, widths)) for r in rows]
    return "\n".join(out)


class Scorer:
    def __init__(self, course, robot, controller: str = "", seed: int = 0):
        self.course = course
        self.robot = robot
        self.controller = controller
        self.seed = seed
        self.fs = robot.imu.rate_hz
        self.n_win = int(round(self.fs))
        self._az = []
        self._win_dist = 0.0
        self.window_bp = []
        self.window_dist = []
        self.distance = 0.0
        self.t0 = None
        self.t1 = 0.0
        self._last = None
        # The driven positions as x0, y0, x1, y1, ... doubles: 16 bytes a position at the truth
        # rate (50 Hz), where a list of (x, y) tuples took about 110 (10 MiB of sim_node's RSS in a
        # 30-minute soak). The record grows with the run by design: the result file holds it.
        self._xy = array("d")
        # Distance to the route of positions[:len(self._route_dist)], extended at each result():
        # sim_node scores every simulated second, and redoing the whole trajectory each time made
        # scoring quadratic in the course's length (90 % of sim_node's CPU on Blue).
        self._route_dist = np.zeros(0)
        self.interventions = []
        self.completed = False
        a, b = course.route[0], course.route[-1]
        self._a = a
        d = b - a
        self._u = d / max(np.linalg.norm(d), 1e-9)

    @property
    def positions(self) -> list[tuple[float, float]]:
        """The driven positions [(x, y)] in time order (a new list each call)."""
        xy = self._xy
        return list(zip(xy[0::2], xy[1::2]))

    def observe(self, events):
        for e in events:
            if isinstance(e, ImuSample):
                self._az.append(float(e.linear_acceleration[2]))
                if len(self._az) == self.n_win:
                    self.window_bp.append(float(bandpower(np.asarray(self._az), self.fs, 1.0, 30.0)))
                    self.window_dist.append(self._win_dist)
                    self._az.clear()
                    self._win_dist = 0.0
            elif isinstance(e, TruthState):
                if self.t0 is None:
                    self.t0 = e.t
                self.t1 = e.t
                p = (e.x, e.y)
                if self._last is not None:
                    step = math.hypot(p[0] - self._last[0], p[1] - self._last[1])
                    self.distance += step
                    self._win_dist += step
                self._last = p
                self._xy.append(e.x)
                self._xy.append(e.y)
            elif isinstance(e, Intervention):
                self.interventions.append(e)
                self._last = (e.reset_x, e.reset_y)  # the teleport is not driven distance
                self._az.clear()
                self._win_dist = 0.0

    def result(self, completed: bool | None = None) -> Score:
        c = self.robot.safety
        bp = np.asarray(self.window_bp)
        wd = np.asarray(self.window_dist)
        cost = np.clip((bp - c.cost_min) / (c.cost_max - c.cost_min), 0.0, 1.0)
        rough = float(np.sum(cost * wd) / np.sum(wd)) if wd.sum() > 0 else float("nan")
        P = np.array(self._xy, dtype=np.float64).reshape(-1, 2)  # a copy: the record can grow on
        if len(P):
            rel = P - self._a
            cte = np.abs(rel[:, 0] * self._u[1] - rel[:, 1] * self._u[0])
            new = P[len(self._route_dist) :]
            if len(new):
                self._route_dist = np.concatenate(
                    [self._route_dist, dist_to_polyline(new[:, 0], new[:, 1], self.course.route)]
                )
            cte_route = self._route_dist
        else:
            cte = cte_route = np.array([float("nan")])
        by = {}
        for iv in self.interventions:
            by[iv.reason] = by.get(iv.reason, 0) + 1
        t = (self.t1 - self.t0) if self.t0 is not None else 0.0
        return Score(
            self.course.name,
            self.robot.name,
            self.controller,
            self.seed,
            self.completed if completed is None else bool(completed),
            len(self.interventions),
            by,
            self.distance,
            t,
            self.distance / t if t > 0 else 0.0,
            rough,
            float(bp.mean()) if len(bp) else float("nan"),
            float(np.mean(cte)),
            float(np.max(cte)),
            float(np.mean(cte_route)),
            self.course.length,
        )
