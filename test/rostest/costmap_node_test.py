#!/usr/bin/env python3
"""rostest node for costmap_node_bad_input.test: outputs, and every kind of bad input.

It writes a small dense model checkpoint (and a corrupt copy) to a temporary folder, starts
costmap_node itself (the model must exist before the node starts), feeds synthetic clouds, odometry
and tf, and reads the node's outputs and /diagnostics.
"""

import os
import shutil
import subprocess
import tempfile
import threading
import time
import unittest

import numpy as np
import roslib.packages
import rospy
import rostest
import tf2_ros
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import OccupancyGrid, Odometry
from sensor_msgs.msg import PointCloud2

from hdif.learning.checkpoint import save_checkpoint
from hdif.models import build_model
from hdif.ros.conversions import GridMapFast, gridmap_to_arrays, xyzrgb_to_pointcloud2

NODE = "costmap"


class Harness:
    def __init__(self):
        self.lock = threading.Lock()
        self.costmaps, self.maps, self.grids = [], [], []
        self.diag = None
        rospy.Subscriber("hdif/costmap", GridMapFast, lambda m: self._add(self.costmaps, m))
        rospy.Subscriber("hdif/local_map", GridMapFast, lambda m: self._add(self.maps, m))
        rospy.Subscriber("hdif/costmap_grid", OccupancyGrid, lambda m: self._add(self.grids, m))
        rospy.Subscriber("/diagnostics", DiagnosticArray, self._on_diag)
        self.pub_cloud = rospy.Publisher("points", PointCloud2, queue_size=5)
        self.pub_odom = rospy.Publisher("odom", Odometry, queue_size=50)
        self.tf = tf2_ros.TransformBroadcaster()
        self.static = tf2_ros.StaticTransformBroadcaster()
        st = TransformStamped()
        st.header.frame_id, st.child_frame_id = "base_link", "lidar"
        st.transform.translation.z = 1.5
        st.transform.rotation.w = 1.0
        self.static.sendTransform(st)
        self.proc = None

    def _add(self, lst, m):
        with self.lock:
            lst.append(m)

    def _on_diag(self, m):
        for s in m.status:
            if s.name == "hdif: costmap_node":
                with self.lock:
                    self.diag = (s.level, s.message, {kv.key: kv.value for kv in s.values})

    def start(self, **params):
        self.stop()
        with self.lock:
            self.costmaps.clear(), self.maps.clear(), self.grids.clear()
            self.diag = None
        rospy.set_param(
            f"/{NODE}",
            dict(
                rate=20.0,
                method="dense",
                speeds=[2.0, 6.0],
                max_points=20000,
                map=dict(resolution=0.05, length_x=6.0, length_y=6.0, lookahead=2.0),
                **params,
            ),
        )
        # catkin's devel/install relay first (it runs the venv interpreter), as roslaunch does.
        exe = roslib.packages.find_node("hdif", "costmap_node")[0]
        self.proc = subprocess.Popen([exe, f"__name:={NODE}"])
        deadline = time.time() + 60
        while time.time() < deadline and self.pub_cloud.get_num_connections() == 0:
            time.sleep(0.1)
        assert self.pub_cloud.get_num_connections() > 0, "costmap_node did not subscribe"

    def stop(self):
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
            self.proc = None

    def odom(self, t, x, y=0.0, yaw=0.0, speed=2.0, q=None, send_tf=True):
        o = Odometry()
        o.header.stamp = rospy.Time.from_sec(t)
        o.header.frame_id, o.child_frame_id = "odom", "base_link"
        o.pose.pose.position.x, o.pose.pose.position.y = x, y
        o.pose.pose.orientation.z, o.pose.pose.orientation.w = np.sin(yaw / 2), np.cos(yaw / 2)
        if q is not None:
            (
                o.pose.pose.orientation.x,
                o.pose.pose.orientation.y,
                o.pose.pose.orientation.z,
                o.pose.pose.orientation.w,
            ) = q
        o.twist.twist.linear.x = speed
        self.pub_odom.publish(o)
        if not send_tf:
            return
        tr = TransformStamped()
        tr.header = o.header
        tr.child_frame_id = "base_link"
        tr.transform.translation.x, tr.transform.translation.y = x, y
        tr.transform.rotation = o.pose.pose.orientation
        self.tf.sendTransform(tr)

    def cloud(self, t, n=3000, frame="lidar", nan=0, seed=0, colourless=0):
        rng = np.random.default_rng(seed)
        xyz = np.column_stack([rng.uniform(0, 5, n), rng.uniform(-3, 3, n), rng.normal(-1.5, 0.02, n)]).astype(
            np.float32
        )
        if nan:
            xyz[:nan, 0] = np.nan
        rgb = rng.integers(0, 255, (n, 3), dtype=np.uint8)
        msg = xyzrgb_to_pointcloud2(xyz, rgb, frame, rospy.Time.from_sec(t))
        if colourless:  # rgb NaN, as hdif/ColorizeCloud marks points no camera coloured
            pts = np.frombuffer(msg.data, dtype=np.uint8).copy().reshape(-1, 16)
            pts[-colourless:, 12:16] = np.full(colourless, np.nan, "<f4").view(np.uint8).reshape(-1, 4)
            msg.data = pts.tobytes()
        self.pub_cloud.publish(msg)

    def drive(self, t0, seconds, x0=0.0, **cloud_kw):
        """Odometry at 50 Hz, a cloud every 0.1 s, stamps from t0, in (about) real time."""
        t = t0
        k = 0
        while t < t0 + seconds:
            self.odom(t, x0 + 2.0 * (t - t0))
            if k % 5 == 2:
                self.cloud(t, **cloud_kw)
            time.sleep(0.02)
            t += 0.02
            k += 1
        return t

    def wait_diag(self, key, pred, timeout=8.0):
        deadline = time.time() + timeout
        while time.time() < deadline:
            with self.lock:
                d = self.diag
            if d is not None and pred(d[2].get(key)):
                return d
            time.sleep(0.1)
        return self.diag


class CostmapNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="hdif_costmap_test_")
        torch_model = build_model({"type": "dense-fourier-vel"})
        cls.model = os.path.join(cls.tmp, "dense")
        save_checkpoint(cls.model, torch_model, cost_statistics={"min": 0.0, "max": 1.0})
        cls.corrupt = os.path.join(cls.tmp, "corrupt")
        shutil.copy(cls.model + ".json", cls.corrupt + ".json")
        with open(cls.model + ".safetensors", "rb") as f:
            blob = f.read()
        with open(cls.corrupt + ".safetensors", "wb") as f:
            f.write(blob[: len(blob) // 2])
        # A sidecar with an integer where a list is expected (it used to escape as TypeError).
        import json

        cls.wrong_type = os.path.join(cls.tmp, "wrong_type")
        shutil.copy(cls.model + ".safetensors", cls.wrong_type + ".safetensors")
        with open(cls.model + ".json") as f:
            meta = json.load(f)
        meta["model"]["trunk_channels"] = 3
        with open(cls.wrong_type + ".json", "w") as f:
            json.dump(meta, f)
        cls.h = Harness()

    @classmethod
    def tearDownClass(cls):
        cls.h.stop()
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_outputs_and_bad_input(self):
        # One test method (the steps share one running node, in order, and pass the drive's time on).
        h = self.h
        h.start(model=self.model)
        t = self._check_outputs(h)
        self._check_no_stale_republish(h)
        t = self._check_bad_clouds(h, t)
        t = self._check_frame_ids(h, t)
        self._check_quaternions(h, t)
        t = self._check_stamp_outliers(h, t)
        self._check_jump_and_loop_reset(h, t)
        self.assertIsNone(h.proc.poll(), "costmap_node died")

    def _check_outputs(self, h):
        """The costmap, the map and the grids come out with their layers; returns the drive's end time."""
        t = h.drive(100.0, 1.5)
        time.sleep(1.0)
        with h.lock:
            self.assertTrue(h.costmaps and h.maps and h.grids, "an output topic was not published")
            cm = h.costmaps[-1]
            newest = max(c.info.header.stamp.to_sec() for c in h.costmaps)
        data = gridmap_to_arrays(cm)
        self.assertEqual(list(data.layers), ["cost", "cost_v2.0", "cost_v6.0", "unknown", "confidence"])
        self.assertTrue(np.all((data["confidence"] >= 0) & (data["confidence"] <= 1)))
        self.assertTrue(np.all(data["confidence"][data["unknown"] > 0.5] == 0))
        self.assertEqual(data.frame_id, "odom")
        self.assertEqual(data.geometry.rows, 120)
        self.assertTrue(np.all((data["cost"] >= 0) & (data["cost"] <= 1)))
        self.assertLessEqual(newest, t)
        self.assertEqual(
            set(gridmap_to_arrays(h.maps[-1]).layers),
            {"r", "g", "b", "height_min", "height_max", "height_mean", "height_std", "unknown"},
        )
        level, _, _ = h.wait_diag("costmaps published", lambda v: v is not None and int(v) > 0)
        self.assertEqual(level, DiagnosticStatus.OK)
        return t

    def _check_no_stale_republish(self, h):
        """No stale map republished as new: inputs stop, so do costmaps."""
        time.sleep(0.5)
        with h.lock:
            n = len(h.costmaps)
        time.sleep(1.5)
        with h.lock:
            self.assertEqual(len(h.costmaps), n, "costmaps kept coming without new clouds")
        d = h.wait_diag("map age [s]", lambda v: v is not None and float(v) > 1.0)
        self.assertEqual(d[0], DiagnosticStatus.WARN)
        self.assertIn("stale", d[1])

    def _check_bad_clouds(self, h, t):
        """NaN points (and points with rgb NaN, colourless), an empty cloud, a cloud in a frame tf
        cannot resolve, a huge cloud."""
        t = h.drive(t, 0.6, x0=3.0, nan=500, colourless=400)
        self.assertIsNotNone(h.wait_diag("points dropped (NaN/inf)", lambda v: v is not None and int(v) >= 500))
        d = h.wait_diag("points without colour (not mapped)", lambda v: v is not None and int(v) >= 400)
        self.assertGreaterEqual(int(d[2].get("points without colour (not mapped)", 0)), 400)
        h.cloud(t, n=0)
        self.assertIsNotNone(h.wait_diag("clouds empty", lambda v: v == "1"))
        h.odom(t + 0.02, 4.3)
        h.cloud(t + 0.02, frame="nowhere")
        self.assertIsNotNone(h.wait_diag("clouds dropped (tf)", lambda v: v is not None and int(v) >= 1))
        t = h.drive(t + 0.04, 0.6, x0=4.4, n=60000)
        self.assertIsNotNone(h.wait_diag("points subsampled away (max_points)", lambda v: v is not None and int(v) > 0))
        return t

    def _check_frame_ids(self, h, t):
        """Frame ids as ROS users write them: "/lidar" is lidar, "" is refused and counted."""
        tf_drops = int(h.diag[2].get("clouds dropped (tf)", "0"))
        t = h.drive(t, 0.6, x0=5.6, frame="/lidar")
        time.sleep(0.5)
        self.assertEqual(int(h.diag[2].get("clouds dropped (tf)", "0")), tf_drops, "'/lidar' was not resolved")
        h.odom(t + 0.02, 6.8)
        h.cloud(t + 0.02, frame="")
        self.assertIsNotNone(h.wait_diag("clouds rejected (frame_id)", lambda v: v == "1"))
        return t

    def _check_quaternions(self, h, t):
        """Quaternions: zero-norm odometry is refused, a non-unit one is normalised; both counted."""
        h.odom(t + 0.03, 6.8, q=(0.0, 0.0, 0.0, 0.0), send_tf=False)
        self.assertIsNotNone(h.wait_diag("odometry rejected (quaternion)", lambda v: v == "1"))
        h.odom(t + 0.04, 6.8, q=(0.0, 0.0, 0.0, 2.0), send_tf=False)
        self.assertIsNotNone(h.wait_diag("odometry quaternions normalised", lambda v: v == "1"))

    def _check_stamp_outliers(self, h, t):
        """One cloud and one odometry message stamped 0 among good ones: outliers, not a bag loop."""
        h.odom(0.0, 6.8, send_tf=False)
        h.cloud(0.0)
        t = h.drive(t + 0.06, 0.6, x0=6.8)
        self.assertIsNotNone(h.wait_diag("cloud stamps ignored (outliers)", lambda v: v == "1"))
        self.assertIsNotNone(h.wait_diag("odometry stamps ignored (outliers)", lambda v: v == "1"))
        self.assertNotIn("map resets", h.diag[2], "a lone stamp-0 message reset the map")
        return t

    def _check_jump_and_loop_reset(self, h, t):
        """Odometry that jumps, then time going backwards (a bag loop): each resets the map."""
        h.odom(t + 0.02, 500.0)
        self.assertIsNotNone(h.wait_diag("map resets", lambda v: v == "1"))
        with h.lock:
            n = len(h.costmaps)
        t2 = h.drive(50.0, 1.0)
        self.assertIsNotNone(h.wait_diag("map resets", lambda v: v == "2"))
        time.sleep(0.5)
        with h.lock:
            after = [c.info.header.stamp.to_sec() for c in h.costmaps[n:]]
        self.assertTrue(after and max(after) <= t2, "no costmap after the loop reset")

    def test_far_view_and_fill(self):
        """far_view lengthens the map to speed x horizon (+ 1 m) ahead; fill_radius fills sparse
        cells, and both maps carry a confidence layer in [0, 1] (1 on observed cells)."""
        h = self.h
        h.start(
            model=self.model, far_view=True, far_view_speed=2.0, far_view_horizon=3.0, fill_radius=0.15, fill_from=1.0
        )
        h.drive(300.0, 1.0)
        time.sleep(1.0)
        with h.lock:
            self.assertTrue(h.costmaps and h.maps, "an output topic was not published")
            lm, cm = gridmap_to_arrays(h.maps[-1]), gridmap_to_arrays(h.costmaps[-1])
        # 2 m behind + 2 m/s x 3 s + 1 m ahead = 9 m at 0.05 m, square (any heading fits).
        self.assertEqual((lm.geometry.rows, lm.geometry.cols), (180, 180))
        self.assertEqual((cm.geometry.rows, cm.geometry.cols), (180, 180))
        # The model runs on the 9 x 6 m strip along the heading (+x here): beyond 3 m to the side,
        # unknown with confidence 0.
        py = cm.geometry.position(np.arange(180)[:, None], np.arange(180)[None, :])[1]
        side = np.broadcast_to(np.abs(py) > 3.05, (180, 180))
        self.assertTrue(np.all(cm["unknown"][side] == 1) and np.all(cm["confidence"][side] == 0))
        self.assertIn("confidence", lm.layers)
        conf, unknown = lm["confidence"], lm["unknown"]
        self.assertTrue(np.all((conf >= 0) & (conf <= 1)))
        self.assertTrue(np.all((conf > 0) == (unknown < 0.5)))
        filled = (conf > 0) & (conf < 1)
        self.assertTrue(filled.any(), "no cell was filled from its neighbours")
        self.assertTrue(np.all(np.isfinite(lm["height_mean"][filled])))
        # Nothing filled less than fill_from = 1 m ahead of the robot (heading +x; the map's centre
        # is 2.5 m ahead of it, to a cell).
        px = lm.geometry.position(np.arange(180)[:, None], np.arange(180)[None, :])[0]
        x_robot = lm.geometry.center_x - 2.5
        self.assertFalse(np.any(filled & (px < x_robot + 1.0 - 0.1)))
        self.assertEqual(list(cm.layers)[-1], "confidence")
        self.assertTrue(np.all((cm["confidence"] >= 0) & (cm["confidence"] <= 1)))
        self.assertIsNone(h.proc.poll(), "costmap_node died")

    def test_corrupt_model_is_a_diagnostic_not_a_crash(self):
        h = self.h
        h.start(model=self.corrupt)
        h.drive(200.0, 1.0)
        d = h.wait_diag("clouds/s", lambda v: v is not None)
        self.assertEqual(d[0], DiagnosticStatus.ERROR)
        self.assertIn("corrupt", d[1])
        time.sleep(0.5)
        with h.lock:
            self.assertTrue(h.maps, "the local map is still published")
            self.assertFalse(h.costmaps, "no costmap without a model")
        self.assertIsNone(h.proc.poll(), "costmap_node died")

    def test_wrong_type_checkpoint_is_a_diagnostic_not_a_crash(self):
        h = self.h
        h.start(model=self.wrong_type)
        h.drive(300.0, 1.0)
        d = h.wait_diag("clouds/s", lambda v: v is not None)
        self.assertEqual(d[0], DiagnosticStatus.ERROR)
        self.assertIn("trunk_channels", d[1])
        time.sleep(0.5)
        with h.lock:
            self.assertTrue(h.maps, "the local map is still published")
            self.assertFalse(h.costmaps, "no costmap without a model")
        self.assertIsNone(h.proc.poll(), "costmap_node died")


if __name__ == "__main__":
    rospy.init_node("costmap_node_test")
    rostest.rosrun("hdif", "costmap_node_bad_input", CostmapNodeTest)
