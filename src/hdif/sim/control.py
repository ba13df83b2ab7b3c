"""Controllers that need no costmap: pure pursuit, and the data-collection driving policy.

Both read odometry only (as a real stack would) and return an Ackermann (speed, steering) pair.
"""

from __future__ import annotations

import math

import numpy as np

from hdif.geometry import wrap_angle

from .course import project_to_polyline, resample
from .robot import RobotProfile
from .sensors import Odometry


class PurePursuit:
    """Geometric pure pursuit on a polyline: steer toward the path point one look-ahead ahead.

    delta = atan(2 L sin(alpha) / l_d), l_d = clamp(gain * v, min, max); speed is the target speed,
    ramped down over the last ``stop_distance`` metres so the vehicle stops at the end.
    """

    def __init__(
        self,
        path,
        robot: RobotProfile,
        target_speed: float = 3.5,
        lookahead_gain: float = 0.9,
        min_lookahead: float = 3.0,
        max_lookahead: float = 12.0,
        stop_distance: float = 6.0,
    ):
        path = np.asarray(path, dtype=np.float64)
        if path.ndim != 2 or path.shape[1] != 2 or len(path) < 2:
            raise ValueError(f"PurePursuit: path must be (M >= 2, 2), got {path.shape}")
        if not (target_speed > 0 and math.isfinite(target_speed)):
            raise ValueError(f"PurePursuit: target_speed must be finite and > 0, got {target_speed}")
        self.path = resample(path, 0.5)
        seg = np.linalg.norm(np.diff(self.path, axis=0), axis=1)
        self.s = np.concatenate([[0.0], np.cumsum(seg)])
        self.robot = robot
        self.target_speed = float(target_speed)
        self.gain = lookahead_gain
        self.min_ld = min_lookahead
        self.max_ld = max_lookahead
        self.stop_distance = stop_distance
        self.progress = 0.0
        self.done = False

    def relocalise(self):
        """Forget progress (after the vehicle was moved): the next command searches globally."""
        self.progress = None

    def _progress(self, p):
        if self.progress is None:
            s, _, _ = project_to_polyline(p, self.path)
            return s
        lo, hi = self.progress - 5.0, self.progress + 40.0
        i0 = max(int(np.searchsorted(self.s, lo)) - 1, 0)
        i1 = min(int(np.searchsorted(self.s, hi)) + 1, len(self.path))
        if i1 - i0 < 2:
            i0 = max(i1 - 2, 0)
        s, _, _ = project_to_polyline(p, self.path[i0:i1])
        return s + self.s[i0]

    def command(self, odom: Odometry, speed_override: float | None = None, lateral_offset: float = 0.0):
        """(speed, steer) towards the look-ahead point on the path from the odometry pose."""
        p = odom.position[:2]
        yaw = odom.rpy[2]
        v = odom.speed
        self.progress = self._progress(p)
        remaining = self.s[-1] - self.progress
        if remaining < 1.0 and np.linalg.norm(p - self.path[-1]) < 3.0:
            self.done = True
            return 0.0, 0.0
        ld = min(max(self.gain * v, self.min_ld), self.max_ld)
        st = min(self.progress + ld, self.s[-1])
        gx = np.interp(st, self.s, self.path[:, 0])
        gy = np.interp(st, self.s, self.path[:, 1])
        if lateral_offset:
            i = min(int(np.searchsorted(self.s, st)), len(self.path) - 1)
            j = max(i - 1, 0)
            d = self.path[i] - self.path[j] if i != j else self.path[1] - self.path[0]
            n = np.array([-d[1], d[0]]) / max(np.linalg.norm(d), 1e-9)
            gx, gy = gx + lateral_offset * n[0], gy + lateral_offset * n[1]
        dx, dy = gx - p[0], gy - p[1]
        alpha = math.atan2(dy, dx) - yaw
        alpha = wrap_angle(alpha)
        dist = max(math.hypot(dx, dy), 1e-3)
        L = self.robot.kinematics.wheelbase_m
        steer = math.atan2(2.0 * L * math.sin(alpha), dist)
        speed = self.target_speed if speed_override is None else speed_override
        speed = min(speed, max(0.8, speed * remaining / self.stop_distance))
        # Sharp heading errors (e.g. right after being put back) call for a slower turn.
        if abs(alpha) > 0.8:
            speed = min(speed, 2.0)
        k = self.robot.kinematics
        return float(min(speed, k.max_speed_mps)), float(np.clip(steer, -k.max_steer_rad, k.max_steer_rad))


class DataCollectionPolicy:
    """Drives a course's route with a changing speed (uniform in [v_min, v_max], held for a
    random 4-12 s, changed gradually) and a slow lateral weave, so a drive covers every terrain the
    route passes and its borders at speeds across the range, as the paper's data drives did."""

    def __init__(
        self,
        path,
        robot: RobotProfile,
        seed: int = 0,
        v_min: float = 1.0,
        v_max: float = 10.0,
        weave_m: float = 2.5,
        weave_period_s: float = 17.0,
    ):
        if not (0 < v_min <= v_max):
            raise ValueError(f"DataCollectionPolicy: need 0 < v_min <= v_max, got {v_min}, {v_max}")
        v_max = min(v_max, robot.kinematics.max_speed_mps)
        v_min = min(v_min, v_max)
        self.pp = PurePursuit(path, robot, target_speed=v_max, min_lookahead=4.0)
        self.rng = np.random.default_rng([seed, 0xDA7A])
        self.v_min, self.v_max = v_min, v_max
        self.weave = weave_m
        self.weave_period = weave_period_s
        self.phase = self.rng.uniform(0, 2 * math.pi)
        self._target = self.rng.uniform(v_min, v_max)
        self._until = 0.0
        self._speed = self._target

    @property
    def done(self):
        """Whether the path has been driven to its end."""
        return self.pp.done

    def relocalise(self):
        """Re-find the progress along the path (after a reset by the safety driver)."""
        self.pp.relocalise()

    def command(self, odom: Odometry):
        """Pure pursuit's command with a sinusoidal lateral weave and a speed setpoint redrawn every 4 to 12 s, approached gradually."""
        t = odom.t
        if t >= self._until:
            self._target = self.rng.uniform(self.v_min, self.v_max)
            self._until = t + self.rng.uniform(4.0, 12.0)
        # Change speed setpoints gradually (1 m/s^2), like a driver does.
        dv = self._target - self._speed
        self._speed += max(min(dv, 0.02), -0.02) if abs(dv) > 0 else 0.0
        offset = self.weave * math.sin(2 * math.pi * t / self.weave_period + self.phase)
        return self.pp.command(odom, speed_override=self._speed, lateral_offset=offset)
