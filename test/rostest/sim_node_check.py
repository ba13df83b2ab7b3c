#!/usr/bin/env python3
"""rostest node for sim_node.test."""

import json
import math
import threading
import time
import unittest

import rospy
import rostest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry, Path
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import Imu, PointCloud2
from std_msgs.msg import String

from hdif.msg import AckermannDriveStamped
from hdif.ros.conversions import GridMapFast, pointcloud2_to_xyzrgb


class SimNodeCheck(unittest.TestCase):
    def test_topics_commands_and_bad_commands(self):
        lock = threading.Lock()
        seen = {}
        last = {}

        def keep(name):
            def cb(m):
                with lock:
                    seen[name] = seen.get(name, 0) + 1
                    last[name] = m

            return cb

        for name, topic, cls in (
            ("clock", "/clock", Clock),
            ("points", "points", PointCloud2),
            ("imu", "imu", Imu),
            ("odom", "odom", Odometry),
            ("terrain", "hdif/ground_truth/terrain", GridMapFast),
            ("waypoints", "waypoints", Path),
        ):
            rospy.Subscriber(topic, cls, keep(name))
        twist = rospy.Publisher("cmd_vel", Twist, queue_size=1)
        acker = rospy.Publisher("hdif/ackermann_cmd", AckermannDriveStamped, queue_size=1)

        def drive(seconds, make, until=None):
            """Publish for `seconds` of wall time, or until `until()` holds (at most 30 s): the
            simulation may run slower than real time on a loaded machine."""
            end = time.time() + (30.0 if until else seconds)
            while time.time() < end and not (until and until()):
                make()
                time.sleep(0.05)

        def speed():
            with lock:
                v = last["odom"].twist.twist.linear
            return math.hypot(v.x, v.y)

        deadline = time.time() + 30
        while time.time() < deadline and seen.get("odom", 0) == 0:
            time.sleep(0.1)
        drive(0, lambda: self._twist(twist, 3.0), until=lambda: speed() > 2.0)
        self.assertGreater(speed(), 2.0, "did not drive on cmd_vel")
        with lock:
            for name in ("clock", "points", "imu", "odom", "terrain", "waypoints"):
                self.assertGreater(seen.get(name, 0), 0, f"{name} not published")
            xyz, rgb = pointcloud2_to_xyzrgb(last["points"])
        self.assertGreater(len(xyz), 100)
        # NaN and absurd commands: clamped, the simulation goes on.
        drive(1.0, lambda: self._twist(twist, float("nan")))
        drive(1.0, lambda: acker.publish(self._ackermann(1e6, 5.0)))
        with lock:
            n = seen["odom"]
        time.sleep(1.0)
        with lock:
            self.assertGreater(seen["odom"], n, "sim stopped after bad commands")
            self.assertTrue(
                all(math.isfinite(v) for v in (last["odom"].pose.pose.position.x, last["odom"].pose.pose.position.y))
            )
        # Silence: the vehicle stops by itself.
        end = time.time() + 30.0
        while time.time() < end and speed() >= 0.5:
            time.sleep(0.1)
        self.assertLess(speed(), 0.5, "no command should mean stop")

    def test_the_score_carries_the_worlds_caches(self):
        # Latched and updated every simulated second; with ~presize_windows the pool's four
        # mappings are made before the first window.
        m = rospy.wait_for_message("hdif/sim/score", String, timeout=60.0)
        world = json.loads(m.data)["world"]
        self.assertEqual(world["tiles_max"], 64)
        self.assertTrue(1 <= world["tiles_cached"] <= 64)
        self.assertGreaterEqual(world["tiles_generated"], world["tiles_cached"])
        self.assertEqual(world["window_mappings"], 4)

    @staticmethod
    def _twist(pub, v):
        t = Twist()
        t.linear.x = v
        pub.publish(t)

    @staticmethod
    def _ackermann(speed, steer):
        m = AckermannDriveStamped()
        m.drive.speed = speed
        m.drive.steering_angle = steer
        return m


if __name__ == "__main__":
    rospy.init_node("sim_node_check")
    rostest.rosrun("hdif", "sim_node_check", SimNodeCheck)
