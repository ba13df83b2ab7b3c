#!/usr/bin/env python3
"""rostest node for adapt_node.test: adapt_node forms samples from odometry, IMU and published local
maps, runs a fine-tuning round, and announces the version it accepts (latched) and its counters on
/diagnostics.

It writes a tiny dense model and a tiny prior data set to a temporary folder, starts adapt_node with
a learner set to run a round after a few metres (short split units), then drives: odometry at 50 Hz,
IMU at 200 Hz (vibration strong enough that every label is 1 on the model's statistics, which the
starting model, near 0.5, is far from), and a local map built as costmap_node builds it at 10 Hz.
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
import torch
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import Imu

from hdif.learning.checkpoint import save_checkpoint, sha256_file
from hdif.learning.shards import ShardWriter
from hdif.mapping import LocalMap, LocalMapConfig
from hdif.models import build_model
from hdif.msg import ModelVersion
from hdif.ros.conversions import GridMapFast, gridmap_from_arrays

NODE = "adapt"
TINY = {
    "type": "dense-fourier-vel",
    "patch_pixels": 16,
    "patch_size_m": 0.5,
    "trunk_channels": [4, 8],
    "trunk_strides": [1, 2],
    "trunk_features": 8,
    "embed": 8,
    "mlp_hidden": 8,
    "mlp_layers": 2,
}
MAP = dict(resolution=0.05, length_x=6.0, length_y=6.0, lookahead=2.0)
SPEED = 2.0


def write_inputs(tmp):
    torch.manual_seed(0)
    model = build_model(TINY).eval()
    path = os.path.join(tmp, "start", "model")
    save_checkpoint(path, model, cost_statistics={"method": "minmax", "min": 0.0, "max": 1e-4}, map_resolution=0.05)
    rng = np.random.default_rng(0)
    with ShardWriter(os.path.join(tmp, "prior"), shard_size=64) as w:
        for split, n in (("train", 64), ("val", 32)):
            p = rng.random((n, 8, 16, 16)).astype(np.float32)
            p[:, 3:7] = 0.02 * rng.standard_normal((n, 4, 16, 16))
            w.add(split, p, rng.random(n).astype(np.float32), rng.uniform(0.5, 3.0, n).astype(np.float32))
    return path


class Harness:
    def __init__(self):
        self.lock = threading.Lock()
        self.diag, self.versions = {}, []
        rospy.Subscriber("/diagnostics", DiagnosticArray, self._on_diag)
        rospy.Subscriber("hdif/model_version", ModelVersion, self._on_version)
        self.pub_odom = rospy.Publisher("odom", Odometry, queue_size=100)
        self.pub_imu = rospy.Publisher("imu", Imu, queue_size=400)
        self.pub_map = rospy.Publisher("hdif/local_map", GridMapFast, queue_size=2)
        self.local = LocalMap(LocalMapConfig(**MAP))
        self.rng = np.random.default_rng(1)
        self.proc = None

    def _on_diag(self, m):
        for s in m.status:
            if s.name == "hdif: adapt_node":
                with self.lock:
                    self.diag = {kv.key: kv.value for kv in s.values}

    def _on_version(self, m):
        with self.lock:
            self.versions.append(m)

    def start(self, model, prior, folder):
        rospy.set_param(
            f"/{NODE}",
            dict(
                model=model,
                prior_data=prior,
                folder=folder,
                map=MAP,
                learner=dict(
                    every_new=20,
                    steps=3,
                    batch_size=8,
                    lr=1e-4,
                    steps_per_minute=6000.0,
                    holdout_every=2,
                    segment_m=2.0,
                    guard_m=0.2,
                    guard_s=0.0,
                    min_holdout=5,
                    tolerance=1.0,
                    prior_val_limit=32,
                    buffer_capacity=256,
                    eval_batch_size=64,
                ),
            ),
        )
        exe = roslib.packages.find_node("hdif", "adapt_node")[0]
        self.proc = subprocess.Popen([exe, f"__name:={NODE}"])
        deadline = time.time() + 90
        while time.time() < deadline and self.pub_map.get_num_connections() == 0:
            time.sleep(0.1)
        assert self.pub_map.get_num_connections() > 0, "adapt_node did not subscribe"

    def stop(self):
        if self.proc is not None:
            self.proc.terminate()
            try:
                self.proc.wait(20)
            except subprocess.TimeoutExpired:
                self.proc.kill()
            self.proc = None

    def tick(self, t):
        """20 ms of drive: odometry, 4 IMU samples, and every 100 ms a cloud into the map and the map out."""
        x = SPEED * (t - 100.0)
        o = Odometry()
        o.header.stamp = rospy.Time.from_sec(t)
        o.header.frame_id, o.child_frame_id = "odom", "base_link"
        o.pose.pose.position.x = x
        o.pose.pose.orientation.w = 1.0
        o.twist.twist.linear.x = SPEED
        self.pub_odom.publish(o)
        for k in range(4):
            m = Imu()
            m.header.stamp = rospy.Time.from_sec(t + 0.005 * k)
            m.header.frame_id = "base_link"
            m.linear_acceleration.z = 9.81 + 3.0 * self.rng.standard_normal()
            self.pub_imu.publish(m)
        if round((t - 100.0) / 0.02) % 5 == 0:
            n = 6000
            xyz = np.column_stack([x + self.rng.uniform(-2.0, 4.0, n), self.rng.uniform(-2, 2, n), np.zeros(n)])
            self.local.insert(xyz, self.rng.integers(0, 255, (n, 3), dtype=np.uint8), pose=(x, 0.0, 0.0, 0.0))
            g = self.local.geometry
            self.pub_map.publish(
                gridmap_from_arrays(self.local.layers(), g, "odom", rospy.Time.from_sec(t), center_z=0.0)
            )


class AdaptNodeTest(unittest.TestCase):
    @classmethod
    def setUpClass(cls):
        cls.tmp = tempfile.mkdtemp(prefix="hdif_adapt_test_")
        cls.model = write_inputs(cls.tmp)
        cls.h = Harness()

    @classmethod
    def tearDownClass(cls):
        cls.h.stop()
        shutil.rmtree(cls.tmp, ignore_errors=True)

    def test_samples_a_round_and_an_announced_version(self):
        h = self.h
        folder = os.path.join(self.tmp, "learner")
        h.start(self.model, os.path.join(self.tmp, "prior"), folder)
        t, deadline = 100.0, time.time() + 150
        while time.time() < deadline:
            h.tick(t)
            t = round(t + 0.02, 6)
            time.sleep(0.02)
            with h.lock:
                if h.versions and h.diag.get("accepted", "0") != "0":
                    break
        self.assertIsNone(h.proc.poll(), "adapt_node died")
        with h.lock:
            diag, versions = dict(h.diag), list(h.versions)
        self.assertGreater(int(diag.get("train samples", "0")), 0, diag)
        self.assertGreater(int(diag.get("held-out samples", "0")), 0, diag)
        self.assertGreaterEqual(int(diag.get("rounds", "0")), 1, diag)
        self.assertTrue(versions, f"no version announced (diagnostics: {diag})")
        v = versions[-1]
        self.assertEqual(v.version, 1)
        self.assertEqual(v.path, os.path.join(folder, "v0001", "model"))
        self.assertEqual(v.sha256, sha256_file(v.path + ".safetensors"))
        self.assertTrue(np.isfinite(v.new_mse) and np.isfinite(v.prior_mse))


if __name__ == "__main__":
    rospy.init_node("adapt_node_test")
    rostest.rosrun("hdif", "adapt_node", AdaptNodeTest)
