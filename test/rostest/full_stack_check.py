#!/usr/bin/env python3
"""rostest node for full_stack.test."""

import math
import subprocess
import threading
import time
import unittest

import roslib.packages
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry

GOAL = (110.0, 0.0)


class FullStack(unittest.TestCase):
    def start_costmap(self):
        rospy.set_param(
            "/costmap_node",
            dict(
                local_map_only=True, rate=10.0, map=dict(resolution=0.05, length_x=12.0, length_y=12.0, lookahead=4.0)
            ),
        )
        exe = roslib.packages.find_node("hdif", "costmap_node")[0]
        return subprocess.Popen([exe, "__name:=costmap_node"])

    def test_drives_stops_when_costmap_dies_and_resumes(self):
        lock = threading.Lock()
        st = {"odom": None, "cmds": [], "diag": []}

        def on_odom(m):
            with lock:
                st["odom"] = m

        def on_cmd(m):
            with lock:
                st["cmds"].append((rospy.get_time(), m.linear.x))

        def on_diag(m):
            for s in m.status:
                if "MPPI" in s.name:
                    with lock:
                        st["diag"].append((rospy.get_time(), s.level, s.message))

        rospy.Subscriber("odom", Odometry, on_odom)
        rospy.Subscriber("cmd_vel", Twist, on_cmd)
        rospy.Subscriber("/diagnostics", DiagnosticArray, on_diag)

        def pos():
            with lock:
                o = st["odom"]
            return (o.pose.pose.position.x, o.pose.pose.position.y) if o else (0.0, 0.0)

        def wait(pred, wall_timeout):
            end = time.time() + wall_timeout
            while time.time() < end and not pred():
                time.sleep(0.05)
            return pred()

        proc = self.start_costmap()
        try:
            self.assertTrue(wait(lambda: pos()[0] > 20.0, 90), f"did not drive 20 m (at {pos()})")
            proc.terminate()
            proc.wait(10)
            killed = rospy.get_time()

            # A stop (zero speed command) within 0.5 s of the last costmap, reported in /diagnostics.
            def stopped():
                with lock:
                    return any(t > killed and t - killed <= 0.5 + 0.05 and v == 0.0 for t, v in st["cmds"])

            self.assertTrue(wait(stopped, 20), "no stop command within 0.5 s of killing costmap_node")
            with lock:
                first_stop = min(t for t, v in st["cmds"] if t > killed and v == 0.0)
            self.assertLessEqual(first_stop - killed, 0.5)
            self.assertTrue(
                wait(
                    lambda: any(
                        t > killed and lvl == DiagnosticStatus.ERROR and "costmap" in msg.lower()
                        for t, lvl, msg in list(st["diag"])
                    ),
                    20,
                ),
                "the stop was not reported in /diagnostics",
            )
            x_stopped = pos()[0]
            proc = self.start_costmap()
            self.assertTrue(
                wait(lambda: pos()[0] > x_stopped + 5.0, 90), "did not drive on after costmap_node came back"
            )
            self.assertTrue(
                wait(lambda: math.hypot(pos()[0] - GOAL[0], pos()[1] - GOAL[1]) < 4.0, 150),
                f"did not reach the goal (at {pos()})",
            )
        finally:
            proc.terminate()
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()


if __name__ == "__main__":
    rospy.init_node("full_stack_check")
    rostest.rosrun("hdif", "full_stack_check", FullStack)
