"""sim_node: the simulated proving ground as a ROS node, driving the clock.

Publishes ``/clock`` (the node owns time: set ``/use_sim_time`` true), ``points``, ``imu``,
``odom``, ``/tf`` + ``/tf_static``, ``waypoints`` (nav_msgs/Path, latched), and for evaluation only
``hdif/ground_truth/{terrain,odom,events}`` and ``hdif/sim/score`` (std_msgs/String, JSON, latched,
updated every second and when the course ends). Takes ``cmd_vel`` (geometry_msgs/Twist) and
``hdif/ackermann_cmd`` (hdif/AckermannDriveStamped); NaN or out-of-limit commands are clamped and
warned by the simulator core, and no command for ``~cmd_timeout`` seconds means stop.

``~raw_sensors`` (default false): instead of ``points`` it publishes the lidar's raw scan
``points_raw`` (x, y, z, intensity, the whole circle), ``camera/image_raw`` (rgb8,
``~camera_width`` x ``~camera_height``, at every ``~camera_every_n_scans``-th scan's stamp) with
``camera/camera_info``, the static ``camera -> camera_optical`` transform, and for evaluation
``hdif/ground_truth/points`` (the raw points with the world's colour, rgb NaN where the rendered
image does not show them: outside its view or hidden behind something nearer; a uint8 field
``hidden``: 1 where hidden whatever the canopy's draw). hdif/ColorizeCloud turns them into ``points`` (docs/colorize.md).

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

Lock-step is exact (the same trial gives the same trajectory on any load): the simulator
publishes a step's messages, waits for the paced costmap, and only then advances ``/clock``, so a
controller tick at that time sees the costmap and odometry of that step; it ticks where the
controller's ROS timer does (``~control_period`` must be the controller's period: a sim-time
timer fires at the first clock at or past each ``start + k * period``, start being the first
clock) and waits for the command stamped with that clock (``hdif/ackermann_cmd``; Twist commands
are ignored once an Ackermann one came, the stack sends each command as both). Before the first
clock it waits for the stack's subscriptions and publishers, so no early message is lost and the
controller's timer starts at the first clock (the start-up wait is ``~pace_startup_timeout``).
The controller must not tick before it has the odometry of its tick (the MPPI nodelet's
``~lockstep_odom_wait``). What still depends on timing is reported: ``pace_timeouts`` and
``command_timeouts`` (waits given up) and ``tick_misses`` (a command for another clock than the
expected tick) in the result; a run with any of them is not guaranteed to repeat.

``~stall_timeout`` (wall seconds, default 300, 0 = off): those waits run in the main loop, and a
loop that hangs (a blocking lock acquire that never returns) never reaches them. A watchdog thread
(hdif.stall_watchdog) sees a beat every simulation step; after ``~stall_timeout`` without one it
dumps every thread's stack to stderr (the trial's log), writes the partial result marked
``"stalled": true`` (``stall_wall_s``) and ends the process with status 75 (``os._exit``: a normal
shutdown may block on the held lock). It is raised to at least the longest gap between two steps of
a live run (``~pace_startup_timeout`` + ``~command_timeout`` + ``~pace_timeout``).
"""

from __future__ import annotations

import json
import math
import struct
import threading
import time

import rospy
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, Twist
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, Imu, PointCloud2
from std_msgs.msg import Float64, String
from tf2_msgs.msg import TFMessage

from hdif.msg import AckermannDriveStamped
from hdif.ros.bag_writer import SimMessages
from hdif.ros.conversions import GridMapFast
from hdif.sim.sensors import LidarScan
from hdif.stall_watchdog import StallWatchdog, end_stalled_process, stall_fields
from hdif.wait_give_ups import WaitGiveUps

PUBLISHED = {
    "points": ("points", PointCloud2),
    "imu": ("imu", Imu),
    "odom": ("odom", Odometry),
    "tf": ("/tf", TFMessage),
    "terrain": ("hdif/ground_truth/terrain", GridMapFast),
    "truth": ("hdif/ground_truth/odom", Odometry),
    "events": ("hdif/ground_truth/events", String),
}
RAW_SENSORS = {
    "points_raw": ("points_raw", PointCloud2),
    "truth_points": ("hdif/ground_truth/points", PointCloud2),
    "image": ("camera/image_raw", Image),
    "camera_info": ("camera/camera_info", CameraInfo),
}


class SimNode:
    """The simulated proving ground as a ROS node: sensors and /clock out, commands in, a score at the end."""

    def __init__(self):
        p = lambda n, d: rospy.get_param("~" + n, d)  # noqa: E731
        course = self._build_simulation(p)
        self._advertise(course)
        self.lock = threading.Lock()
        # Lock-step waits block on this (notified by the command and pace callbacks) instead of
        # polling: six simulators polling every 0.5 ms cost a quarter of a 2-core machine.
        self.changed = threading.Condition(self.lock)
        self.cmd = (0.0, 0.0, "none")  # (speed, steer or yaw rate, kind)
        self.cmd_sim_t = None  # simulated time at which the latest command arrived
        self.cmd_seq = 0
        self.control_period = float(rospy.get_param("~control_period", 0.1))
        self._configure_pacing(p)
        self._configure_stall(p)
        self.trajectory = []
        self.sim_has_lidar = bool(p("lidar", True))
        self._cmd_subs = [
            rospy.Subscriber("cmd_vel", Twist, self.on_twist, queue_size=1),
            rospy.Subscriber("hdif/ackermann_cmd", AckermannDriveStamped, self.on_ackermann, queue_size=1),
        ]
        # The other nodes' wait give-ups (hdif.wait_give_ups), for the result: a run with any may not repeat.
        self.wait_give_ups = WaitGiveUps()
        if self.result_file:
            rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diagnostics, queue_size=10)

    def on_diagnostics(self, msg):
        self.wait_give_ups.update(msg.status)

    def _build_simulation(self, p):
        """Course, robot, world, simulator, safety driver and scorer from the parameters; returns the course."""
        from hdif.sim.course import load_course
        from hdif.sim.robot import RobotProfile
        from hdif.sim.safety import SafetyDriver
        from hdif.sim.scorer import Scorer
        from hdif.sim.simulator import Simulator
        from hdif.sim.world import World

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
        # ~raw_sensors: the lidar's raw cloud (points_raw, x y z intensity, the whole circle) and a
        # rendered camera (camera/image_raw + camera/camera_info) instead of the coloured `points`;
        # hdif/ColorizeCloud makes `points` from them (docs/colorize.md).
        self.raw_sensors = bool(p("raw_sensors", False))
        camera = None
        if self.raw_sensors:
            from hdif.sim.camera import Camera

            camera = Camera(profile, int(p("camera_width", 320)), int(p("camera_height", 240)), seed=seed)
        self.sim = Simulator(
            self.world,
            profile,
            seed=seed,
            lidar=bool(p("lidar", True)),
            raw_lidar=self.raw_sensors,
            camera=camera,
            camera_every_n_scans=int(p("camera_every_n_scans", 1)),
            # The world's window mappings sized for the lidar's largest box and resident from the
            # start: its RSS does not step up when a larger window first comes (docs/reliability.md).
            presize_windows=bool(p("presize_windows", False)),
        )
        self.safety = SafetyDriver(self.sim) if p("safety_driver", True) else None
        self.scorer = Scorer(course, profile, controller=self.controller_name, seed=seed)
        self.t0 = float(p("start_time", 1000.0))
        return course

    def _advertise(self, course) -> None:
        """Sensor, clock and score publishers, the fault-injection subscriber, static tf and the route."""
        published = dict(PUBLISHED, **(RAW_SENSORS if self.raw_sensors else {}))
        self.pubs = {
            k: rospy.Publisher(topic, cls, queue_size=20 if k not in ("points", "points_raw", "image") else 2)
            for k, (topic, cls) in published.items()
        }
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

    def _configure_pacing(self, p) -> None:
        """Lock-step pacing to the stack (~pace_topic) and its timeouts; subscribes to the pace topic."""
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
        # Wall seconds a lock-step tick waits for the controller's command before going on without it.
        self.command_timeout = float(p("command_timeout", 10.0))
        self.command_timeouts = 0
        self.tick_misses = 0
        self.ackermann_seen = False
        self.cmd_stamp_ns = None  # the latest Ackermann command's stamp (lock-step: the tick it answers)
        self.clouds_sent = 0
        self._pace_sub = None
        if self.pace_topic:
            # Any message type with a Header first (GridMap's info.header, OccupancyGrid, ...): the
            # stamp is read from the raw bytes (seq uint32, secs uint32, nsecs uint32) without
            # deserialising a whole map.
            self._pace_sub = rospy.Subscriber(self.pace_topic, rospy.AnyMsg, self.on_paced, queue_size=5)

    def _configure_stall(self, p) -> None:
        """``~stall_timeout``: wall seconds without a simulation step before the watchdog ends the run."""
        timeout = float(p("stall_timeout", 300.0))
        # The longest gap between two steps of a live run: the start-up wait for the stack before
        # the first step, then a tick's wait for its command and a cloud's wait for its costmap.
        floor = self.pace_startup_timeout + self.command_timeout + self.pace_timeout
        if 0 < timeout < floor:
            rospy.logwarn(
                "sim_node: ~stall_timeout %.0f s is shorter than a live run's longest gap between two steps "
                "(~pace_startup_timeout + ~command_timeout + ~pace_timeout); using %.0f s",
                timeout,
                floor,
            )
            timeout = floor
        self.stall_timeout = timeout
        self.watchdog = StallWatchdog(timeout, self._on_stall, name="sim_node stall watchdog")

    def _on_stall(self, idle_s: float) -> None:
        """The watchdog's call, on its own thread: no step for ``~stall_timeout`` wall s. Stacks to
        stderr, the partial result marked stalled, then the process ends (hdif.stall_watchdog).
        Takes no lock of this node's: the main thread may be stuck holding or waiting for one."""
        write = None
        if self.result_file:

            def write():
                extra = stall_fields(idle_s, self.stall_timeout)
                self.write_result(self.scorer.result(completed=False), interrupted=True, extra=extra)

        end_stalled_process(
            f"sim_node: stalled: no simulation step for {idle_s:.0f} wall s (~stall_timeout "
            f"{self.stall_timeout:g} s) at t={self.sim.t:.2f} sim s",
            write,
        )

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
        """Take a cmd_vel command (ignored while paced and an Ackermann command has been seen)."""
        with self.lock:
            if self.pace and self.ackermann_seen:  # the same command as the Ackermann one, which carries its tick
                return
            self.cmd = (m.linear.x, m.angular.z, "twist")
            self.cmd_sim_t = self.sim.t
            self.cmd_seq += 1
            self.changed.notify_all()

    def on_ackermann(self, m: AckermannDriveStamped):
        """Take an Ackermann command, remembering the stamp of the tick it answers."""
        with self.lock:
            self.cmd = (m.drive.speed, m.drive.steering_angle, "ackermann")
            self.cmd_sim_t = self.sim.t
            self.ackermann_seen = True
            self.cmd_stamp_ns = m.header.stamp.to_nsec()
            self.cmd_seq += 1
            self.changed.notify_all()

    def on_paced(self, m):
        """Note the stamp of a message on the pace topic (read from the raw header bytes)."""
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
                answered = self.changed.wait_for(
                    lambda: self.paced_stamp >= stamp - 1e-3, timeout=min(0.1, max(0.0, deadline - time.monotonic()))
                )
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
                if (
                    self.pace_give_up_after > 0
                    and self.pace_timeouts_in_a_row >= self.pace_give_up_after
                    and not startup
                ):
                    rospy.logerr(
                        f"sim_node: {self.pace_timeouts_in_a_row} waits in a row for {self.pace_topic} "
                        f"went unanswered: the stack is not running; ending the run (partial result)"
                    )
                    rospy.signal_shutdown("paced stack not answering")
                    return
                rospy.logwarn_throttle(
                    10.0,
                    f"sim_node: nothing on {self.pace_topic} for the cloud at "
                    f"{stamp:.2f} within {self.pace_timeout} s; going on "
                    f"({self.pace_timeouts} timeouts)",
                )
                return

    def _command(self):
        with self.lock:
            speed, u, kind = self.cmd
            fresh = self.cmd_sim_t is not None and self.sim.t - self.cmd_sim_t <= self.cmd_timeout
        if not fresh:  # no controller, or it went quiet: the vehicle stops
            return 0.0, 0.0, "ackermann"
        return speed, u, kind

    def publish_score(self, finished: bool):
        """Publish the run's score so far (latched) and return it."""
        s = self.scorer.result(completed=finished)
        row = dict(s.row())
        # The world's caches, for a soak whose warm-up ends when they are full (tools/soak.py).
        row["world"] = {
            "tiles_cached": self.world.tiles_cached,
            "tiles_max": self.world.max_tiles,
            "tiles_generated": self.world.tiles_generated,
            "window_mappings": self.world.window_memory.mapped,
        }
        self.score_pub.publish(String(data=json.dumps(row)))
        return s

    def write_result(self, score, interrupted: bool = False, extra: dict | None = None):
        """Write ~result_file: score, trajectory, interventions, whether the run was interrupted,
        and ``extra`` fields (a stall's, hdif.stall_watchdog.stall_fields)."""
        import os

        ivs = self.safety.interventions if self.safety is not None else []
        out = {
            "score": score.row(),
            "trajectory": [list(map(float, p)) for p in self.scorer.positions],
            "interventions": [{"t": iv.t, "reason": iv.reason, "x": iv.x, "y": iv.y, "what": iv.what} for iv in ivs],
            "pace_timeouts": self.pace_timeouts,
            "clouds_sent": self.clouds_sent,
            "wait_give_ups": self.wait_give_ups.as_dict(),
        }
        if self.pace:
            out.update(command_timeouts=self.command_timeouts, tick_misses=self.tick_misses)
        if interrupted:  # shut down before the course's end: what was driven so far, marked as such
            out.update(interrupted=True, sim_time_s=float(self.sim.t))
        out.update(extra or {})
        tmp = self.result_file + ".tmp"
        with open(tmp, "w") as f:
            json.dump(out, f)
        os.replace(tmp, self.result_file)

    def on_odom_gap(self, msg):
        """Fault injection: withhold odometry for the given simulated seconds."""
        if math.isfinite(msg.data) and msg.data > 0:
            self.odom_gap_until = self.sim.t + msg.data  # simulator seconds, as the sink receives them
            rospy.logwarn("sim_node: withholding odometry for %.2f simulated s (hdif/sim/odom_gap)", msg.data)

    def _publish_message(self, key, msg, t):
        if key == "odom" and t < self.odom_gap_until:
            self.odom_withheld += 1
            return
        self.pubs[key].publish(msg)

    def run(self):
        """Run the simulation until the course is done or the node shuts down; a run cut short still writes its partial result."""
        self.watchdog.start()
        try:
            finished = self._run()
        except rospy.ROSException:  # a publish racing the shutdown: topics close before is_shutdown()
            if not (rospy.is_shutdown() or rospy.core.is_shutdown_requested()):
                raise
            finished = False
        finally:
            self.watchdog.stop()
        if not finished and self.result_file:
            # Shut down before the end (Ctrl-C, roslaunch stopped, a test's time limit): nothing
            # driven is lost; the result says it is partial.
            self.write_result(self.scorer.result(completed=False), interrupted=True)
            rospy.loginfo("sim_node: shut down at t=%.1f s; partial result in %s", self.sim.t, self.result_file)

    def _run(self) -> bool:
        """Step until the course is done (True, result written) or the node shuts down (False)."""
        if self.pace:
            return self._run_lockstep()
        wall0 = time.monotonic()
        sim0 = self.sim.t
        self.clock.publish(Clock(clock=rospy.Time.from_sec(self.t0 + self.sim.t)))
        while not rospy.is_shutdown():
            speed, u, kind = self._command()
            events = self._step(speed, u, kind)
            self.clock.publish(Clock(clock=rospy.Time.from_sec(self.t0 + self.sim.t)))
            self.messages.on_events(events)
            if self.pace_topic:
                self._pace_clouds(events)
            if self._end_of_step():
                return True
            if self.rtf > 0:
                target = wall0 + (self.sim.t - sim0) / self.rtf
                delay = target - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                elif delay < -1.0:  # cannot keep up: do not try to catch up in a burst
                    wall0 = time.monotonic() - (self.sim.t - sim0) / self.rtf
        return False

    def _step(self, speed, u, kind):
        self.watchdog.beat()
        events = self.sim.step_twist(speed, u) if kind == "twist" else self.sim.step(speed, u)
        if self.safety is not None:
            iv = self.safety.update(events)
            if iv is not None:
                events.append(iv)
        self.scorer.observe(events)
        return events

    def _pace_clouds(self, events):
        for e in events:
            if isinstance(e, LidarScan):
                self.clouds_sent += 1
                if self.clouds_sent % self.pace_every == 0:
                    self._wait_for_paced(self.t0 + e.t)

    def _end_of_step(self) -> bool:
        """Scores every simulated second; at the course's end (or max_time) writes the result."""
        finished = self.safety is not None and self.safety.done
        done = finished or (self.max_time > 0 and self.sim.t >= self.max_time)
        if self.sim.t - self._last_score >= 1.0 and not done:
            self._last_score = self.sim.t
            self.publish_score(False)
        if not done:
            return False
        score = self.publish_score(finished)
        rospy.loginfo("sim_node: course finished at t=%.1f s:\n%s", self.sim.t, score.table())
        if self.result_file:
            self.write_result(score)
        self.watchdog.stop()  # what follows waits for the shutdown, not for steps
        if self.exit_when_done:
            time.sleep(1.0)  # let the latched score reach subscribers
            rospy.signal_shutdown("course finished")
            return True
        while not rospy.is_shutdown():
            time.sleep(0.2)
        return True

    _last_score = -1.0

    def _wait_for_stack(self):
        """Lock-step start: before the first clock, until every node that takes part is connected
        (clouds and odometry subscribed, the paced topic and the commands advertised), so the
        controller's sim-time timer starts at the first clock and no early message is lost."""
        deadline = time.monotonic() + self.pace_startup_timeout
        while not rospy.is_shutdown() and time.monotonic() < deadline:
            ready = (
                self.pubs["odom"].get_num_connections() > 0
                and (not self.sim_has_lidar or self.pubs["points"].get_num_connections() > 0)
                and (self._pace_sub is None or self._pace_sub.get_num_connections() > 0)
                and any(s.get_num_connections() > 0 for s in self._cmd_subs)
            )
            if ready:
                # A connection shows that a node advertised; its timer is made right after.
                time.sleep(0.5)
                return True
            time.sleep(0.05)
        rospy.logwarn(
            "sim_node: the stack did not connect within %.0f s; starting anyway (this run may not repeat exactly)",
            self.pace_startup_timeout,
        )
        return False

    def _wait_for_command(self, stamp_ns: int, last_seq: int) -> int:
        """Lock-step tick: wait (wall, ``~command_timeout``) for the command stamped ``stamp_ns``.
        Returns the command sequence number now in use."""
        deadline = time.monotonic() + self.command_timeout
        # A stack that publishes Ackermann commands is waited for on those (they carry the tick).
        ackermann = self._cmd_subs[1].get_num_connections() > 0
        with self.lock:

            def answered():
                if ackermann or self.ackermann_seen:
                    return self.cmd_stamp_ns is not None and self.cmd_stamp_ns >= stamp_ns
                return self.cmd_seq != last_seq

            while not rospy.is_shutdown() and not answered() and time.monotonic() < deadline:
                self.changed.wait(timeout=min(0.1, max(0.0, deadline - time.monotonic())))
            ok = answered()
            if ok and self.ackermann_seen and self.cmd_stamp_ns != stamp_ns:
                self.tick_misses += 1
            if ok:
                # Freshness from the tick, not from the arrival time.
                self.cmd_sim_t = (stamp_ns - self._t0_ns) * 1e-9 if self.ackermann_seen else self.sim.t
            seq = self.cmd_seq
        if not ok and not rospy.is_shutdown():
            self.command_timeouts += 1
            rospy.logwarn_throttle(
                10.0,
                f"sim_node: no command for the tick at {stamp_ns * 1e-9:.3f} within "
                f"{self.command_timeout} s; going on ({self.command_timeouts} timeouts)",
            )
        return seq

    def _run_lockstep(self) -> bool:
        """Lock-step: messages of a step, the paced costmap, then the clock; a tick where the
        controller's timer fires waits for its command (module docstring)."""
        period_ns = round(self.control_period * 1e9)
        clock = rospy.Time.from_sec(self.t0 + self.sim.t)
        self._t0_ns = rospy.Time.from_sec(self.t0).to_nsec()
        self._wait_for_stack()
        self.clock.publish(Clock(clock=clock))
        # roscpp's sim-time timer made before the first clock fires at that clock (a jump) and
        # then every period from it; the first clock is the start of the controller's schedule.
        next_tick = clock.to_nsec()
        last_seq = -1
        while not rospy.is_shutdown():
            now_ns = clock.to_nsec()
            if now_ns >= next_tick:
                last_seq = self._wait_for_command(now_ns, last_seq)
                next_tick += period_ns  # roscpp: the next expected time is the last one + period
                if next_tick + period_ns < now_ns:
                    next_tick = now_ns
            speed, u, kind = self._command()
            events = self._step(speed, u, kind)
            self.messages.on_events(events)
            if self.pace_topic:
                self._pace_clouds(events)
            clock = rospy.Time.from_sec(self.t0 + self.sim.t)
            self.clock.publish(Clock(clock=clock))
            if self._end_of_step():
                return True
        return False


def main():
    """Run the node; a bad course or robot ends it with one fatal log line."""
    rospy.init_node("sim_node")
    from hdif.sim.course import CourseError
    from hdif.sim.robot import RobotError

    try:
        node = SimNode()
    except (CourseError, RobotError, ValueError) as e:
        rospy.logfatal(f"sim_node: {e}")
        raise SystemExit(2) from None
    node.run()
