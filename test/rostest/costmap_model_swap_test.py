#!/usr/bin/env python3
"""rostest node for costmap_model_swap.test: costmap_node swaps in announced models between two
costmaps, rolls back one that moves the mean cost too far, refuses a corrupt one, and never skips
a costmap.

The models are constant (head weights zero, bias the logit of a cost), so every known cell of a
costmap says which model computed it. The test drives costmap_node in lock-step
(``~sync_every_n_clouds`` 1): one cloud, then wait for its costmap, so each cloud must give exactly
one costmap, in order, whatever the machine's load.
"""

import math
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
import torch
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TransformStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from hdif.learning.checkpoint import read_checkpoint, save_checkpoint
from hdif.models import build_model
from hdif.msg import ModelVersion
from hdif.ros.conversions import GridMapFast, gridmap_to_arrays, xyzrgb_to_pointcloud2

NODE = "costmap"
COSTS = {0: 0.30, 1: 0.38, 2: 0.80}  # version -> its constant cost; 2 moves the mean by 0.42 > 0.15


def constant_model(path, cost):
    torch.manual_seed(0)
    model = build_model({"type": "dense-fourier-vel"}).eval()
    with torch.no_grad():
        model.head.weight.zero_()
        model.head.bias.fill_(math.log(cost / (1.0 - cost)))
    save_checkpoint(path, model, map_resolution=0.05)
    return read_checkpoint(path)[1]["tensors_sha256"]


class Harness:
    def __init__(self):
        self.lock = threading.Lock()
        self.costmaps = []  # (stamp, GridMap)
        self.diag = {}
        rospy.Subscriber("hdif/costmap", GridMapFast, self._on_costmap, queue_size=100)
        rospy.Subscriber("/diagnostics", DiagnosticArray, self._on_diag)
        self.pub_cloud = rospy.Publisher("points", PointCloud2, queue_size=5)
        self.pub_odom = rospy.Publisher("odom", Odometry, queue_size=50)
        self.pub_version = rospy.Publisher("hdif/model_version", ModelVersion, queue_size=1, latch=True)
        self.tf = tf2_ros.TransformBroadcaster()
        self.static = tf2_ros.StaticTransformBroadcaster()
        st = TransformStamped()
        st.header.frame_id, st.child_frame_id = "base_link", "lidar"
        st.transform.translation.z = 1.5
        st.transform.rotation.w = 1.0
        self.static.sendTransform(st)
        self.proc = None
        self.t = 100.0

    def _on_costmap(self, m):
        with self.lock:
            self.costmaps.append((m.info.header.stamp.to_sec(), m))

    def _on_diag(self, m):
        for s in m.status:
            if s.name == "hdif: costmap_node":
                with self.lock:
                    self.diag = {kv.key: kv.value for kv in s.values}

    def start(self, model):
        rospy.set_param(
            f"/{NODE}",
            dict(
                model=model,
                method="dense",
                speeds=[2.0],
                sync_every_n_clouds=1,
                odom_wait=2.0,
                tf_timeout=2.0,
                map=dict(resolution=0.05, length_x=6.0, length_y=6.0, lookahead=2.0),
                adapt_topic="hdif/model_version",
                adapt_probation=3,
                adapt_max_mean_shift=0.15,
            ),
        )
        exe = roslib.packages.find_node("hdif", "costmap_node")[0]
        self.proc = subprocess.Popen([exe, f"__name:={NODE}"])
        deadline = time.time() + 60
        while time.time() < deadline and self.pub_cloud.get_num_connections() == 0:
            time.sleep(0.1)
        assert self.pub_cloud.get_num_connections() > 0, "costmap_node did not subscribe"
        while time.time() < deadline and self.pub_version.get_num_connections() == 0:
            time.sleep(0.1)

    def stop(self):
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(10)
            except subprocess.TimeoutExpired:
                self.proc.kill()
            self.proc = None

    def _odom(self, t, x):
        o = Odometry()
        o.header.stamp = rospy.Time.from_sec(t)
        o.header.frame_id, o.child_frame_id = "odom", "base_link"
        o.pose.pose.position.x = x
        o.pose.pose.orientation.w = 1.0
        o.twist.twist.linear.x = 2.0
        self.pub_odom.publish(o)
        tr = TransformStamped()
        tr.header = o.header
        tr.child_frame_id = "base_link"
        tr.transform.translation.x = x
        tr.transform.rotation.w = 1.0
        self.tf.sendTransform(tr)

    def step(self):
        """One lock-step: odometry around the stamp, a cloud, then wait for its costmap."""
        t = self.t
        for dt in (-0.04, -0.02, 0.0, 0.02):
            self._odom(t + dt, 2.0 * (t + dt - 100.0))
        rng = np.random.default_rng(int(t * 100))
        n = 12000
        xyz = np.column_stack([rng.uniform(0, 5, n), rng.uniform(-3, 3, n), rng.normal(-1.5, 0.02, n)])
        rgb = rng.integers(0, 255, (n, 3), dtype=np.uint8)
        self.pub_cloud.publish(xyzrgb_to_pointcloud2(xyz.astype(np.float32), rgb, "lidar", rospy.Time.from_sec(t)))
        deadline = time.time() + 30
        while time.time() < deadline:
            with self.lock:
                if self.costmaps and self.costmaps[-1][0] >= t - 1e-6:
                    break
            time.sleep(0.005)
        self.t = round(t + 0.1, 6)
        return t

    def announce(self, version, path, sha):
        m = ModelVersion()
        m.header.stamp = rospy.Time.now()
        m.version, m.path, m.sha256 = version, path, sha
        self.pub_version.publish(m)

    def steps_until(self, key, value, limit=150):
        """Lock-steps until diagnostics say ``key`` is ``value`` (a diagnostics message per second)."""
        sent = []
        for _ in range(limit):
            sent.append(self.step())
            with self.lock:
                if self.diag.get(key) == value:
                    return sent
        raise AssertionError(f"diagnostics never said {key} = {value} (last: {self.diag})")


class CostmapModelSwapTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="hdif_swap_test_")
        cls.paths, cls.shas = {}, {}
        for v, cost in COSTS.items():
            cls.paths[v] = os.path.join(cls.tmp, f"v{v:04d}", "model")
            cls.shas[v] = constant_model(cls.paths[v], cost)
        cls.corrupt = os.path.join(cls.tmp, "v0003", "model")
        constant_model(cls.corrupt, 0.35)
        with open(cls.corrupt + ".safetensors", "r+b") as f:
            f.truncate(1000)
        cls.h = Harness()

    @classmethod
    def tearDownClass(cls):
        cls.h.stop()
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_swap_rollback_and_refusal_without_a_gap(self):
        h = self.h
        h.start(self.paths[0])
        sent = [h.step() for _ in range(8)]
        h.announce(1, self.paths[1], self.shas[1])
        sent += h.steps_until("adapt: version", "1")
        sent += [h.step() for _ in range(5)]  # past the probation
        h.announce(2, self.paths[2], self.shas[2])
        sent += h.steps_until("adapt: rollbacks", "1")
        h.announce(3, self.corrupt, "0" * 64)
        sent += h.steps_until("adapt: refused", "2")
        sent += [h.step() for _ in range(3)]
        self.assertIsNone(h.proc.poll(), "costmap_node died")
        with h.lock:
            got = list(h.costmaps)
            diag = dict(h.diag)
        # No gap: one costmap per cloud, in order.
        self.assertEqual([round(s, 6) for s, _ in got], [round(s, 6) for s in sent])
        # Each costmap is wholly one model's; the sequence is old model, then version 1, never 2.
        # (The first few clouds leave every window more than half unknown: no known cell to tell.)
        versions = [v for v in (self._version_of(m) for _, m in got) if v is not None]
        self.assertGreater(len(versions), len(got) // 2)
        first_new = versions.index(1)
        self.assertGreater(first_new, 0)
        self.assertEqual(versions, [0] * first_new + [1] * (len(versions) - first_new))
        self.assertEqual(diag["adapt: version"], "1")
        self.assertIn("version 3", diag["adapt: last event"])
        self.assertIn("did not load", diag["adapt: last event"])

    def _version_of(self, msg):
        data = gridmap_to_arrays(msg)
        known = data["unknown"] < 0.5
        if not known.any():
            return None
        cost = data["cost"][known]
        matches = [v for v, c in COSTS.items() if np.allclose(cost, c, atol=1e-4)]
        self.assertEqual(len(matches), 1, f"a costmap no single model computed: {np.unique(cost)[:6]}")
        return matches[0]


if __name__ == "__main__":
    rospy.init_node("costmap_model_swap_test")
    rostest.rosrun("hdif", "costmap_model_swap", CostmapModelSwapTest)
