#!/usr/bin/env python3
"""rostest node: rospy and roscpp read the same GridMap cell for cell (see gridmap_crosslang.test)."""

import threading
import unittest

import numpy as np
import rospy
import rostest

from hdif.grid import GridGeometry
from hdif.ros.conversions import GridMapFast, gridmap_from_arrays, gridmap_to_arrays


class CrossLanguageGridMap(unittest.TestCase):
    def test_nodelet_agrees_cell_for_cell(self):
        rng = np.random.default_rng(3)
        geom = GridGeometry(0.25, 7, 5, 3.5, -1.25)  # odd, non-square, off-origin
        logical = {
            "elevation": rng.normal(size=(7, 5)).astype(np.float32),
            "cost": rng.uniform(size=(7, 5)).astype(np.float32),
        }
        logical["cost"][2, 3] = np.nan
        outer, inner = 4, 2
        storage = {k: np.roll(v, shift=(outer, inner), axis=(0, 1)) for k, v in logical.items()}
        msg = gridmap_from_arrays(storage, geom, "odom", rospy.Time(42, 7), basic_layers=["cost"])
        msg.outer_start_index, msg.inner_start_index = outer, inner

        got = {}
        done = threading.Event()

        def callback(m):
            got["msg"] = m
            done.set()

        rospy.Subscriber("grid_map_out", GridMapFast, callback)
        pub = rospy.Publisher("grid_map_in", GridMapFast, queue_size=1, latch=True)
        deadline = rospy.Time.now() + rospy.Duration(30)
        while not done.is_set() and rospy.Time.now() < deadline and not rospy.is_shutdown():
            pub.publish(msg)
            done.wait(0.5)
        self.assertTrue(done.is_set(), "no GridMap back from the nodelet")
        out = got["msg"]
        self.assertEqual((out.outer_start_index, out.inner_start_index), (0, 0))
        back = gridmap_to_arrays(out)
        self.assertEqual(back.geometry, geom)
        self.assertEqual(back.frame_id, "odom")
        self.assertEqual(back.stamp, rospy.Time(42, 7))
        self.assertEqual(list(back.layers), ["elevation", "cost", "cell_x", "cell_y"])
        self.assertEqual(back.basic_layers, ("cost",))
        for name, arr in logical.items():
            np.testing.assert_array_equal(back[name], arr, err_msg=name)
        rows, cols = np.meshgrid(np.arange(7), np.arange(5), indexing="ij")
        x, y = geom.position(rows, cols)
        np.testing.assert_allclose(back["cell_x"], x, atol=1e-5)
        np.testing.assert_allclose(back["cell_y"], y, atol=1e-5)


if __name__ == "__main__":
    rospy.init_node("gridmap_crosslang_test")
    rostest.rosrun("hdif", "gridmap_crosslang", CrossLanguageGridMap)
