#!/usr/bin/env python3
"""rostest node for shipped_model.test and shipped_model_override.test: costmap_node's diagnostics
name the shipped model, loaded (or refused: ~refused), and the map resolution it used and whence
(~resolution)."""

import time
import unittest

import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray


class ShippedModel(unittest.TestCase):
    def test_costmap_node_runs_on_the_shipped_model(self):
        seen = {}

        def on_diag(msg):
            for st in msg.status:
                if st.name == "hdif: costmap_node":
                    seen.update({kv.key: kv.value for kv in st.values})

        rospy.Subscriber("/diagnostics", DiagnosticArray, on_diag)
        deadline = time.time() + 90  # wall time: the node loads torch and the model first
        while time.time() < deadline and "model" not in seen:
            time.sleep(0.2)
        self.assertIn("model", seen, "costmap_node published no diagnostics (did it end?)")
        self.assertIn("dense_sim_atv", seen["model"])
        if rospy.get_param("~refused", False):  # an explicit resolution wins over the checkpoint's
            self.assertIn("not loaded", seen["model"])
            self.assertIn("differs from the model's training map resolution 0.05 m", seen["model"])
        else:
            self.assertNotIn("not loaded", seen["model"])
        self.assertEqual(seen["map resolution [m]"], rospy.get_param("~resolution", "0.05 (checkpoint)"))


if __name__ == "__main__":
    rospy.init_node("shipped_model_check")
    rostest.rosrun("hdif", "shipped_model", ShippedModel)
