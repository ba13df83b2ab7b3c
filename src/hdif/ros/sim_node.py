"""sim_node: the simulated proving ground as a ROS node, driving the clock.

Publishes ``/clock`` (the node owns time: set ``/use_sim_time`` true), ``points``, ``imu``,
``odom``, ``/tf`` + ``/tf_static``, ``waypoints`` (nav_msgs/Path, latched), and for evaluation only
``hdif/ground_truth/{terrain,odom,events}`` and ``hdif/sim/score`` (std_msgs/String, JSON, latched,
updated every second and when the course ends). Takes ``cmd_vel`` (geometry_msgs/Twist) and
``hdif/ackermann_cmd`` (hdif/AckermannDriveStamped); NaN or out-of-limit commands are clamped and
warned by the simulator core, and no command for ``~cmd_timeout`` seconds means stop.

``~real_time_factor``: 1 = real time, 2 = twice as fast, 0 = as fast as the CPU allows (the
nodes then see sim time racing; use it for offline-like runs only). With ``~pace_to_controller``
the simulation also waits for a command after each control period, so a slow planner on a slow
machine sees the same closed loop as on a fast one (lock-step, like a hardware-in-the-loop
simulator in synchronous mode). With ``~pace_topic`` (e.g. ``hdif/fused_costmap``) it also waits,
after every ``~pace_every_n_clouds``-th cloud, until a message on that topic carries the cloud's
stamp (costmap_node in synchronous mode, ``~sync_every_n_clouds``, then the MPPI nodelet's fusion):
the whole loop, map and costmap included, runs in lock-step as fast as the CPU allows, and a run
does not depend on how loaded the machine is. A wait longer than ``~pace_timeout`` wall seconds is
given up (counted in the result as ``pace_timeouts``); ``~pace_give_up_after`` of them in a row end
the run, but not before ``~pace_startup_timeout`` wall seconds if the paced topic has never
answered (the stack may still be loading its model on a busy machine).
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time

import rospy
import tf2_ros
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, PointCloud2
from std_msgs.msg import Float64, String
from tf2_msgs.msg import TFMessage

from hdif.msg import AckermannDriveStamped
from hdif.ros.bag_writer import SimMessages
from hdif.ros.conversions import GridMapFast
from hdif.sim.sensors import LidarScan

PUBLISHED = {
    "points": ("points", PointCloud2),
    "imu": ("imu", Imu),
    "odom": ("odom", Odometry),
    "tf": ("/tf", TFMessage),
    "terrain": ("hdif/ground_truth/terrain", GridMapFast),
    "truth": ("hdif/ground_truth/odom", Odometry),
    "events": ("hdif/ground_truth/events", String),
}


class SimNode:
    def __init__(self):
        from hdif.sim.course import load_course
        from hdif.sim.robot import RobotProfile
        from hdif.sim.safety import SafetyDriver
        from hdif.sim.scorer import Scorer
        from hdif.sim.simulator import Simulator
        from hdif.sim.world import World

        p = lambda n, d: rospy.get_param("~" + n, d)  # noqa: E731
        course = load_course(p("course", "grass_patch"))
        seed = p("seed", None)
        seed = course.seed if seed is None else int(seed)
        self.rtf = float(p("real_time_factor", 1.0))
        self.cmd_timeout = float(p("cmd_timeout", 0.5))
        self.pace = bool(p("pace_to_controller", False))
        self.exit_when_done = bool(p("exit_when_done", False))
        self.max_time = float(p("max_time", 0.0))  # simulated seconds, 0 = no limit
        self.controller_name = str(p("stack_name", "ros"))
        self.result_file = str(p("result_file", ""))  # JSON: score, trajectory, interventions
        profile = RobotProfile.load(p("robot", "atv"))
        self.world = World(course, seed)
        self.sim = Simulator(self.world, profile, seed=seed, lidar=bool(p("lidar", True)))
        self.safety = SafetyDriver(self.sim) if p("safety_driver", True) else None
        self.scorer = Scorer(course, profile, controller=self.controller_name, seed=seed)
        self.t0 = float(p("start_time", 1000.0))
        self.pubs = {k: rospy.Publisher(topic, cls, queue_size=20 if k != "points" else 2)
                     for k, (topic, cls) in PUBLISHED.items()}
        self.clock = rospy.Publisher("/clock", Clock, queue_size=10)
        self.score_pub = rospy.Publisher("hdif/sim/score", String, queue_size=1, latch=True)
        # Fault injection (the soak test, tools/soak.py): a Float64 on hdif/sim/odom_gap withholds
        # odometry for that many simulated seconds, as a driver that stalls would.
        self.odom_gap_until = -math.inf
        self.odom_withheld = 0
        rospy.Subscriber("hdif/sim/odom_gap", Float64, self.on_odom_gap, queue_size=1)
        self.messages = SimMessages(self._publish_message, self.sim, start_time=self.t0)
        self.static = tf2_ros.StaticTransformBroadcaster()
        self.static.sendTransform(self.messages.static_transforms().transforms)
        self._publish_route(course)
        self.lock = threading.Lock()
        # Lock-step waits block on this (notified by the command and pace callbacks) instead of
        # polling: six simulators polling every 0.5 ms cost a quarter of a 2-core machine.
        self.changed = threading.Condition(self.lock)
        self.cmd = (0.0, 0.0, "none")  # (speed, steer or yaw rate, kind)
        self.cmd_sim_t = None  # simulated time at which the latest command arrived
        self.cmd_seq = 0
        self.control_period = float(rospy.get_param("~control_period", 0.1))
        self.pace_topic = str(p("pace_topic", ""))
        self.pace_every = max(1, int(p("pace_every_n_clouds", 1)))
        self.pace_timeout = float(p("pace_timeout", 5.0))
        self.pace_startup_timeout = max(float(p("pace_startup_timeout", 120.0)), self.pace_timeout)
        self.wall_start = time.monotonic()
        self.paced_stamp = -math.inf
        self.pace_timeouts = 0
        self.pace_timeouts_in_a_row = 0
        # That many waits in a row without an answer: the stack is not running (a node died or never
        # started); end the run (its result marked interrupted) rather than crawl on at one cloud per
        # timeout.
        self.pace_give_up_after = int(p("pace_give_up_after", 8))
        self.clouds_sent = 0
        if self.pace_topic:
            # Any message type with a Header first (GridMap's info.header, OccupancyGrid, ...): the
            # stamp is read from the raw bytes (seq uint32, secs uint32, nsecs uint32) without
            # deserialising a whole map.
            rospy.Subscriber(self.pace_topic, rospy.AnyMsg, self.on_paced, queue_size=5)
        self.trajectory = []
        rospy.Subscriber("cmd_vel", Twist, self.on_twist, queue_size=1)
        rospy.Subscriber("hdif/ackermann_cmd", AckermannDriveStamped, self.on_ackermann, queue_size=1)

    def _publish_route(self, course):
        path = Path()
        path.header.frame_id = "odom"
        path.header.stamp = rospy.Time.from_sec(self.t0)
        for x, y in course.waypoints:
            ps = PoseStamped()
            ps.header = path.header
            ps.pose.position.x, ps.pose.position.y = float(x), float(y)
            ps.pose.orientation.w = 1.0
            path.poses.append(ps)
        self.route_pub = rospy.Publisher("waypoints", Path, queue_size=1, latch=True)
        self.route_pub.publish(path)
        self.goal_pub = rospy.Publisher("goal", PoseStamped, queue_size=1, latch=True)
        self.goal_pub.publish(path.poses[-1])

    def on_twist(self, m: Twist):
        with self.lock:
            self.cmd = (m.linear.x, m.angular.z, "twist")
            self.cmd_sim_t = self.sim.t
            self.cmd_seq += 1
            self.changed.notify_all()

    def on_ackermann(self, m: AckermannDriveStamped):
        with self.lock:
            self.cmd = (m.drive.speed, m.drive.steering_angle, "ackermann")
            self.cmd_sim_t = self.sim.t
            self.cmd_seq += 1
            self.changed.notify_all()

    def on_paced(self, m):
        buf = getattr(m, "_buff", b"")
        if len(buf) >= 12:
            secs, nsecs = struct.unpack_from("<II", buf, 4)
            with self.lock:
                self.paced_stamp = max(self.paced_stamp, secs + 1e-9 * nsecs)
                self.changed.notify_all()

    def _wait_for_paced(self, stamp: float):
        deadline = time.monotonic() + self.pace_timeout
        while not rospy.is_shutdown():
            with self.lock:
                answered = self.changed.wait_for(lambda: self.paced_stamp >= stamp - 1e-3,
                                                 timeout=min(0.1, max(0.0, deadline - time.monotonic())))
            if answered:
                self.pace_timeouts_in_a_row = 0
                return
            if time.monotonic() > deadline:
                self.pace_timeouts += 1
                self.pace_timeouts_in_a_row += 1
                with self.lock:
                    started = self.paced_stamp > -math.inf
                # Until the stack has answered once it may still be loading (torch and the model
                # take a minute on a busy machine): give up only after pace_startup_timeout then.
                startup = not started and time.monotonic() - self.wall_start < self.pace_startup_timeout
                if (self.pace_give_up_after > 0 and self.pace_timeouts_in_a_row >= self.pace_give_up_after
                        and not startup):
                    rospy.logerr(f"sim_node: {self.pace_timeouts_in_a_row} waits in a row for {self.pace_topic} "
                                 f"went unanswered: the stack is not running; ending the run (partial result)")
                    rospy.signal_shutdown("paced stack not answering")
                    return
                rospy.logwarn_throttle(10.0, f"sim_node: nothing on {self.pace_topic} for the cloud at "
                                             f"{stamp:.2f} within {self.pace_timeout} s; going on "
                                             f"({self.pace_timeouts} timeouts)")
                return

    def _command(self):
        with self.lock:
            speed, u, kind = self.cmd
            fresh = self.cmd_sim_t is not None and self.sim.t - self.cmd_sim_t <= self.cmd_timeout
        if not fresh:  # no controller, or it went quiet: the vehicle stops
            return 0.0, 0.0, "ackermann"
        return speed, u, kind

    def publish_score(self, finished: bool):
        s = self.scorer.result(completed=finished)
        row = dict(s.row())
        self.score_pub.publish(String(data=json.dumps(row)))
        return s

    def write_result(self, score, interrupted: bool = False):
        import os
        ivs = self.safety.interventions if self.safety is not None else []
        out = {"score": score.row(), "trajectory": [list(map(float, p)) for p in self.scorer.positions],
               "interventions": [{"t": iv.t, "reason": iv.reason, "x": iv.x, "y": iv.y, "what": iv.what} for iv in ivs],
               "pace_timeouts": self.pace_timeouts, "clouds_sent": self.clouds_sent}
        if interrupted:  # shut down before the course's end: what was driven so far, marked as such
            out.update(interrupted=True, sim_time_s=float(self.sim.t))
        tmp = self.result_file + ".tmp"
        with open(tmp, "w") as f:
            json.dump(out, f)
        os.replace(tmp, self.result_file)

    def on_odom_gap(self, msg):
        if math.isfinite(msg.data) and msg.data > 0:
            self.odom_gap_until = self.sim.t + msg.data  # simulator seconds, as the sink receives them
            rospy.logwarn("sim_node: withholding odometry for %.2f simulated s (hdif/sim/odom_gap)", msg.data)

    def _publish_message(self, key, msg, t):
        if key == "odom" and t < self.odom_gap_until:
            self.odom_withheld += 1
            return
        self.pubs[key].publish(msg)

    def run(self):
        try:
            finished = self._run()
        except rospy.ROSException:  # a publish racing the shutdown: topics close before is_shutdown()
            if not (rospy.is_shutdown() or rospy.core.is_shutdown_requested()):
                raise
            finished = False
        if not finished and self.result_file:
            # Shut down before the end (Ctrl-C, roslaunch stopped, a test's time limit): nothing
            # driven is lost; the result says it is partial.
            self.write_result(self.scorer.result(completed=False), interrupted=True)
            rospy.loginfo("sim_node: shut down at t=%.1f s; partial result in %s", self.sim.t, self.result_file)

    def _run(self) -> bool:
        """Step until the course is done (True, result written) or the node shuts down (False)."""
        dt = self.sim.dt_ctrl
        wall0 = time.monotonic()
        sim0 = self.sim.t
        last_score = -1.0
        last_seq = -1
        next_control = 0.0
        self.clock.publish(Clock(clock=rospy.Time.from_sec(self.t0 + self.sim.t)))
        while not rospy.is_shutdown():
            if self.pace and self.sim.t >= next_control:
                # Lock-step: once per control period, wait (wall time, at most 2 s) for a command
                # newer than the last one used.
                next_control = self.sim.t + self.control_period
                deadline = time.monotonic() + 2.0
                with self.lock:
                    while not rospy.is_shutdown() and self.cmd_seq == last_seq and time.monotonic() < deadline:
                        self.changed.wait(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
                    last_seq = self.cmd_seq
            speed, u, kind = self._command()
            events = self.sim.step_twist(speed, u) if kind == "twist" else self.sim.step(speed, u)
            if self.safety is not None:
                iv = self.safety.update(events)
                if iv is not None:
                    events.append(iv)
            self.scorer.observe(events)
            self.clock.publish(Clock(clock=rospy.Time.from_sec(self.t0 + self.sim.t)))
            self.messages.on_events(events)
            if self.pace_topic:
                for e in events:
                    if isinstance(e, LidarScan):
                        self.clouds_sent += 1
                        if self.clouds_sent % self.pace_every == 0:
                            self._wait_for_paced(self.t0 + e.t)
            finished = self.safety is not None and self.safety.done
            done = finished or (self.max_time > 0 and self.sim.t >= self.max_time)
            if self.sim.t - last_score >= 1.0 and not done:
                last_score = self.sim.t
                self.publish_score(False)
            if done:
                score = self.publish_score(finished)
                rospy.loginfo("sim_node: course finished at t=%.1f s:\n%s", self.sim.t, score.table())
                if self.result_file:
                    self.write_result(score)
                if self.exit_when_done:
                    time.sleep(1.0)  # let the latched score reach subscribers
                    rospy.signal_shutdown("course finished")
                    return True
                while not rospy.is_shutdown():
                    time.sleep(0.2)
                return True
            if self.rtf > 0 and not self.pace:
                target = wall0 + (self.sim.t - sim0) / self.rtf
                delay = target - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -1.0:  # cannot keep up: do not try to catch up in a burst
                    wall0 = time.monotonic() - (self.sim.t - sim0) / self.rtf
        return False


def main():
    rospy.init_node("sim_node")
    from hdif.sim.course import CourseError
    from hdif.sim.robot import RobotError
    try:
        node = SimNode()
    except (CourseError, RobotError, ValueError) as e:
        rospy.logfatal(f"sim_node: {e}")
        raise SystemExit(2)
    node.run()
