#!/usr/bin/env python3
"""rostest (mppi_unknown_ahead.test): a straight, clear trail whose learned cost is known only to
6 m ahead of the vehicle (NaN beyond, confidence 1 where known and NaN beyond, the view moving
with the vehicle). With the experiments' weights (learned_weight 10, scale_unknown) an unknown
cell costs 5 per step, so under the paper's objective (map cost per step, unknown = constant) the
cheapest plan keeps the whole horizon inside the known 6 m and the vehicle crawls. Switched to
map_cost per_distance + unknown_model expected (+ min_confidence), it must hold at least 95 % of
the target speed. Each mode's speed is the mean over a window that starts 4 s after the mode is
set (so the speed lag from the previous mode has settled) and lasts 12 s (the time average of the
vehicle's speed). unknown_margin stays at its default 0: a margin makes every metre past the view
dearer, which per distance slows the vehicle (0.05 measured 91 % here). Then bad names for both options: a diagnostic each, and the
vehicle keeps driving (map_cost) or stops (unknown_model: the costmap is rejected) until fixed."""

import math
import os
import sys
import time
import unittest

import dynamic_reconfigure.client
import numpy as np
import rospy
import rostest
from geometry_msgs.msg import PoseStamped

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))
from mppi_harness import CONTROLLER, KinematicVehicle, Recorder, SyntheticCostmap, wait_for  # noqa: E402

KNOWN_AHEAD = 6.0  # m of the view ahead of the vehicle with a learned cost
SETTLE, WINDOW = 4.0, 12.0  # s


def clear_trail(x, y):
    """A clear trail: low learned cost (x10 in the fused map: 0.1 at 1 m/s, 0.2 at 5 m/s), flat."""
    zero = np.zeros_like(x, dtype=np.float32)
    return {"cost_slow": zero + 0.01, "cost_fast": zero + 0.02, "height_max": zero + 0.05, "height_min": zero}


class PartlyUnknownView(SyntheticCostmap):
    """The harness's scrolling costmap with the learned layers unknown beyond KNOWN_AHEAD metres
    ahead of the vehicle, and a `confidence` layer (1 where known, NaN where nothing is)."""

    def layers(self, geom):
        layers = super().layers(geom)
        x0, y0, yaw, _ = self.vehicle.pose()
        rows, cols = np.meshgrid(np.arange(geom.rows), np.arange(geom.cols), indexing="ij")
        x, y = geom.position(rows, cols)
        ahead = (x - x0) * math.cos(yaw) + (y - y0) * math.sin(yaw)
        unseen = ahead > KNOWN_AHEAD
        for name in ("cost", "cost_v1.0", "cost_v5.0"):
            layers[name] = np.where(unseen, np.nan, layers[name]).astype(np.float32)
        layers["confidence"] = np.where(unseen, np.nan, 1.0).astype(np.float32)
        return layers


class UnknownAhead(unittest.TestCase):
    def mean_speed(self, t0, t1):
        """Time average of the vehicle's speed over [t0, t1] (wall clock). Not displacement over
        wall time: the harness caps an integration step at 50 ms, so on a starved machine the
        vehicle covers less ground than its speed says, which is not the controller's doing."""
        pts = np.array([(t, v) for t, _, _, v in self.vehicle.trajectory if t0 <= t <= t1])
        self.assertGreater(len(pts), 10, "no trajectory recorded in the window")
        t, v = pts[:, 0], pts[:, 1]
        return float(np.sum(0.5 * (v[1:] + v[:-1]) * np.diff(t)) / (t[-1] - t[0]))

    def drive(self, label):
        t0 = time.monotonic()
        wait_for(lambda: False, SETTLE + WINDOW)
        speed = self.mean_speed(t0 + SETTLE, t0 + SETTLE + WINDOW)
        x, y, _, v = self.vehicle.pose()
        print(
            f"[mppi_unknown_ahead] {label}: mean speed {speed:.2f} m/s over {WINDOW:.0f} s "
            f"({100 * speed / self.target:.0f} % of {self.target:.1f}); now at x = {x:.1f}, y = {y:.2f}, "
            f"v = {v:.2f}"
        )
        return speed

    def test_new_objective_holds_the_target_speed(self):
        self.rec = Recorder()
        self.vehicle = KinematicVehicle()
        self.addCleanup(self.vehicle.close)
        costmap = PartlyUnknownView(self.vehicle, clear_trail)
        self.addCleanup(costmap.close)
        goal_pub = rospy.Publisher("goal", PoseStamped, queue_size=1, latch=True)
        client = dynamic_reconfigure.client.Client(CONTROLLER, timeout=20)
        config = client.get_configuration(timeout=5)
        self.assertEqual(config["map_cost"], "per_step")  # the paper's defaults
        self.assertEqual(config["unknown_model"], "constant")
        self.target = config["target_speed"]

        goal = PoseStamped()
        goal.header.frame_id = "odom"
        goal.pose.position.x = 1000.0  # far beyond the horizon: no slowing for the goal
        goal.pose.orientation.w = 1.0
        goal_pub.publish(goal)
        self.assertTrue(wait_for(lambda: self.rec.driving_since(0.0, 0.1), 10.0), "the controller never drove")

        paper = self.drive("paper (per_step, constant unknown)")
        applied = client.update_configuration(
            {"map_cost": "per_distance", "unknown_model": "expected", "min_confidence": 0.5}
        )
        self.assertEqual(applied["map_cost"], "per_distance")
        self.assertEqual(applied["unknown_model"], "expected")
        new = self.drive("per_distance + expected unknown")
        _, y, _, _ = self.vehicle.pose()
        self.assertLess(abs(y), 1.0, "left the trail")
        self.assertGreaterEqual(
            new, 0.95 * self.target, f"per_distance + expected drove {new:.2f} m/s, target {self.target:.2f}"
        )
        # Measured 1.26 m/s (36 %): the plan that keeps 5 s inside the known 6 m. Asserted loosely.
        self.assertLess(paper, 0.6 * self.target, f"the paper's objective drove {paper:.2f} m/s")

        # Bad names: a one-line diagnostic each; the change is refused and the previous values
        # keep driving, and a good value is taken again.
        t = time.monotonic()
        client.update_configuration({"map_cost": "per_metre"})
        self.assertTrue(
            wait_for(lambda: self.solver_note_since(t, "map_cost must be per_step or per_distance"), 5.0),
            f"no solver diagnostic; last {self.rec.last_diag()}",
        )
        self.assertTrue(wait_for(lambda: self.rec.driving_since(t + 0.5, 1.0), 5.0), "stopped for a bad map_cost")
        t = time.monotonic()
        client.update_configuration({"map_cost": "per_distance", "unknown_model": "mean"})
        self.assertTrue(
            wait_for(lambda: self.rec.diag_since(t, None, "unknown_model must be constant, expected or ray"), 5.0),
            f"no costmap rejection; last {self.rec.last_diag()}",
        )
        # The reconfigure callback validates the change and hands the previous values back, so
        # the bad name never reaches the costmap pipeline: the controller drives on.
        self.assertTrue(
            wait_for(lambda: self.rec.driving_since(t + 0.5, 1.0), 5.0), "stopped for a refused unknown_model"
        )
        t = time.monotonic()
        client.update_configuration({"unknown_model": "expected"})
        self.assertTrue(wait_for(lambda: self.rec.driving_since(t, 1.0), 10.0), "did not drive on")

    def solver_note_since(self, t0, needle):
        with self.rec.lock:
            # A refused dynamic_reconfigure change is reported in the summary ("driving;
            # dynamic_reconfigure change refused (...)"), a solver rebuilt with a note in "solver".
            return any(d[0] >= t0 and (needle in d[2] or needle in d[3].get("solver", "")) for d in self.rec.diags)


if __name__ == "__main__":
    rospy.init_node("mppi_unknown_ahead_test")
    rostest.rosrun("hdif", "mppi_unknown_ahead_check", UnknownAhead)
