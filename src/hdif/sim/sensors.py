"""Sensors: colourised rotating lidar, IMU and odometry. Outputs are plain numpy (no ROS).

The lidar is cast over the heightfield by hdif.sim.raycast: all beams of one azimuth share one
column, and each beam's world elevation is resolved against that column's running maximum slope.

Approximations (documented, not hidden): the scan is instantaneous (no motion distortion); under
roll/pitch each beam keeps its exact world elevation but the azimuth of the beam's column; hit
points are where that ray meets the world, so clouds stay consistent with the world regardless.
Only azimuths inside the camera's horizontal view are cast: points outside the camera view carry
no colour and would be dropped anyway, as a real colourised cloud drops them.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from hdif.geometry import rpy_quaternion, wrap_angle

from .raycast import cast_columns, first_hits, hit_surface, range_samples
from .robot import RobotProfile


@dataclass
class LidarScan:
    """One lidar scan: points in the lidar frame with colours (and, for raw scans, the truth behind them)."""

    t: float
    xyz: np.ndarray  # float32 (N, 3) in the lidar frame
    rgb: np.ndarray  # uint8 (N, 3)
    frame_id: str = "lidar"
    # Raw scans (Lidar(raw=True)): every return, uncoloured on the wire; `rgb` is then the world's
    # colour at each hit (ground truth) and `in_view` whether the camera's frustum holds it.
    raw: bool = False
    in_view: np.ndarray | None = None
    # Set by the simulator when a camera image is rendered at the scan: the points that image
    # shows (in view and not hidden behind something nearer).
    seen: np.ndarray | None = None
    # With it: the points hidden whatever the canopy's draw (hdif.sim.camera.Camera.hidden_by_scene);
    # the rest of the image's unseen points are hidden only by its own draw of the canopy.
    hidden: np.ndarray | None = None


@dataclass
class ImuSample:
    """One IMU message: angular velocity, specific force and orientation."""

    t: float
    angular_velocity: np.ndarray  # (3,) rad/s, imu_link frame
    linear_acceleration: np.ndarray  # (3,) m/s^2, specific force (includes +g on z at rest)
    orientation: tuple = (0.0, 0.0, 0.0, 1.0)  # (x, y, z, w) of imu_link in odom (the IMU's filter)
    frame_id: str = "imu_link"


@dataclass
class Odometry:
    """One odometry message of base_link in odom."""

    t: float
    position: np.ndarray  # (3,) base_link in odom
    rpy: np.ndarray  # (3,) roll, pitch, yaw
    linear_velocity: np.ndarray  # (3,) base_link frame
    angular_velocity: np.ndarray  # (3,) base_link frame
    frame_id: str = "odom"
    child_frame_id: str = "base_link"

    @property
    def speed(self) -> float:
        """|linear velocity| (m/s)."""
        return float(np.linalg.norm(self.linear_velocity))

    @property
    def quaternion(self) -> tuple:
        """(x, y, z, w) of base_link in odom."""
        return rpy_quaternion(*self.rpy)


class Lidar:
    """``raw``: cast the whole circle and keep every return (as a real lidar delivers it, to be
    colourised from camera images downstream) instead of only the camera's view."""

    def __init__(self, profile: RobotProfile, raw: bool = False):
        L = profile.lidar
        C = profile.camera
        self.cfg = L
        self.mount_xyz, self.mount_R = profile.mount("lidar")
        self.cam_xyz, self.cam_R = profile.mount("camera")
        self.hfov = math.radians(C.hfov_deg)
        self.vfov = math.radians(C.vfov_deg)
        self.elev = np.radians(np.linspace(L.elev_min_deg, L.elev_max_deg, L.beams))
        # Camera direction in the lidar frame decides which azimuths are cast.
        cam_fwd_l = self.mount_R.T @ self.cam_R @ np.array([1.0, 0.0, 0.0])
        centre = math.atan2(cam_fwd_l[1], cam_fwd_l[0])
        res = math.radians(L.az_res_deg)
        half = 0.5 * self.hfov + math.radians(3.0)
        k0 = math.ceil((centre - half) / res)
        k1 = math.floor((centre + half) / res)
        self.azimuths = np.arange(k0, k1 + 1) * res  # on the sensor's own azimuth grid
        self.raw = bool(raw)
        if self.raw:
            self.azimuths = np.arange(int(round(2 * math.pi / res))) * res - math.pi
        self.ranges = range_samples(L.min_range_m, L.max_range_m, L.step0_m, L.step_gain)
        self.period = 1.0 / L.rate_hz
        # Pose-independent parts of every scan.
        A, B = len(self.azimuths), len(self.elev)
        self._ca, self._sa = np.cos(self.azimuths), np.sin(self.azimuths)
        self._col0 = np.stack([self._ca, self._sa, np.zeros(A)])  # e = 0 direction of each column
        self._ce, self._se = np.cos(self.elev), np.sin(self.elev)
        self._rows = np.repeat(np.arange(A), B)  # column of each (azimuth, beam), row-major

    def cast_boxes(self, headings: int = 720, tilt_margin_deg: float = 5.0) -> list[tuple[float, float]]:
        """The sides (x, y) m of the box a cast asks the world for (hdif.sim.raycast.cast_columns),
        one per vehicle heading on a grid of ``headings``: the columns from the nearest range
        sample to the farthest, the sector widened by ``tilt_margin_deg`` on each side for the
        azimuths a rolled or pitched vehicle projects. What World.presize_windows sizes for."""
        r = np.array([self.ranges[0], self.ranges[-1]])
        step = math.radians(self.cfg.az_res_deg)
        extra = np.arange(1, int(math.ceil(math.radians(tilt_margin_deg) / step)) + 1) * step
        az = np.concatenate([self.azimuths[0] - extra[::-1], self.azimuths, self.azimuths[-1] + extra])
        boxes = []
        for theta in np.arange(headings) * (2 * math.pi / headings):
            a = theta + az
            x, y = np.cos(a)[:, None] * r[None, :], np.sin(a)[:, None] * r[None, :]
            boxes.append((float(x.max() - x.min()), float(y.max() - y.min())))
        return boxes

    def to_world(self, scan: LidarScan, base_xyz, base_R) -> np.ndarray:
        """A scan's points in the world frame, given the base pose it was taken from."""
        return scan.xyz.astype(np.float64) @ (base_R @ self.mount_R).T + (base_xyz + base_R @ self.mount_xyz)

    def scan(self, world, t: float, base_xyz, base_R, rng) -> LidarScan:
        """Cast the lidar's rays from the base pose into the world; returns the scan."""
        R = base_R @ self.mount_R
        p = base_xyz + base_R @ self.mount_xyz
        ca, sa = self._ca, self._sa
        # Column azimuth in the world: the e = 0 direction of each column, projected.
        col = R @ self._col0  # (3, A)
        alpha = np.arctan2(col[1], col[0])
        dx, dy = np.cos(alpha), np.sin(alpha)
        # Exact world elevation of each (azimuth, beam).
        dz = (R[2, 0] * ca[:, None] + R[2, 1] * sa[:, None]) * self._ce[None, :] + R[2, 2] * self._se[None, :]
        tan_e = dz / np.sqrt(np.maximum(1.0 - dz * dz, 1e-12))  # (A, B)
        cols = cast_columns(world, p, dx, dy, self.ranges, rng)
        _, ai, kk, te, rh = first_hits(cols, self.ranges, p[2], self._rows, tan_e.ravel())
        rng_3d = rh * np.sqrt(1.0 + te * te)
        ok = (rng_3d >= self.cfg.min_range_m) & (rng_3d <= self.cfg.max_range_m)
        ai, kk, te, rh, rng_3d = ai[ok], kk[ok], te[ok], rh[ok], rng_3d[ok]
        # Range noise along the ray.
        if self.cfg.range_noise_m > 0:
            scale = 1.0 + rng.normal(0.0, self.cfg.range_noise_m, len(rh)) / np.maximum(rng_3d, 1e-6)
            rh = rh * scale
        hx = p[0] + dx[ai] * rh
        hy = p[1] + dy[ai] * rh
        hz = p[2] + te * rh
        # What was hit: look the layers up at the hit samples only.
        hs = hit_surface(cols, ai, kk, hz)
        world_pts = np.stack([hx, hy, hz], axis=1)
        # Camera view: keep only points the forward camera sees (and therefore can colour).
        Rc = base_R @ self.cam_R
        pc = base_xyz + base_R @ self.cam_xyz
        cam = (world_pts - pc) @ Rc  # rows: points in the camera frame (x forward)
        fwd = cam[:, 0] > 0.1
        in_h = np.abs(np.arctan2(cam[:, 1], cam[:, 0])) <= 0.5 * self.hfov
        in_v = np.abs(np.arctan2(cam[:, 2], np.hypot(cam[:, 0], cam[:, 1]))) <= 0.5 * self.vfov
        vis = fwd & in_h & in_v
        if self.raw:
            rgb = world.colour(hx, hy, hs.cls, hs.kind, hs.on_canopy, tints=(hs.tint1, hs.tint2))
            xyz = ((world_pts - p) @ R).astype(np.float32)
            return LidarScan(t, xyz, np.rint(rgb).astype(np.uint8), raw=True, in_view=vis)
        world_pts = world_pts[vis]
        hs = hs.subset(vis)
        rgb = world.colour(hx[vis], hy[vis], hs.cls, hs.kind, hs.on_canopy, tints=(hs.tint1, hs.tint2))
        xyz = ((world_pts - p) @ R).astype(np.float32)
        return LidarScan(t, xyz, np.rint(rgb).astype(np.uint8))


class Imu:
    """Averages the internal samples over each output period (as an IMU's own anti-alias filter
    does), then adds white noise and a slowly walking bias."""

    def __init__(self, profile: RobotProfile, rng):
        c = profile.imu
        self.cfg = c
        self.period = 1.0 / c.rate_hz
        self.rng = rng
        self.acc_bias = rng.normal(0.0, c.accel_bias_mps2, 3)
        self.gyro_bias = rng.normal(0.0, c.gyro_bias_radps, 3)
        self._acc_sum = np.zeros(3)
        self._gyro_sum = np.zeros(3)
        self._n = 0

    def accumulate(self, f_body, w_body):
        """Add one sub-step's specific force and angular velocity to the sample being averaged."""
        self._acc_sum += f_body
        self._gyro_sum += w_body
        self._n += 1

    def emit(self, t: float, orientation=(0.0, 0.0, 0.0, 1.0)) -> ImuSample:
        """The averaged sample with bias, bias walk and noise added; starts the next average."""
        c = self.cfg
        n = max(self._n, 1)
        walk = c.bias_walk_per_s * math.sqrt(self.period)
        self.acc_bias += self.rng.normal(0.0, walk, 3)
        self.gyro_bias += self.rng.normal(0.0, 0.1 * walk, 3)
        acc = self._acc_sum / n + self.acc_bias + self.rng.normal(0.0, c.accel_noise_mps2, 3)
        gyro = self._gyro_sum / n + self.gyro_bias + self.rng.normal(0.0, c.gyro_noise_radps, 3)
        self._acc_sum[:] = 0.0
        self._gyro_sum[:] = 0.0
        self._n = 0
        return ImuSample(t, gyro, acc, orientation)


class OdometrySource:
    """Odometry of base_link in odom. Without drift it is the true pose; with drift, yaw and
    travelled distance integrate a per-run random yaw-rate bias and scale error."""

    def __init__(self, profile: RobotProfile, rng):
        c = profile.odometry
        self.period = 1.0 / c.rate_hz
        self.drifting = c.drift_yaw_radps > 0 or c.drift_scale > 0
        self.yaw_bias = rng.normal(0.0, c.drift_yaw_radps) if c.drift_yaw_radps > 0 else 0.0
        self.scale = 1.0 + (rng.normal(0.0, c.drift_scale) if c.drift_scale > 0 else 0.0)
        self._pose = None  # drifting (x, y, yaw)
        self._last = None

    def reset(self):
        """Restart the drifting pose from the next measurement's true pose."""
        self._pose = None
        self._last = None

    def measure(self, t, xyz, rpy, v_body, w_body) -> Odometry:
        """Odometry at ``t``: the true pose, or with drift the integrated drifting pose."""
        xyz = np.asarray(xyz, dtype=np.float64).copy()
        rpy = np.asarray(rpy, dtype=np.float64).copy()
        if self.drifting:
            if self._pose is None:
                self._pose = [xyz[0], xyz[1], rpy[2]]
                self._last = (t, xyz.copy(), rpy[2])
            else:
                t0, p0, yaw0 = self._last
                dt = t - t0
                step = np.linalg.norm(xyz[:2] - p0[:2]) * self.scale
                dyaw = wrap_angle(rpy[2] - yaw0) + self.yaw_bias * dt
                heading = self._pose[2] + 0.5 * dyaw
                direction = 1.0 if v_body[0] >= 0 else -1.0
                self._pose[0] += direction * step * math.cos(heading)
                self._pose[1] += direction * step * math.sin(heading)
                self._pose[2] = wrap_angle(self._pose[2] + dyaw)
                self._last = (t, xyz.copy(), rpy[2])
            xyz[0], xyz[1], rpy[2] = self._pose
        return Odometry(
            t, xyz, rpy, np.asarray(v_body, dtype=np.float64) * self.scale, np.asarray(w_body, dtype=np.float64)
        )
