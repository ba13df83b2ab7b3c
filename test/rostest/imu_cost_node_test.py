#!/usr/bin/env python3
"""rostest node for imu_cost.test."""

import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from sensor_msgs.msg import Imu

from hdif.cost import bandpower, load_profile
from hdif.geometry import rpy_to_matrix, rpy_to_quaternion
from hdif.imu_frame import vertical_acceleration
from hdif.msg import TraversabilityCost

FS = 100.0
ROLL = np.radians(30.0)  # the IMU's mount: rolled 30 degrees on base_link (a static tf)
R_BASE_IMU = rpy_to_matrix(ROLL, 0.0, 0.0)


class ImuCostNodeTest(unittest.TestCase):
    def setUp(self):
        self.costs = []
        self.diag = {}
        self.message = ""
        self.lock = threading.Lock()
        rospy.Subscriber("hdif/traversability_cost", TraversabilityCost, self.on_cost)
        rospy.Subscriber("/diagnostics", DiagnosticArray, self.on_diag)
        self.pub = rospy.Publisher("imu", Imu, queue_size=500)
        self.static_tf = tf2_ros.StaticTransformBroadcaster()
        mount = TransformStamped()
        mount.header.stamp = rospy.Time.now()
        mount.header.frame_id = "base_link"
        mount.child_frame_id = "imu"
        q = rpy_to_quaternion(ROLL, 0.0, 0.0)
        mount.transform.rotation.x, mount.transform.rotation.y, mount.transform.rotation.z = q[:3]
        mount.transform.rotation.w = q[3]
        self.static_tf.sendTransform(mount)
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
                    self.message = st.message

    def stream(self, t0, seconds, rng, frame="imu"):
        """Publish a drive's IMU as the rolled IMU reads it; returns stamps and (N, 3) in its frame."""
        t = t0 + np.arange(int(seconds * FS)) / FS
        a_base = np.stack(
            [
                0.1 * rng.normal(size=t.size),
                1.5 * np.sin(2 * np.pi * 5.0 * t) + 0.1 * rng.normal(size=t.size),
                9.81 + 0.8 * np.sin(2 * np.pi * 12.0 * t) + 0.1 * rng.normal(size=t.size),
            ],
            axis=1,
        )
        a = a_base @ R_BASE_IMU  # row-wise R^T a: the base's specific force in the IMU's axes
        for k in range(t.size):
            m = Imu()
            m.header.stamp = rospy.Time.from_sec(t[k])
            m.header.frame_id = frame
            m.linear_acceleration.x, m.linear_acceleration.y, m.linear_acceleration.z = a[k]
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
        expected = float(bandpower(vertical_acceleration(window, R_BASE_IMU), FS, 1.0, 30.0))
        self.assertAlmostEqual(last.bandpower, expected, delta=1e-3 * expected)
        raw_z = float(bandpower(window[:, 2], FS, 1.0, 30.0))  # what the node computed before
        self.assertGreater(abs(raw_z - expected), 0.05 * expected)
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
        # An IMU frame with no tf to base_link: dropped (~assume_level_imu is false), counted, said.
        self.stream(1002.0, 0.2, rng, frame="imu_unmounted")
        key = "dropped samples (no tf base <- imu)"
        deadline = time.time() + 10
        while time.time() < deadline:
            with self.lock:
                if self.diag.get(key) == "20":
                    break
            time.sleep(0.1)
        self.assertEqual(self.diag.get(key), "20")
        self.assertIn("no tf base_link <- imu_unmounted", self.message)


if __name__ == "__main__":
    rospy.init_node("imu_cost_node_test")
    rostest.rosrun("hdif", "imu_cost_check", ImuCostNodeTest)
