#!/usr/bin/env python3
"""Shared pieces of the MPPI rostests (imported by mppi_*_test.py; not a node itself).

- :class:`KinematicVehicle`: the paper's bicycle model with first-order actuator lag, driven by
  ``cmd_vel`` (delta_des = atan(omega L / v)), integrated at 100 Hz on wall time; publishes
  ``odom`` (nav_msgs/Odometry, odom -> base_link) at 50 Hz and the matching tf.
- :class:`SyntheticCostmap`: an ``hdif/costmap`` publisher at 10 Hz whose map scrolls with the
  vehicle (centre snapped to whole cells, 6 m ahead) and whose content is a function of world
  position: learned cost layers ``cost``, ``cost_v1.0``, ``cost_v5.0``, ``unknown``, and the height
  layers ``height_max`` / ``height_min`` the controller turns into its lethal layer. A ``mode``
  switch makes it publish the bad messages the controller must survive.
- :class:`Recorder`: cmd_vel, Ackermann commands, the controller's /diagnostics and the fused map.
"""

import math
import threading
import time

import numpy as np
import rospy
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped, Twist
from nav_msgs.msg import Odometry, Path
from visualization_msgs.msg import Marker, MarkerArray  # noqa: F401 (Marker for the tests)

from hdif.grid import GridGeometry
from hdif.msg import AckermannDriveStamped
from hdif.ros.conversions import GridMapFast, gridmap_from_arrays

CONTROLLER = "mppi_controller"


def wait_for(predicate, timeout, step=0.02):
    """Polls until predicate() is truthy or timeout (wall seconds); returns its last value."""
    deadline = time.monotonic() + timeout
    value = predicate()
    while not value and time.monotonic() < deadline and not rospy.is_shutdown():
        time.sleep(step)
        value = predicate()
    return value


def safe_publish(pub, msg):
    """Publishes unless the node is shutting down (timers can fire once after the test ends)."""
    try:
        pub.publish(msg)
        return True
    except rospy.ROSException as e:
        if rospy.is_shutdown() or "closed topic" in str(e):
            return False
        raise


def largest_oversleep(seconds, period=0.01):
    """How late, at most, a thread asking to wake every ``period`` woke over ``seconds`` (wall s).

    The reference for wall-clock bars measured beside it: on a quiet machine it is a millisecond or
    two; when the machine withholds the CPU from runnable threads (more runnable work than cores)
    it is that much, and no process, the controller included, can answer faster than it is run."""
    worst, end = 0.0, time.monotonic() + seconds
    while True:
        t = time.monotonic()
        if t >= end:
            return worst
        time.sleep(period)
        worst = max(worst, time.monotonic() - t - period)


class OversleepMonitor:
    """largest_oversleep on a background thread, for as long as a ``with`` block runs: the
    reference for a wall-clock bar measured over a wait of unknown length (``worst`` afterwards)."""

    def __init__(self, period=0.01):
        self.period, self.worst = period, 0.0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self):
        while not self._stop.is_set():
            t = time.monotonic()
            time.sleep(self.period)
            self.worst = max(self.worst, time.monotonic() - t - self.period)

    def __enter__(self):
        self._thread.start()
        return self

    def __exit__(self, *exc):
        self._stop.set()
        self._thread.join()
        return False


class KinematicVehicle:
    def __init__(self, x=0.0, y=0.0, yaw=0.0):
        kin = rospy.get_param(f"/{CONTROLLER}/robot/kinematics")
        self.wheelbase = float(kin["wheelbase_m"])
        self.k_v = float(kin["k_v"])
        self.k_delta = float(kin["k_steer"])
        self.delta_max = float(kin["max_steer_rad"])
        self.lock = threading.Lock()
        self.x, self.y, self.yaw, self.v, self.delta = x, y, yaw, 0.0, 0.0
        self.v_des, self.delta_des = 0.0, 0.0
        self.publish_odom = True
        self.nan_odom = False
        self.trajectory = []  # (wall time, x, y, v)
        self.odom_pub = rospy.Publisher("odom", Odometry, queue_size=5)
        self.tf = tf2_ros.TransformBroadcaster()
        rospy.Subscriber("cmd_vel", Twist, self.on_cmd, queue_size=5)
        self.last = time.monotonic()
        self.ticks = 0
        self.timer = rospy.Timer(rospy.Duration(0.01), self.step)

    def close(self):
        """Stops publishing (call at the end of a test: rospy tears topics down under timers)."""
        self.timer.shutdown()

    def on_cmd(self, msg):
        with self.lock:
            self.v_des = msg.linear.x
            # A stop (v = 0) carries no steering in a Twist: hold the previous setpoint.
            if abs(msg.linear.x) > 1e-3:
                self.delta_des = math.atan(msg.angular.z * self.wheelbase / msg.linear.x)

    def pose(self):
        with self.lock:
            return self.x, self.y, self.yaw, self.v

    def step(self, _event):
        now = time.monotonic()
        with self.lock:
            dt = min(now - self.last, 0.05)
            self.last = now
            # Exact lag, then the pose along the arc at the step's speed and steering.
            self.v = self.v_des + (self.v - self.v_des) * math.exp(-self.k_v * dt)
            self.delta = self.delta_des + (self.delta - self.delta_des) * math.exp(-self.k_delta * dt)
            self.delta = max(-self.delta_max, min(self.delta_max, self.delta))
            yaw_rate = self.v * math.tan(self.delta) / self.wheelbase
            self.x += self.v * math.cos(self.yaw + 0.5 * yaw_rate * dt) * dt
            self.y += self.v * math.sin(self.yaw + 0.5 * yaw_rate * dt) * dt
            self.yaw += yaw_rate * dt
            self.trajectory.append((now, self.x, self.y, self.v))
            x, y, yaw, v = self.x, self.y, self.yaw, self.v
            publish, nan = self.publish_odom, self.nan_odom
        self.ticks += 1
        if not publish or self.ticks % 2:
            return  # odometry at 50 Hz
        stamp = rospy.Time.now()
        odom = Odometry()
        odom.header.stamp = stamp
        odom.header.frame_id = "odom"
        odom.child_frame_id = "base_link"
        odom.pose.pose.position.x = float("nan") if nan else x
        odom.pose.pose.position.y = y
        odom.pose.pose.orientation.z = math.sin(0.5 * yaw)
        odom.pose.pose.orientation.w = math.cos(0.5 * yaw)
        odom.twist.twist.linear.x = v
        odom.twist.twist.angular.z = yaw_rate
        if not safe_publish(self.odom_pub, odom):
            return
        if nan:
            return
        t = TransformStamped()
        t.header.stamp = stamp
        t.header.frame_id = "odom"
        t.child_frame_id = "base_link"
        t.transform.translation.x = x
        t.transform.translation.y = y
        t.transform.rotation = odom.pose.pose.orientation
        self.tf.sendTransform(t)


def flat_world(x, y):
    """Learned cost 0.1 (0.2 at 5 m/s), flat ground, no obstacles."""
    zero = np.zeros_like(x, dtype=np.float32)
    return {"cost_slow": zero + 0.1, "cost_fast": zero + 0.2, "height_max": zero + 0.05, "height_min": zero}


def start_index_pattern(geom):
    """The learned layer of the 'start_index' mode: a function of (row, col), so a buffer that is
    not unrolled shows as a shifted pattern."""
    rows, cols = np.meshgrid(np.arange(geom.rows), np.arange(geom.cols), indexing="ij")
    return (0.1 + 0.002 * rows + 0.001 * cols).astype(np.float32)


# The uncertainty layer of SyntheticCostmap's "uncertain" mode: 0.001 (a confident model) with a
# 5 x 5 corner of NaN and the opposite 5 x 5 corner at 0.02, both away from the vehicle's path.
UNCERTAIN_NAN, UNCERTAIN_HIGH = 25, 25


def uncertain_layer(geom):
    u = np.full((geom.rows, geom.cols), 0.001, np.float32)
    u[:5, :5] = np.nan
    u[-5:, -5:] = 0.02
    return u


class SyntheticCostmap:
    RES, ROWS, COLS, AHEAD = 0.2, 100, 100, 6.0

    def __init__(self, vehicle, world=flat_world):
        self.vehicle = vehicle
        self.world = world
        self.mode = "ok"  # ok | off | wrong_size | missing | nan | start_index | inf_wall | uncertain
        self.lock = threading.Lock()
        self.last_published = None  # (wall time, mode) of the newest message out
        self.wall = (math.inf, math.inf)  # world x interval of +inf cost in mode inf_wall
        self.pub = rospy.Publisher("hdif/costmap", GridMapFast, queue_size=1)
        self.timer = rospy.Timer(rospy.Duration(0.1), self.publish)

    def close(self):
        self.timer.shutdown()

    def set_mode(self, mode):
        with self.lock:
            self.mode = mode

    def layers(self, geom):
        rows, cols = np.meshgrid(np.arange(geom.rows), np.arange(geom.cols), indexing="ij")
        x, y = geom.position(rows, cols)
        w = self.world(x, y)
        return {
            "cost": w["cost_slow"].astype(np.float32),
            "cost_v1.0": w["cost_slow"].astype(np.float32),
            "cost_v5.0": w["cost_fast"].astype(np.float32),
            "unknown": np.zeros(x.shape, np.float32),
            "height_max": w["height_max"].astype(np.float32),
            "height_min": w["height_min"].astype(np.float32),
        }

    def publish(self, _event):
        with self.lock:
            mode = self.mode
        if mode == "off":
            return
        x, y, yaw, _ = self.vehicle.pose()
        cx = round((x + self.AHEAD * math.cos(yaw)) / self.RES) * self.RES
        cy = round((y + self.AHEAD * math.sin(yaw)) / self.RES) * self.RES
        geom = GridGeometry(self.RES, self.ROWS, self.COLS, cx, cy)
        layers = self.layers(geom)
        if mode == "missing":
            layers = {"unknown": layers["unknown"], "height_max": layers["height_max"]}
        elif mode == "nan":
            for name in ("cost", "cost_v1.0", "cost_v5.0"):
                layers[name] = np.full_like(layers[name], np.nan)
        elif mode == "start_index":
            layers["cost"] = start_index_pattern(geom)
        elif mode == "inf_wall":  # +inf learned cost for world x in self.wall, across the whole map
            rows, cols = np.meshgrid(np.arange(geom.rows), np.arange(geom.cols), indexing="ij")
            px, _ = geom.position(rows, cols)
            band = (px > self.wall[0]) & (px < self.wall[1])
            for name in ("cost", "cost_v1.0", "cost_v5.0"):
                layers[name][band] = np.inf
        elif mode == "uncertain":  # an `uncertainty` layer: UNCERTAIN_NAN NaN and UNCERTAIN_HIGH high cells
            layers["uncertainty"] = uncertain_layer(geom)
        stamp = rospy.Time.now()
        if mode == "start_index":
            outer, inner = 37, 11
            storage = {k: np.roll(v, shift=(outer, inner), axis=(0, 1)) for k, v in layers.items()}
            msg = gridmap_from_arrays(storage, geom, "odom", stamp, basic_layers=["cost"])
            msg.outer_start_index, msg.inner_start_index = outer, inner
        else:
            msg = gridmap_from_arrays(layers, geom, "odom", stamp)
        if mode == "wrong_size":
            msg.data[0].data = msg.data[0].data[:-7]
        if not safe_publish(self.pub, msg):
            return
        with self.lock:
            self.last_published = (time.monotonic(), mode)


class Recorder:
    def __init__(self):
        self.lock = threading.Lock()
        self.cmds = []  # (wall time, v, omega)
        self.acks = []  # (wall time, speed, steering)
        self.diags = []  # (wall time, level, message, {key: value})
        self.fused = None
        self.plans = []  # nav_msgs/Path
        self.rollouts = []  # visualization_msgs/MarkerArray
        rospy.Subscriber("hdif/plan", Path, lambda m: self.keep(self.plans, m), queue_size=5)
        rospy.Subscriber("hdif/rollouts", MarkerArray, lambda m: self.keep(self.rollouts, m), queue_size=5)
        rospy.Subscriber("cmd_vel", Twist, self.on_cmd, queue_size=50)
        rospy.Subscriber("hdif/ackermann_cmd", AckermannDriveStamped, self.on_ack, queue_size=50)
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diag, queue_size=50)
        rospy.Subscriber("hdif/fused_costmap", GridMapFast, self.on_fused, queue_size=1)

    def keep(self, store, m):
        with self.lock:
            store.append((time.monotonic(), m))

    def on_cmd(self, m):
        with self.lock:
            self.cmds.append((time.monotonic(), m.linear.x, m.angular.z))

    def on_ack(self, m):
        with self.lock:
            self.acks.append((time.monotonic(), m.drive.speed, m.drive.steering_angle))

    def on_diag(self, m):
        now = time.monotonic()
        for st in m.status:
            if "MPPI controller" in st.name:
                with self.lock:
                    self.diags.append((now, st.level, st.message, {kv.key: kv.value for kv in st.values}))

    def on_fused(self, m):
        with self.lock:
            self.fused = m

    def cmds_since(self, t0):
        with self.lock:
            return [c for c in self.cmds if c[0] >= t0]

    def first_stop_since(self, t0):
        for c in self.cmds_since(t0):
            if c[1] == 0.0:
                return c
        return None

    def driving_since(self, t0, speed=0.3):
        return any(c[1] > speed for c in self.cmds_since(t0))

    def diag_since(self, t0, level=None, needle=""):
        with self.lock:
            for d in self.diags:
                if d[0] >= t0 and (level is None or d[1] == level) and needle in d[2]:
                    return d
        return None

    def last_diag(self):
        with self.lock:
            return self.diags[-1] if self.diags else None
