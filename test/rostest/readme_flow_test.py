#!/usr/bin/env python3
"""rostest node for readme_flow.test: the README's flow for a new user, end to end, at test time.

``hdif record-sim`` -> ``hdif dataset --profile sim_atv`` -> ``hdif train`` -> ``roslaunch hdif
hdif.launch model:=<that model> points:=/points odom:=/odom`` with ``rosbag play --clock``, and
learned costmaps must arrive, mapped at the checkpoint's resolution though the launch was given
none. Shortened to fit well under a minute of CPU on two cores (about 47 s in all, measured): a
30 s simulated drive on the proving ground instead of the README's 120 s, one epoch instead of 50,
and a dense model of the shipped architecture with 4 and 8 trunk channels instead of 16..96 (a
patch model's ResNet18 would make the CPU inference of a 12 m map take seconds per costmap).
Nothing is committed; the work directory is removed at the end.
"""

import os
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time
import unittest

import numpy as np
import rospy
import rostest
import yaml

from hdif.ros.conversions import GridMapFast, gridmap_to_arrays

# A narrow dense model: one epoch on a few hundred patches in seconds, inference well under the
# costmap rate on a shared CPU. The shipped model has the same architecture, wider.
TINY_MODEL = {
    "type": "dense-fourier-vel",
    "trunk_channels": [4, 8],
    "trunk_strides": [1, 2],
    "trunk_features": 8,
    "embed": 16,
    "mlp_hidden": 16,
    "downsample": 1,
}


def hdif(*args, timeout=120):
    """One offline tool, as `hdif ...` runs it; its output goes to the test log."""
    cmd = [sys.executable, "-m", "hdif.cli", *map(str, args)]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, check=False)
    if r.returncode != 0:
        raise AssertionError(f"{' '.join(cmd[2:5])} failed ({r.returncode}):\n{r.stdout[-1500:]}\n{r.stderr[-1500:]}")
    return r


class ReadmeFlow(unittest.TestCase):
    def setUp(self):
        self.tmp = tempfile.mkdtemp(prefix="hdif_readme_flow_")
        self.children = []
        self.logs = []

    def tearDown(self):
        for c in reversed(self.children):
            if c.poll() is None:
                os.killpg(c.pid, signal.SIGINT)  # roslaunch ends its nodes on SIGINT
        for c in self.children:
            try:
                c.wait(15)
            except subprocess.TimeoutExpired:
                os.killpg(c.pid, signal.SIGKILL)
        shutil.rmtree(self.tmp, ignore_errors=True)

    def start(self, cmd):
        path = os.path.join(self.tmp, f"{os.path.basename(cmd[0])}{len(self.children)}.log")
        self.logs.append(path)
        log = open(path, "w")
        self.children.append(subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT, start_new_session=True))

    def test_record_dataset_train_launch(self):
        tmp = self.tmp
        bag, data, run = f"{tmp}/drive.bag", f"{tmp}/set", f"{tmp}/runs/dense"
        seconds = float(rospy.get_param("~seconds", 30.0))
        hdif(
            "record-sim", "--out", bag, "--course", rospy.get_param("~course", "proving_ground"), "--duration", seconds
        )
        hdif("dataset", bag, "--profile", "sim_atv", "--out", data, "--quiet")
        config = f"{tmp}/train.yaml"
        with open(config, "w") as f:
            yaml.safe_dump({"model": TINY_MODEL, "batch_size": 32}, f)
        hdif(
            "train", "--data", data, "--model", "dense-fourier-vel", "--config", config, "--epochs", 1,
            "--out", run, "--device", "cpu", "--threads", 1, "--no-progress", timeout=150,
        )  # fmt: skip
        model = f"{run}/model"
        self.assertTrue(os.path.exists(model + ".json") and os.path.exists(model + ".safetensors"))

        got = []
        lock = threading.Lock()

        def keep(m):
            with lock:
                got.append(m)

        rospy.Subscriber("hdif/costmap", GridMapFast, keep)
        # Exactly the README's line, plus headless output; no resolution:= (the launch default
        # must leave the map to the checkpoint's 0.05 m).
        self.start(["roslaunch", "hdif", "hdif.launch", f"model:={model}", "points:=/points", "odom:=/odom"])
        self.start(["rosbag", "play", "--clock", "-q", "-l", "--delay=5", bag])
        deadline = time.time() + float(rospy.get_param("~wait", 90.0))
        while time.time() < deadline and not rospy.is_shutdown():
            with lock:  # the first costmaps of a drive may not reach observed ground yet
                if len(got) >= 3 and any((gridmap_to_arrays(m)["unknown"] < 0.5).any() for m in got):
                    break
            for c in self.children:
                self.assertIsNone(c.poll(), f"{c.args[:2]} ended early ({c.returncode})")
            time.sleep(0.5)
        with lock:
            msgs = list(got)
        self.assertGreaterEqual(len(msgs), 3, "no learned costmap on hdif/costmap")
        for m in msgs:
            self.assertAlmostEqual(m.info.resolution, 0.05, places=6)  # the checkpoint's, not 0.02
            cm = gridmap_to_arrays(m)
            self.assertIn("cost", cm.layers)
            cost = cm["cost"][cm["unknown"] < 0.5]
            self.assertTrue(np.all(np.isfinite(cost) & (cost >= 0) & (cost <= 1)))
        self.assertTrue(any((gridmap_to_arrays(m)["unknown"] < 0.5).any() for m in msgs), "no observed cell")
        # costmap_node says which resolution it used and why.
        with open(self.logs[0]) as f:
            log = f.read()
        self.assertIn("map resolution: the model's training map resolution 0.05 m", log)


if __name__ == "__main__":
    rospy.init_node("readme_flow_test")
    rostest.rosrun("hdif", "readme_flow", ReadmeFlow)
