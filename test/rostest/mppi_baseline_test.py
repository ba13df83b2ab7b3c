#!/usr/bin/env python3
"""rostest (mppi_baseline.test): the learned cost steers the vehicle around a rough patch (high
learned cost, no geometric obstacle); switched to the paper's baseline through dynamic_reconfigure
(use_learned_cost false: lethal height only), it drives straight through the next one."""

import os
import sys
import time
import unittest

import dynamic_reconfigure.client
import numpy as np
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))
from mppi_harness import CONTROLLER, KinematicVehicle, Recorder, SyntheticCostmap, wait_for  # noqa: E402

PATCHES = [(6.0, 9.0), (24.0, 27.0)]  # x ranges of the two rough patches, |y| < PATCH_HALF_WIDTH
PATCH_HALF_WIDTH = 1.0
GOALS = [17.0, 35.0]


def rough_patches(x, y):
    rough = np.zeros(x.shape, bool)
    for x0, x1 in PATCHES:
        rough |= (x >= x0) & (x <= x1) & (np.abs(y) < PATCH_HALF_WIDTH)
    zero = np.zeros_like(x, dtype=np.float32)
    return {
        "cost_slow": np.where(rough, 0.95, 0.1).astype(np.float32),
        "cost_fast": np.where(rough, 1.0, 0.2).astype(np.float32),
        "height_max": zero + 0.05,
        "height_min": zero,
    }


class LearnedVersusBaseline(unittest.TestCase):
    def drive_to(self, x_goal, since):
        goal = PoseStamped()
        goal.header.frame_id = "odom"
        goal.pose.position.x = x_goal
        goal.pose.orientation.w = 1.0
        self.goal_pub.publish(goal)
        reached = wait_for(lambda: self.rec.diag_since(since, DiagnosticStatus.OK, "goal reached"), 30.0)
        self.assertTrue(
            reached,
            f"goal x = {x_goal} not reached; vehicle at {self.vehicle.pose()}, last diagnostic {self.rec.last_diag()}",
        )
        return reached[0]

    def in_patch(self, patch, t0, t1):
        x0, x1 = patch
        pts = np.array([(x, y) for t, x, y, _ in self.vehicle.trajectory if t0 <= t <= t1])
        inside = (pts[:, 0] >= x0) & (pts[:, 0] <= x1) & (np.abs(pts[:, 1]) < PATCH_HALF_WIDTH)
        beside = (pts[:, 0] >= x0) & (pts[:, 0] <= x1)
        self.assertTrue(beside.any(), f"never passed the patch at x = {patch}")
        return inside.sum(), np.abs(pts[beside, 1]).min()

    def test_learned_avoids_baseline_drives_through(self):
        self.rec = Recorder()
        self.vehicle = KinematicVehicle()
        self.addCleanup(self.vehicle.close)
        costmap = SyntheticCostmap(self.vehicle, rough_patches)
        self.addCleanup(costmap.close)
        self.goal_pub = rospy.Publisher("goal", PoseStamped, queue_size=1, latch=True)
        client = dynamic_reconfigure.client.Client(CONTROLLER, timeout=20)
        self.assertTrue(client.get_configuration(timeout=5)["use_learned_cost"])

        t0 = time.monotonic()
        t1 = self.drive_to(GOALS[0], t0)
        inside, closest = self.in_patch(PATCHES[0], t0, t1)
        print(f"[mppi_baseline] learned: {inside} samples in the rough patch, closest |y| {closest:.2f} m")
        self.assertEqual(inside, 0, "the learned cost did not steer around the rough patch")

        applied = client.update_configuration({"use_learned_cost": False})  # the server's answer
        self.assertFalse(applied["use_learned_cost"])
        time.sleep(0.3)  # a costmap fused in baseline mode
        t2 = time.monotonic()
        t3 = self.drive_to(GOALS[1], t2)
        inside, closest = self.in_patch(PATCHES[1], t2, t3)
        print(f"[mppi_baseline] baseline: {inside} samples in the rough patch, closest |y| {closest:.2f} m")
        self.assertGreater(inside, 0, "the baseline avoided a patch it cannot see")


if __name__ == "__main__":
    rospy.init_node("mppi_baseline_test")
    rostest.rosrun("hdif", "mppi_baseline_check", LearnedVersusBaseline)
