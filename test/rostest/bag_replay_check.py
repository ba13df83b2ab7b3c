#!/usr/bin/env python3
"""rostest node for costmap_bag_replay.test: every output of costmap_node is published while a
simulator bag replays, in sim time, with the layers and frames the contract names."""

import threading
import time
import unittest

import numpy as np
import rospy
import rostest
from nav_msgs.msg import OccupancyGrid

from hdif.ros.conversions import GridMapFast, gridmap_to_arrays


class BagReplayCheck(unittest.TestCase):
    def test_every_output_topic(self):
        got = {}
        lock = threading.Lock()

        def keep(name):
            def cb(m):
                with lock:
                    got.setdefault(name, []).append(m)

            return cb

        rospy.Subscriber("hdif/costmap", GridMapFast, keep("costmap"))
        rospy.Subscriber("hdif/local_map", GridMapFast, keep("local_map"))
        rospy.Subscriber("hdif/costmap_grid", OccupancyGrid, keep("grid"))
        deadline = time.time() + 60
        while time.time() < deadline:
            with lock:
                if all(len(got.get(k, [])) >= 3 for k in ("costmap", "local_map", "grid")):
                    break
            time.sleep(0.2)
        with lock:
            for k in ("costmap", "local_map", "grid"):
                self.assertGreaterEqual(len(got.get(k, [])), 3, f"hdif/{k} not published")
            # The local map of a cycle is published before its costmap: pair them by stamp.
            cm = gridmap_to_arrays(got["costmap"][-1])
            same = [m for m in got["local_map"] if m.info.header.stamp == cm.stamp]
            lm = gridmap_to_arrays(same[-1] if same else got["local_map"][-1])
            grid = got["grid"][-1]
        self.assertEqual(
            list(cm.layers), ["cost", "cost_v3.0", "cost_v5.0", "cost_v7.0", "cost_v10.0", "unknown", "confidence"]
        )
        self.assertEqual(cm.frame_id, "odom")
        self.assertTrue(same, "no local map with the costmap's stamp")
        self.assertEqual(cm.geometry, lm.geometry)
        self.assertEqual((grid.info.width, grid.info.height), (cm.geometry.rows, cm.geometry.cols))
        # The robot drove on observed ground: part of the map is known and has a colour.
        self.assertGreater(np.mean(lm["unknown"] < 0.5), 0.05)
        known = lm["unknown"] < 0.5
        self.assertTrue(np.isfinite(lm["r"][known]).all())
        # Stamps are sim time (bag time), not wall time.
        self.assertLess(cm.stamp.to_sec(), 1e6)


if __name__ == "__main__":
    rospy.init_node("bag_replay_check")
    rostest.rosrun("hdif", "costmap_bag_replay_check", BagReplayCheck)
