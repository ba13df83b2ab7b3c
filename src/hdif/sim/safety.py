"""The safety driver: intervenes as the paper's did, puts the vehicle back on course, counts.

Rules (robot profile ``safety`` section):

- ``waypoint_missed``: the vehicle passes a waypoint (crosses the line through it normal to the
  route) without having come within ``waypoint_miss_m`` of it (the paper: 4 m);
- ``collision``: a rigid obstacle (rock, tree, log) lies in the footprint swept straight ahead over
  ``collision_horizon_s`` at the current speed (imminent), or the vehicle has hit one;
- ``damage``: the IMU cost (1-30 Hz bandpower of z-acceleration over 1 s windows, normalised with
  ``cost_min``/``cost_max``) stays above ``damage_cost`` for ``damage_seconds``;
- ``stuck``: no progress along the route for ``stuck_seconds``.

After an intervention the vehicle is put back on the route at rest, heading along it: at the missed
waypoint, or a few metres ahead of the closest route point, clear of obstacles.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..cost import bandpower
from . import terrain
from .course import point_at, project_to_polyline
from .sensors import ImuSample
from .simulator import Collision, TruthState


@dataclass
class Intervention:
    t: float
    reason: str  # waypoint_missed | collision | damage | stuck
    x: float  # where it happened
    y: float
    reset_x: float  # where the vehicle was put back
    reset_y: float
    reset_yaw: float
    waypoint: int  # index of the waypoint being approached
    what: str = ""  # collision: the obstacle's kind (stone, rock, tree, log)


class SafetyDriver:
    def __init__(self, sim, enable=("waypoint_missed", "collision", "damage", "stuck"), check_period_s: float = 0.1):
        self.sim = sim
        self.course = sim.world.course
        self.cfg = sim.robot.safety
        self.enable = set(enable)
        self.route = self.course.route
        wps = self.course.waypoints
        self.waypoints = wps
        seg = np.linalg.norm(np.diff(self.route, axis=0), axis=1)
        cs = np.concatenate([[0.0], np.cumsum(seg)])
        self.route_s = cs
        self.wp_s = np.array([project_to_polyline(w, self.route)[0] for w in wps])
        self.wp_dir = np.array(
            [[math.cos(point_at(self.route, s)[1]), math.sin(point_at(self.route, s)[1])] for s in self.wp_s]
        )
        self.next_wp = 1
        self.min_dist = math.inf
        self.interventions: list = []
        self.done = False
        self._az = []
        self._fs = sim.robot.imu.rate_hz
        self._high_since = None
        self._best_s = 0.0
        self._best_t = sim.t
        self._progress_s = 0.0
        # A human safety driver looks ahead a few times a second, not at the control rate: the
        # collision look-ahead (collision_horizon_s) and route progress run every check_period_s.
        self.check_period = float(check_period_s)
        self._next_check = sim.t

    @property
    def count(self) -> int:
        return len(self.interventions)

    def counts(self) -> dict:
        out = {}
        for iv in self.interventions:
            out[iv.reason] = out.get(iv.reason, 0) + 1
        return out

    def _window_cost(self):
        n = int(round(self._fs))
        if len(self._az) < n:
            return None
        w = np.asarray(self._az[:n])
        del self._az[:n]
        bp = float(bandpower(w, self._fs, 1.0, 30.0))
        c = self.cfg
        return min(max((bp - c.cost_min) / (c.cost_max - c.cost_min), 0.0), 1.0)

    def update(self, events) -> Intervention | None:
        """Feed one step's events; returns the intervention made (vehicle already reset) or None."""
        truth = None
        hit = None  # kind of the obstacle the vehicle ran into this step (a Collision event)
        for e in events:
            if isinstance(e, ImuSample):
                if "damage" in self.enable:  # only the damage rule reads the IMU
                    self._az.append(float(e.linear_acceleration[2]))
            elif isinstance(e, TruthState):
                truth = e
            elif isinstance(e, Collision):
                hit = e.kind
        collided = hit is not None
        if truth is None or self.done:
            return None
        p = np.array([truth.x, truth.y])
        check = collided or truth.t + 1e-9 >= self._next_check
        if check:
            self._next_check = truth.t + self.check_period
            # Route progress (local search around the last progress so loops/forks do not jump).
            s, _, _ = self._project_local(p)
            self._progress_s = s
            if s > self._best_s + 1.0:
                self._best_s, self._best_t = s, truth.t
        if self.next_wp >= len(self.waypoints):
            self.done = True
            return None
        wp = self.waypoints[self.next_wp]
        d = float(np.linalg.norm(p - wp))
        self.min_dist = min(self.min_dist, d)
        passed = float(np.dot(p - wp, self.wp_dir[self.next_wp])) > 0.0
        if self.next_wp == len(self.waypoints) - 1 and d <= self.cfg.waypoint_miss_m:
            self.next_wp += 1
            self.done = True
            return None
        if passed:
            if self.min_dist > self.cfg.waypoint_miss_m and "waypoint_missed" in self.enable:
                return self._intervene(truth, "waypoint_missed", at_waypoint=self.next_wp)
            self.next_wp += 1
            self.min_dist = math.inf
        if "collision" in self.enable and check:
            kind = hit if collided else self._collision_ahead(truth)
            if kind is not None:
                return self._intervene(truth, "collision", what=terrain.KIND_NAMES.get(kind, ""))
        if "damage" in self.enable:
            c = self._window_cost()
            while c is not None:
                if c > self.cfg.damage_cost:
                    if self._high_since is None:
                        self._high_since = truth.t - 1.0
                    if truth.t - self._high_since >= self.cfg.damage_seconds:
                        return self._intervene(truth, "damage")
                else:
                    self._high_since = None
                c = self._window_cost()
        if "stuck" in self.enable and truth.t - self._best_t > self.cfg.stuck_seconds:
            return self._intervene(truth, "stuck")
        return None

    def _project_local(self, p):
        lo = max(self._progress_s - 20.0, 0.0)
        hi = self._progress_s + 60.0
        i0 = int(np.searchsorted(self.route_s, lo))
        i1 = int(min(np.searchsorted(self.route_s, hi) + 1, len(self.route)))
        i0 = max(min(i0, i1 - 2), 0)
        s, dist, _ = project_to_polyline(p, self.route[i0:i1])
        return s + self.route_s[i0], dist, None

    def _collision_ahead(self, truth: TruthState):
        """Kind of the rigid obstacle the footprint would sweep into, or None."""
        # Look ahead over the horizon plus the distance covered until the next check.
        ahead = max(truth.speed, 0.0) * (self.cfg.collision_horizon_s + self.check_period) + 0.3
        sim = self.sim
        px, py = sim.swept_points(truth.x, truth.y, truth.yaw, ahead)
        return sim.rigid_in(px, py)

    def _intervene(
        self, truth: TruthState, reason: str, at_waypoint: int | None = None, what: str = ""
    ) -> Intervention:
        sim = self.sim
        if at_waypoint is not None:
            s = self.wp_s[at_waypoint]
            self.next_wp = at_waypoint + 1
        else:
            s = max(self._progress_s, 0.0) + 3.0
        # Put back on the route, clear of rigid obstacles, a little further on if needed.
        for _ in range(40):
            q, yaw = point_at(self.route, s)
            px, py = sim.footprint_points(q[0], q[1], yaw)
            if sim.rigid_in(px, py) is None:
                break
            s += 1.0
        while self.next_wp < len(self.waypoints) and self.wp_s[self.next_wp] <= s + 1e-6:
            self.next_wp += 1
        sim.reset(q[0], q[1], yaw)
        self.min_dist = math.inf
        self._progress_s = s
        self._best_s, self._best_t = s, truth.t
        self._high_since = None
        self._az.clear()
        iv = Intervention(
            truth.t,
            reason,
            truth.x,
            truth.y,
            float(q[0]),
            float(q[1]),
            float(yaw),
            int(min(self.next_wp, len(self.waypoints) - 1)),
            what,
        )
        self.interventions.append(iv)
        if self.next_wp >= len(self.waypoints) and s >= self.route_s[-1] - 1.0:
            self.done = True
        return iv
