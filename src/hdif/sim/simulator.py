"""The simulator: vehicle + world + sensors, stepped by commands, emitting timestamped events.

    world = World.from_course("blue", seed=0)
    sim = Simulator(world, RobotProfile.load("atv"), seed=0)
    events = sim.step(speed=3.0, steer=0.1)        # advances one control period (the odometry period)

Events (time ordered within a step): :class:`ImuSample` (imu rate), :class:`Odometry` (odometry
rate), :class:`LidarScan` (lidar rate), one :class:`TruthState` per step (evaluation only),
:class:`Collision` when the vehicle runs into a rigid obstacle (it stops against it).

Frames: the world frame *is* ``odom`` (without odometry drift, odometry reports the true pose);
``base_link`` is at the rear-axle centre at ground level; sensor frames are static children of
base_link (:meth:`RobotProfile.static_transforms`).

Commands are an Ackermann pair (speed m/s, steering angle rad); :meth:`step_twist` takes a Twist's
(linear.x, angular.z). Non-finite or out-of-limit commands are clamped and logged (rate-limited),
counted in ``stats``, and the simulation keeps running.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass

import numpy as np

from hdif.geometry import rpy_quaternion, rpy_to_matrix

from . import terrain
from .robot import RobotProfile
from .sensors import Imu, Lidar, Odometry, OdometrySource
from .vehicle import G, Planar, PlanarState, Suspension, clamp_command, twist_to_steer

log = logging.getLogger("hdif.sim")

_DRAG = np.array([c.drag for c in terrain.GROUND_CLASSES])
_SLIP = np.array([c.yaw_slip for c in terrain.GROUND_CLASSES])


@dataclass
class TruthState:
    """What the simulator knows at a time: pose, speed, the ground class under the robot, collisions."""

    t: float
    x: float  # base_link in the world (= odom) frame
    y: float
    z: float
    roll: float
    pitch: float
    yaw: float
    speed: float
    steer: float
    yaw_rate: float
    ground_class: int  # under the CG (terrain.CLASS_NAMES)
    collided: bool

    @property
    def class_name(self) -> str:
        """Name of the ground class under the robot."""
        return terrain.CLASS_NAMES[self.ground_class]


@dataclass
class Collision:
    """The robot ran into a rigid object at (x, y)."""

    t: float
    x: float
    y: float
    kind: int  # terrain.KIND_*


class Simulator:
    """The proving-ground simulator: a planar vehicle with suspension on a generated world, with lidar, IMU, odometry and an optional camera."""

    def __init__(
        self,
        world,
        robot: RobotProfile,
        seed: int = 0,
        lidar: bool = True,
        internal_rate_hz: float = 400.0,
        start=None,
        raw_lidar: bool = False,
        camera=None,
        camera_every_n_scans: int = 1,
        presize_windows: bool = False,
    ):
        self.world = world
        self.robot = robot
        self.rng = np.random.default_rng([int(seed), 0x51A])
        self.dt_ctrl = 1.0 / robot.odometry.rate_hz
        self.n_sub = max(int(round(internal_rate_hz * self.dt_ctrl)), 1)
        self.dt = self.dt_ctrl / self.n_sub
        imu_div = (1.0 / robot.imu.rate_hz) / self.dt
        if abs(imu_div - round(imu_div)) > 1e-6 or round(imu_div) < 1:
            raise ValueError(
                f"Simulator: IMU rate {robot.imu.rate_hz} Hz must divide the internal rate {1 / self.dt:g} Hz"
            )
        self.imu_div = int(round(imu_div))
        if self.n_sub % self.imu_div:
            raise ValueError(
                f"Simulator: the IMU rate {robot.imu.rate_hz} Hz must divide the odometry rate "
                f"times the internal steps ({self.n_sub} per {self.dt_ctrl:g} s)"
            )
        self.planar = Planar(robot)
        self.susp = Suspension(robot, self.dt)
        self.susp.batch(self.n_sub)
        self.waves = world.waves.filtered(robot.suspension.tyre_contact_m)
        self.imu = Imu(robot, self.rng)
        self.odom = OdometrySource(robot, self.rng)
        self.lidar = Lidar(robot, raw=raw_lidar) if lidar else None
        # The world's window mappings sized and made resident for the lidar's largest box at the
        # start, so that no later window raises the RSS (hdif.sim.world.WindowMemory.presize).
        if presize_windows and self.lidar is not None:
            world.presize_windows(self.lidar.cast_boxes())
        # A hdif.sim.camera.Camera rendered at every n-th scan's instant (same stamp as the cloud).
        self.camera = camera
        self.camera_every = max(1, int(camera_every_n_scans))
        k = robot.kinematics
        a = robot.suspension.cg_from_rear_m
        half = 0.5 * k.track_m
        # Wheels fl, fr, rl, rr relative to the rear axle (the bicycle model's reference point).
        self.wheel_xy = np.array([[k.wheelbase_m, half], [k.wheelbase_m, -half], [0.0, half], [0.0, -half]])
        self.cg_x = a
        fx = np.arange(-k.rear_overhang_m, k.length_m - k.rear_overhang_m + 1e-9, 0.25)
        fy = np.arange(-0.5 * k.width_m, 0.5 * k.width_m + 1e-9, 0.25)
        FX, FY = np.meshgrid(fx, fy, indexing="ij")
        self.footprint = np.stack([FX.ravel(), FY.ravel()], axis=1)
        self.t = 0.0
        self.stats = {"clamped_commands": 0, "collisions": 0, "scans": 0, "points": 0}
        self._warned_at = -1e9
        self._sub_count = 0
        self._next_scan = self.lidar.period if lidar else 0.0  # scans on multiples of the period
        self._yaw_rate = 0.0
        self._collided = False
        self._cls_cg = None
        self.state = PlanarState(0.0, 0.0, 0.0, 0.0, 0.0)
        x0, y0, yaw0 = start if start is not None else world.course.start_pose
        self.reset(x0, y0, yaw0)

    # ---- pose helpers ---------------------------------------------------------------------------

    def wheel_positions(self, x, y, yaw):
        """World (x, y) of each wheel for base poses (x, y, yaw)."""
        c, s = np.cos(yaw), np.sin(yaw)
        wx = np.asarray(x)[..., None] + c[..., None] * self.wheel_xy[:, 0] - s[..., None] * self.wheel_xy[:, 1]
        wy = np.asarray(y)[..., None] + s[..., None] * self.wheel_xy[:, 0] + c[..., None] * self.wheel_xy[:, 1]
        return wx, wy

    def footprint_points(self, x, y, yaw, ahead: float = 0.0):
        """World (x, y) of the footprint's points at a pose, shifted ``ahead`` along the heading."""
        fx = self.footprint[:, 0] + ahead
        c, s = math.cos(yaw), math.sin(yaw)
        return x + c * fx - s * self.footprint[:, 1], y + s * fx + c * self.footprint[:, 1]

    def swept_points(self, x, y, yaw, ahead: float):
        """Points of the strip the footprint sweeps driving ``ahead`` metres straight on."""
        k = self.robot.kinematics
        front = k.length_m - k.rear_overhang_m
        fx = np.arange(front, front + max(ahead, 0.0) + 1e-9, 0.25)
        fy = self.footprint[self.footprint[:, 0] == self.footprint[0, 0], 1]
        FX, FY = np.meshgrid(fx, fy, indexing="ij")
        c, s = math.cos(yaw), math.sin(yaw)
        return x + c * FX.ravel() - s * FY.ravel(), y + s * FX.ravel() + c * FY.ravel()

    def rigid_in(self, px, py):
        """Kind of the first rigid obstacle among points, or None."""
        _, solid, kind = self.world.lookup(px, py)
        bad = (kind >= terrain.KIND_ROCK) & (solid > 0.05)  # rigid kinds are the top ids
        return int(kind[bad][0]) if bad.any() else None

    def reset(self, x, y, yaw, speed: float = 0.0):
        """Teleport to a pose (the safety driver's 'put back on course'), at rest by default; a
        ``speed`` starts the vehicle already rolling (for short measurements at a set speed)."""
        if not all(math.isfinite(v) for v in (x, y, yaw, speed)):
            raise ValueError(f"Simulator.reset: non-finite pose/speed {(x, y, yaw, speed)}")
        self.state = PlanarState(float(x), float(y), float(yaw), float(speed), 0.0)
        wx, wy = self.wheel_positions(np.array(x), np.array(y), np.array(yaw))
        road = self.world.road_height(wx, wy, self.waves)[0]
        self.susp.reset(road)
        self.odom.reset()
        self._cls_cg = None
        self._yaw_rate = 0.0
        self._collided = False

    @property
    def base_pose(self):
        """(xyz, R, rpy) of base_link in the world."""
        s = self.state
        roll, pitch = self.susp.roll, self.susp.pitch
        R = rpy_to_matrix(roll, pitch, s.yaw)
        z_cg = self.susp.heave
        # base_link sits a distance cg_x behind the CG along the body x axis.
        z = z_cg - self.cg_x * R[2, 0]
        return np.array([s.x, s.y, z]), R, np.array([roll, pitch, s.yaw])

    def _class_under_cg(self) -> int:
        s = self.state
        cx = s.x + self.cg_x * math.cos(s.yaw)
        cy = s.y + self.cg_x * math.sin(s.yaw)
        return int(self.world.lookup(np.array([cx]), np.array([cy]))[0][0])

    def truth(self, pose=None) -> TruthState:
        """The ground truth at the current (or given) pose."""
        xyz, _, rpy = self.base_pose if pose is None else pose
        s = self.state
        cls = self._cls_cg if self._cls_cg is not None else self._class_under_cg()
        return TruthState(
            self.t,
            float(xyz[0]),
            float(xyz[1]),
            float(xyz[2]),
            float(rpy[0]),
            float(rpy[1]),
            float(rpy[2]),
            s.v,
            s.steer,
            self._yaw_rate,
            int(cls),
            self._collided,
        )

    def _body_rates(self):
        roll, pitch = self.susp.roll, self.susp.pitch
        _, pd, rd = self.susp.rates
        yd = self._yaw_rate
        cr, sr = math.cos(roll), math.sin(roll)
        cp, sp = math.cos(pitch), math.sin(pitch)
        return np.array([rd - sp * yd, cr * pd + sr * cp * yd, -sr * pd + cr * cp * yd])

    def odometry_now(self) -> Odometry:
        """An odometry measurement at the current time."""
        xyz, _, rpy = self.base_pose
        return self.odom.measure(self.t, xyz, rpy, np.array([self.state.v, 0.0, 0.0]), self._body_rates())

    # ---- stepping -------------------------------------------------------------------------------

    def _warn(self, problems):
        self.stats["clamped_commands"] += 1
        if self.t - self._warned_at >= 1.0:  # at most one log line per simulated second
            log.warning(
                "t=%.2f s: invalid command: %s (%d so far)", self.t, "; ".join(problems), self.stats["clamped_commands"]
            )
            self._warned_at = self.t

    def step_twist(self, linear_x: float, angular_z: float):
        """``step`` under a (linear speed, yaw rate) command, turned into a steering angle."""
        steer = twist_to_steer(linear_x, angular_z, self.robot.kinematics.wheelbase_m)
        return self.step(linear_x, steer)

    def step(self, speed: float, steer: float) -> list:
        """Advance one control period under (speed, steer): the IMU samples, odometry, any lidar
        scan and camera image, a collision, and the ground truth of the period, in stamp order."""
        speed, steer, problems = clamp_command(speed, steer, self.robot)
        if problems:
            self._warn(problems)
        start = PlanarState(self.state.x, self.state.y, self.state.yaw, self.state.v, self.state.steer)
        track = self._drive(speed, steer)
        events = self._collide(start, track)
        events += self._imu_events(track)
        self._yaw_rate = float(track[5][-1])
        self._sub_count += self.n_sub
        self.t += self.dt_ctrl
        # Round away float drift so stamps stay on the control grid.
        self.t = round(self.t / self.dt_ctrl) * self.dt_ctrl
        pose = self.base_pose
        events.append(
            self.odom.measure(self.t, pose[0], pose[2], np.array([self.state.v, 0.0, 0.0]), self._body_rates())
        )
        if self.lidar is not None and self.t + 1e-9 >= self._next_scan:
            events += self._scan(pose)
        events.append(self.truth(pose))
        return events

    def _drive(self, speed: float, steer: float) -> list:
        """The planar model's sub-steps over one control period: [x, y, yaw, v, acc, yaw rate] arrays."""
        s = self.state
        n = self.n_sub
        cls_here = self._cls_cg if self._cls_cg is not None else self._class_under_cg()
        cls_here = min(cls_here, terrain.N_GROUND - 1)
        drag, slip = float(_DRAG[cls_here]), float(_SLIP[cls_here])
        xs, ys, yaws, vs, accs, yrs = (np.empty(n) for _ in range(6))
        pitch = self.susp.pitch
        for i in range(n):
            accs[i], yrs[i] = self.planar.step(s, speed, steer, self.dt, drag, slip, pitch)
            xs[i], ys[i], yaws[i], vs[i] = s.x, s.y, s.yaw, s.v
        return [xs, ys, yaws, vs, accs, yrs]

    def _collide(self, start: PlanarState, track: list) -> list:
        """Look up the end pose's footprint (collisions) and CG (traction, truth). Against a rigid
        object the robot stays at the period's start pose at speed zero (``track`` rewritten so);
        returns the collision event, if any."""
        s = self.state
        xs, ys, yaws, vs, accs, yrs = track
        px, py = self.footprint_points(s.x, s.y, s.yaw)
        px = np.append(px, s.x + self.cg_x * math.cos(s.yaw))
        py = np.append(py, s.y + self.cg_x * math.sin(s.yaw))
        cls_pts, solid, kind = self.world.lookup(px, py)
        self._cls_cg = int(cls_pts[-1])
        bad = (kind[:-1] >= terrain.KIND_ROCK) & (solid[:-1] > 0.05)  # rigid kinds are the top ids
        hit = int(kind[:-1][bad][0]) if bad.any() else None
        self._collided = hit is not None
        if hit is None:
            return []
        self.state = PlanarState(start.x, start.y, start.yaw, 0.0, s.steer)
        self._cls_cg = None
        xs[:], ys[:], yaws[:], vs[:] = start.x, start.y, start.yaw, 0.0
        accs[:] = -start.v / self.dt_ctrl
        yrs[:] = 0.0
        self.stats["collisions"] += 1
        return [Collision(self.t + self.dt_ctrl, start.x, start.y, hit)]

    def _imu_events(self, track: list) -> list:
        """Run the suspension over the period's sub-steps and emit the IMU samples it yields."""
        xs, ys, yaws, vs, accs, yrs = track
        n = self.n_sub
        wx, wy = self.wheel_positions(xs, ys, yaws)
        road = self.world.road_height(wx, wy, self.waves)[0]
        U = np.empty((n, 7))
        U[:, 0:4] = road
        U[:, 4] = accs
        U[:, 5] = vs * yrs
        U[:, 6] = 1.0
        X, acc = self.susp.run(U)
        pitch, roll = X[:, 1], X[:, 2]
        pd, rd = X[:, 8], X[:, 9]
        cp, sp = np.cos(pitch), np.sin(pitch)
        cr, sr = np.cos(roll), np.sin(roll)
        # Specific force at the CG in the body frame, R^T (a_world + g z) with R = Rz Ry Rx: undoing
        # the yaw leaves (a_long, a_lat, z'' + g), then pitch, then roll.
        f1x, f1y, f1z = accs, U[:, 5], acc[:, 0] + G
        f2x = cp * f1x - sp * f1z
        f2z = sp * f1x + cp * f1z
        fb = np.stack([f2x, cr * f1y + sr * f2z, -sr * f1y + cr * f2z], axis=1)
        wb = np.stack([rd - sp * yrs, cr * pd + sr * cp * yrs, -sr * pd + cr * cp * yrs], axis=1)
        k = self.imu_div
        fb_mean = fb.reshape(n // k, k, 3).mean(axis=1)
        wb_mean = wb.reshape(n // k, k, 3).mean(axis=1)
        events = []
        for m in range(n // k):
            self.imu.accumulate(fb_mean[m], wb_mean[m])
            last = (m + 1) * k - 1
            q = rpy_quaternion(float(roll[last]), float(pitch[last]), float(yaws[last]))
            events.append(self.imu.emit(self.t + (m + 1) * k * self.dt, q))
        return events

    def _scan(self, pose) -> list:
        """The lidar scan that is due (and every ``camera_every``-th scan, the camera image)."""
        events = []
        xyz, R, _ = pose
        scan = self.lidar.scan(self.world, self.t, xyz, R, self.rng)
        self.stats["scans"] += 1
        self.stats["points"] += len(scan.xyz)
        events.append(scan)
        if self.camera is not None and self.stats["scans"] % self.camera_every == 0:
            image = self.camera.render(self.world, self.t, xyz, R, scene_depth=scan.raw)
            events.append(image)
            if scan.raw:  # what the camera truly shows of the scan (evaluation)
                world_pts = self.lidar.to_world(scan, xyz, R)
                scan.seen = self.camera.seen(image, world_pts, xyz, R)
                scan.hidden = self.camera.hidden_by_scene(image, world_pts, xyz, R)
        self._next_scan += self.lidar.period
        if self._next_scan < self.t:
            self._next_scan = self.t + self.lidar.period
        return events
