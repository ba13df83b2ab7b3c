#!/usr/bin/env python3
"""rostest node for colorize_bad_input.test."""

import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TransformStamped
from sensor_msgs.msg import CameraInfo, Image, PointCloud2, PointField

from hdif.ros.conversions import pointcloud2_to_xyzrgb, xyzi_to_pointcloud2


class ColorizeBadInput(unittest.TestCase):
    def setUp(self):
        self.lock = threading.Lock()
        self.out = []
        self.diag = None
        rospy.Subscriber("points", PointCloud2, self._on_out, queue_size=20)
        rospy.Subscriber("/diagnostics", DiagnosticArray, self._on_diag, queue_size=20)
        self.pub_cloud = rospy.Publisher("points_raw", PointCloud2, queue_size=5)
        self.pub_img = rospy.Publisher("cam_a/image_raw", Image, queue_size=5)
        self.pub_info = rospy.Publisher("cam_a/camera_info", CameraInfo, queue_size=5)
        self.static = tf2_ros.StaticTransformBroadcaster()
        trs = []
        for parent, child, q in (
            ("odom", "lidar", (0.0, 0.0, 0.0, 1.0)),
            ("lidar", "cam_a_optical", (-0.5, 0.5, -0.5, 0.5)),
        ):  # z along the lidar's x
            tr = TransformStamped()
            tr.header.stamp = rospy.Time.now()
            tr.header.frame_id, tr.child_frame_id = parent, child
            (tr.transform.rotation.x, tr.transform.rotation.y, tr.transform.rotation.z, tr.transform.rotation.w) = q
            trs.append(tr)
        self.static.sendTransform(trs)
        deadline = time.time() + 20
        while time.time() < deadline and (
            self.pub_cloud.get_num_connections() == 0 or self.pub_img.get_num_connections() == 0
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

    def camera(self, stamp, width=320, height=240, info_width=None, model="plumb_bob"):
        img = Image(height=height, width=width, encoding="rgb8", is_bigendian=0, step=3 * width)
        img.header.stamp, img.header.frame_id = stamp, "cam_a_optical"
        data = np.zeros((height, width, 3), np.uint8)
        data[..., 0] = 200
        img.data = data.tobytes()
        info = CameraInfo(height=height, width=info_width or width, distortion_model=model, D=[0.0] * 5)
        info.header = img.header
        info.K = [160.0, 0, 160.0, 0, 160.0, 120.0, 0, 0, 1]
        self.pub_info.publish(info)
        self.pub_img.publish(img)

    def cloud(self, stamp, frame="lidar"):
        xyz = np.array([[5, 0, 0], [-5, 0, 0], [np.nan, 0, 0], [6, 0.5, 0.2]], np.float32)
        msg = xyzi_to_pointcloud2(xyz, np.zeros(4), frame, stamp)
        self.pub_cloud.publish(msg)

    def wait_out(self, n, timeout=5.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self.lock:
                if len(self.out) >= n:
                    return self.out[n - 1]
            time.sleep(0.05)
        self.fail(f"no output cloud #{n}")

    def wait_diag(self, key, pred, timeout=8.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self.lock:
                d = self.diag
            if d is not None and key in d[2] and pred(d[2][key]):
                return d
            time.sleep(0.1)
        self.fail(f"diagnostic {key!r} never satisfied; last: {self.diag}")

    def stale_count(self):
        with self.lock:
            d = self.diag
        return int(d[2]["cam_a: stale (no image within tolerance)"]) if d else 0

    def test_cloud_before_its_image(self):
        # The manager has one worker thread (colorize_bad_input.test): the cloud waits on it, so
        # the image must come in on the nodelet's own image thread to be matched at all.
        self.wait_diag("cam_a: stale (no image within tolerance)", lambda v: True)
        stale0 = self.stale_count()
        # The image (0.03 s off the cloud's stamp: within the tolerance) arrives 0.3 s after the cloud.
        t = rospy.Time.now()
        self.cloud(t)
        time.sleep(0.3)
        with self.lock:
            self.assertEqual(len(self.out), 0, "the cloud was published before its image arrived")
        self.camera(t + rospy.Duration(0.03))
        out = self.wait_out(1)
        xyz, rgb = pointcloud2_to_xyzrgb(out)
        self.assertEqual(len(xyz), 2)
        self.assertTrue(np.all(rgb == [200, 0, 0]))
        self.assertEqual(out.header.stamp, t)

        # The next image is 0.2 s newer than the cloud (beyond the tolerance): none will match, so
        # the cloud goes out uncoloured (empty) and is counted stale.
        t = rospy.Time.now()
        self.cloud(t)
        time.sleep(0.3)
        self.camera(t + rospy.Duration(0.2))
        self.assertEqual(self.wait_out(2).width, 0)

        # No image at all within ~image_wait (1 s): stale too; its image, arriving late, is kept
        # and colours the next cloud of that stamp.
        t = rospy.Time.now()
        self.cloud(t)
        self.assertEqual(self.wait_out(3).width, 0)
        self.camera(t)
        time.sleep(0.2)
        self.cloud(t)
        self.assertEqual(self.wait_out(4).width, 2)
        self.wait_diag("cam_a: stale (no image within tolerance)", lambda v: int(v) >= stale0 + 2)

    def test_colours_and_bad_input(self):
        # A good frame: two points in view take the image's colour; behind and NaN are dropped.
        t = rospy.Time.now()
        self.camera(t)
        time.sleep(0.1)
        self.cloud(t)
        out = self.wait_out(1)
        xyz, rgb = pointcloud2_to_xyzrgb(out)
        self.assertEqual(len(xyz), 2)
        self.assertTrue(np.all(rgb == [200, 0, 0]))
        self.assertEqual(out.header.frame_id, "lidar")
        self.assertEqual(out.header.stamp, t)

        # A cloud in a frame tf cannot resolve: a tf failure, an empty cloud still published.
        t = rospy.Time.now()
        self.camera(t)
        time.sleep(0.1)
        self.cloud(t, frame="nowhere")
        self.assertEqual(self.wait_out(2).width, 0)
        self.wait_diag("cam_a: tf failures", lambda v: int(v) >= 1)
        d = self.wait_diag("cam_a: last problem", lambda v: "tf" in v)
        self.assertEqual(d[0], DiagnosticStatus.WARN)

        # A malformed cloud (no z): rejected with the reason.
        bad = PointCloud2(
            height=1,
            width=1,
            point_step=8,
            row_step=8,
            is_bigendian=False,
            data=bytes(8),
            fields=[PointField("x", 0, PointField.FLOAT32, 1), PointField("y", 4, PointField.FLOAT32, 1)],
        )
        bad.header.stamp, bad.header.frame_id = rospy.Time.now(), "lidar"
        self.pub_cloud.publish(bad)
        self.wait_diag("clouds rejected (malformed)", lambda v: int(v) >= 1)
        self.wait_diag("last malformed cloud", lambda v: "'z'" in v)

        # An image whose size disagrees with its CameraInfo, and an unsupported distortion model.
        self.camera(rospy.Time.now(), info_width=640)
        self.wait_diag("cam_a: images rejected", lambda v: int(v) >= 1)
        time.sleep(0.05)
        self.camera(rospy.Time.now(), model="fisheye")
        self.wait_diag("cam_a: images rejected", lambda v: int(v) >= 2)
        self.wait_diag("cam_a: last problem", lambda v: "fisheye" in v)

        # A cloud no image matches: stale, published uncoloured (here: empty).
        n = len(self.out)
        self.cloud(rospy.Time.now() + rospy.Duration(30.0))
        self.assertEqual(self.wait_out(n + 1).width, 0)
        self.wait_diag("cam_a: stale (no image within tolerance)", lambda v: int(v) >= 1)

        # ... and it still colours a good frame.
        t = rospy.Time.now()
        self.camera(t)
        time.sleep(0.1)
        self.cloud(t)
        self.assertEqual(self.wait_out(n + 2).width, 2)
        self.wait_diag("points coloured", lambda v: int(v) >= 4)


if __name__ == "__main__":
    rospy.init_node("colorize_bad_input_test")
    rostest.rosrun("hdif", "colorize_bad_input", ColorizeBadInput)
