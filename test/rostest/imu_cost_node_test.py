#!/usr/bin/env python3
"""rostest node for imu_cost.test."""

import threading
import time
import unittest

import numpy as np
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import Imu

from hdif.cost import bandpower, load_profile
from hdif.msg import TraversabilityCost

FS = 100.0


class ImuCostNodeTest(unittest.TestCase):
    def setUp(self):
        self.costs = []
        self.diag = {}
        self.lock = threading.Lock()
        rospy.Subscriber("hdif/traversability_cost", TraversabilityCost, self.on_cost)
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diag)
        self.pub = rospy.Publisher("imu", Imu, queue_size=500)
        deadline = time.time() + 20
        while self.pub.get_num_connections() == 0 and time.time() < deadline:
            time.sleep(0.05)

    def on_cost(self, m):
        with self.lock:
            self.costs.append(m)

    def on_diag(self, m):
        for st in m.status:
            if st.name == "hdif: imu_cost":
                with self.lock:
                    self.diag = {kv.key: kv.value for kv in st.values}

    def stream(self, t0, seconds, rng):
        t = t0 + np.arange(int(seconds * FS)) / FS
        a = 9.81 + 0.8 * np.sin(2 * np.pi * 12.0 * t) + 0.1 * rng.normal(size=t.size)
        for k in range(t.size):
            m = Imu()
            m.header.stamp = rospy.Time.from_sec(t[k])
            m.header.frame_id = "imu"
            m.linear_acceleration.z = a[k]
            self.pub.publish(m)
            if k % 20 == 0:
                time.sleep(0.01)  # let the node keep up; stamps, not arrival, define the rate
        return t, a

    def test_matches_offline_and_resets_on_loop(self):
        rng = np.random.default_rng(0)
        t, a = self.stream(1000.0, 3.0, rng)
        time.sleep(1.0)
        with self.lock:
            got = list(self.costs)
        self.assertTrue(got, "no TraversabilityCost published")
        last = got[-1]
        end = last.header.stamp.to_sec()
        k = int(np.argmin(np.abs(t - end)))
        window = a[k - int(FS) + 1 : k + 1]
        expected = float(bandpower(window, FS, 1.0, 30.0))
        self.assertAlmostEqual(last.bandpower, expected, delta=1e-3 * expected)
        self.assertAlmostEqual(last.cost, min(1.0, expected / 2.0), delta=1e-3)
        self.assertAlmostEqual(last.window_length, load_profile("sim_atv").window_s)
        # Loop the "bag": time jumps back 3 s. The node must reset and keep publishing.
        self.stream(1000.0, 2.0, rng)
        deadline = time.time() + 10
        while time.time() < deadline:
            with self.lock:
                if self.diag.get("resets (time went backwards)") == "1":
                    break
            time.sleep(0.1)
        self.assertEqual(self.diag.get("resets (time went backwards)"), "1")
        with self.lock:
            after = [c for c in self.costs if c.header.stamp.to_sec() < end - 0.5]
        self.assertTrue(after, "no cost published after the reset")


if __name__ == "__main__":
    rospy.init_node("imu_cost_node_test")
    rostest.rosrun("hdif", "imu_cost_check", ImuCostNodeTest)
