#!/usr/bin/env python3
"""rostest node for colorize_motion_compensation.test."""

import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2, PointField

from hdif.ros.conversions import pointcloud2_to_xyzrgb, xyzi_to_pointcloud2

SPEED = 5.0  # m/s along the odometry's x; the lidar's x is the base's y, so it moves along -y of the lidar
T0 = rospy.Time(1000)


def cloud_with_time(xyz, times, name, datatype, stamp):
    """x, y, z float32 and a per-point time field (`name`, `datatype`) after them."""
    n = len(xyz)
    dtype = {PointField.UINT32: "<u4", PointField.FLOAT32: "<f4"}[datatype]
    rec = np.zeros(n, dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4"), ("t", dtype)])
    rec["x"], rec["y"], rec["z"], rec["t"] = xyz[:, 0], xyz[:, 1], xyz[:, 2], times
    msg = PointCloud2(height=1, width=n, is_bigendian=False, point_step=16, row_step=16 * n, is_dense=False)
    msg.header.stamp, msg.header.frame_id = stamp, "lidar"
    msg.fields = [PointField(k, 4 * i, PointField.FLOAT32, 1) for i, k in enumerate("xyz")]
    msg.fields.append(PointField(name, 12, datatype, 1))
    msg.data = rec.tobytes()
    return msg


class ColorizeMotionCompensation(unittest.TestCase):
    def setUp(self):
        self.lock = threading.Lock()
        self.out = []
        self.diag = None
        rospy.Subscriber("points", PointCloud2, self._on_out, queue_size=20)
        rospy.Subscriber("/diagnostics", DiagnosticArray, self._on_diag, queue_size=20)
        self.pub_cloud = rospy.Publisher("points_raw", PointCloud2, queue_size=5)
        self.pub_odom = rospy.Publisher("odom", Odometry, queue_size=100)
        tr = TransformStamped()
        tr.header.stamp = rospy.Time.now()
        tr.header.frame_id, tr.child_frame_id = "base_link", "lidar"
        tr.transform.translation.x, tr.transform.translation.z = 0.5, 1.0
        tr.transform.rotation.z = tr.transform.rotation.w = np.sqrt(0.5)  # yaw 90 deg
        self.static = tf2_ros.StaticTransformBroadcaster()
        self.static.sendTransform(tr)
        deadline = time.time() + 20
        while time.time() < deadline and (
            self.pub_cloud.get_num_connections() == 0 or self.pub_odom.get_num_connections() == 0
        ):
            time.sleep(0.1)
        time.sleep(0.5)

    def _on_out(self, m):
        with self.lock:
            self.out.append(m)

    def _on_diag(self, m):
        for s in m.status:
            if "Colorize cloud" in s.name:
                with self.lock:
                    self.diag = (s.level, s.message, {kv.key: kv.value for kv in s.values})

    def wait_out(self, n, timeout=10.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self.lock:
                if len(self.out) >= n:
                    return self.out[n - 1]
            time.sleep(0.05)
        self.fail(f"no output cloud {n}")

    def wait_diag(self, key, value, timeout=8.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self.lock:
                if self.diag and self.diag[2].get(key) == value:
                    return self.diag
            time.sleep(0.1)
        self.fail(f"diagnostics {key!r} never {value!r}: {self.diag}")

    def test_compensates_and_counts(self):
        for k in range(21):  # T0 - 0.05 .. T0 + 0.15 at 100 Hz
            stamp = T0 + rospy.Duration.from_sec(-0.05 + 0.01 * k)
            o = Odometry()
            o.header.stamp, o.header.frame_id, o.child_frame_id = stamp, "odom", "base_link"
            o.pose.pose.position.x = SPEED * (stamp - T0).to_sec()
            o.pose.pose.orientation.w = 1.0
            self.pub_odom.publish(o)
        time.sleep(1.0)  # delivered before the clouds (they do not wait for odometry)
        xyz = np.array([[10, 1, 0], [10, 2, 0], [10, 3, 0], [10, 4, 0]], np.float32)

        # Ouster-like uint32 ns: 0, 0.04, 0.08, 0.1 s after the stamp.
        ns = np.array([0, 40_000_000, 80_000_000, 100_000_000], np.uint32)
        self.pub_cloud.publish(cloud_with_time(xyz, ns, "t", PointField.UINT32, T0))
        got, _ = pointcloud2_to_xyzrgb(self.wait_out(1))
        expected = xyz.copy()
        expected[:, 1] -= SPEED * ns * 1e-9  # the base's forward motion is the lidar's -y
        np.testing.assert_allclose(got, expected, atol=1e-4)

        # Velodyne-like float32 s relative to a stamp 0.02 s later, with a NaN and a time past the odometry.
        times = np.array([-0.02, np.nan, 0.03, 0.5], np.float32)
        self.pub_cloud.publish(cloud_with_time(xyz, times, "time", PointField.FLOAT32, T0 + rospy.Duration(0.02)))
        got, _ = pointcloud2_to_xyzrgb(self.wait_out(2))
        self.assertEqual(len(got), 3)  # the NaN-time point is dropped
        shift = np.array([-0.02, 0.03, 0.15 - 0.02])  # the last one clamped to the odometry's end
        expected = xyz[[0, 2, 3]].copy()
        expected[:, 1] -= SPEED * shift
        np.testing.assert_allclose(got, expected, atol=1e-4)

        # No time field: published unchanged and counted.
        self.pub_cloud.publish(xyzi_to_pointcloud2(xyz, np.zeros(4), "lidar", T0))
        got, _ = pointcloud2_to_xyzrgb(self.wait_out(3))
        np.testing.assert_array_equal(got, xyz)
        level, message, values = self.wait_diag("clouds without a time field", "1")
        self.assertEqual(values["clouds motion-compensated"], "2")
        self.assertEqual(values["points dropped (non-finite time)"], "1")
        self.assertEqual(values["points clamped (time outside the odometry)"], "1")
        self.assertIn("time field", values["last compensation problem"])


if __name__ == "__main__":
    rospy.init_node("colorize_motion_compensation_test")
    rostest.rosrun("hdif", "colorize_motion_compensation", ColorizeMotionCompensation)
