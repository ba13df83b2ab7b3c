#!/usr/bin/env python3
"""rostest node for sim_node_partial.test."""

import json
import os
import time
import unittest

import rosnode
import rospy
import rostest
from geometry_msgs.msg import Twist
from nav_msgs.msg import Odometry


class PartialResult(unittest.TestCase):
    def test_shutdown_writes_a_partial_result(self):
        path = rospy.get_param("/sim_node/result_file")
        if os.path.exists(path):
            os.unlink(path)  # left by an earlier run
        odom = []
        rospy.Subscriber("odom", Odometry, lambda m: odom.append(m.pose.pose.position.x), queue_size=10)
        cmd = rospy.Publisher("cmd_vel", Twist, queue_size=1)
        deadline = time.monotonic() + 40.0
        while time.monotonic() < deadline and not (odom and odom[-1] - odom[0] > 5.0):
            t = Twist()
            t.linear.x = 3.0
            cmd.publish(t)
            time.sleep(0.05)
        self.assertTrue(odom and odom[-1] - odom[0] > 5.0, "the vehicle did not drive 5 m")
        rosnode.kill_nodes(["/sim_node"])
        deadline = time.monotonic() + 20.0
        while time.monotonic() < deadline and not os.path.exists(path):
            time.sleep(0.1)
        self.assertTrue(os.path.exists(path), f"no result file at {path} after shutdown")
        res = json.loads(open(path).read())
        self.assertTrue(res["interrupted"])
        self.assertFalse(res["score"]["completed"])
        self.assertGreater(res["sim_time_s"], 1.0)
        self.assertGreater(res["score"]["distance_m"], 4.0)
        self.assertGreater(len(res["trajectory"]), 2)


if __name__ == "__main__":
    rospy.init_node("sim_node_partial_check")
    rostest.rosrun("hdif", "sim_node_partial_check", PartialResult)
