#!/usr/bin/env python3
"""rostest (mppi_bad_input.test): bad input never crashes the controller; each one gives a stop
command and a diagnostic that names it, and good input afterwards drives again. Covers a GridMap
with wrong sizes, one without learned layers, all-NaN cost layers, NaN odometry and a goal in a
frame tf does not know; a circular-buffer GridMap (non-zero start index) read correctly; an
external OccupancyGrid fused, and a malformed one ignored with a note; an `uncertainty` layer with
NaN cells read, and counted, only while uncertainty_unknown_above is on."""

import os
import sys
import time
import unittest

import numpy as np
import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))
from mppi_harness import (  # noqa: E402
    UNCERTAIN_HIGH,
    UNCERTAIN_NAN,
    KinematicVehicle,
    Recorder,
    SyntheticCostmap,
    start_index_pattern,
    wait_for,
)

from hdif.ros.conversions import gridmap_to_arrays  # noqa: E402

MAX_STOP_DELAY = 0.5


class BadInput(unittest.TestCase):
    def setUp(self):
        self.rec = Recorder()
        self.vehicle = KinematicVehicle()
        self.addCleanup(self.vehicle.close)
        self.costmap = SyntheticCostmap(self.vehicle)
        self.addCleanup(self.costmap.close)
        self.goal_pub = rospy.Publisher("goal", PoseStamped, queue_size=1, latch=True)
        self.send_goal("odom")

    def send_goal(self, frame):
        goal = PoseStamped()
        goal.header.frame_id = frame
        goal.pose.position.x = 300.0
        goal.pose.orientation.w = 1.0
        self.goal_pub.publish(goal)

    def assert_drives(self, since, what):
        self.assertTrue(
            wait_for(lambda: self.rec.driving_since(since, 0.5), 10.0),
            f"not driving {what}; last diagnostic {self.rec.last_diag()}",
        )

    def assert_stops_and_says(self, since, needle, what):
        stop = wait_for(lambda: self.rec.first_stop_since(since), 3.0)
        self.assertTrue(stop, f"no stop command for {what}; last diagnostic {self.rec.last_diag()}")
        self.assertLessEqual(stop[0] - since, MAX_STOP_DELAY, what)
        diag = wait_for(lambda: self.rec.diag_since(since, DiagnosticStatus.ERROR, needle), 2.0)
        self.assertTrue(diag, f"no ERROR diagnostic containing '{needle}' for {what}; last {self.rec.last_diag()}")
        print(f"[mppi_bad_input] {what}: stop after {stop[0] - since:.3f} s, diagnostic '{diag[2]}'")

    def bad_costmap(self, mode, needle):
        t0 = time.monotonic()
        self.costmap.set_mode(mode)
        # Measure from the first bad message out, not from the switch.
        self.assertTrue(wait_for(lambda: self.costmap.last_published[1] == mode, 2.0))
        t_bad = self.costmap.last_published[0] - 0.11  # at most one period before the newest
        t_bad = max(t_bad, t0)
        self.assert_stops_and_says(t_bad, needle, f"costmap '{mode}'")
        time.sleep(0.3)
        self.assertTrue(
            all(c[1] == 0.0 for c in self.rec.cmds_since(t_bad + MAX_STOP_DELAY)), f"moved on a '{mode}' costmap"
        )
        t_ok = time.monotonic()
        self.costmap.set_mode("ok")
        self.assert_drives(t_ok, f"after the '{mode}' costmap")

    def test_bad_inputs(self):
        # One test method (the steps share one live controller, in order); each step is a helper.
        self.assert_drives(0, "at the start")

        self.bad_costmap("wrong_size", "values")  # a layer shorter than its dims
        self.bad_costmap("missing", "no learned cost layer")
        self.bad_costmap("nan", "no finite cell")
        self._check_nan_odometry()
        self._check_goal_without_tf()
        self._check_start_index_costmap()
        ext_pub, ext = self._check_external_grid_is_fused()
        self._check_malformed_external_grid_is_noted(ext_pub, ext)

    def _check_nan_odometry(self):
        t0 = time.monotonic()
        self.vehicle.nan_odom = True
        self.assert_stops_and_says(t0, "odometry position is not finite", "NaN odometry")
        t_ok = time.monotonic()
        self.vehicle.nan_odom = False
        self.assert_drives(t_ok, "after NaN odometry")

    def _check_goal_without_tf(self):
        """A goal in a frame without tf."""
        t0 = time.monotonic()
        self.send_goal("nowhere")
        self.assert_stops_and_says(t0, "no transform from 'nowhere'", "goal in an unknown frame")
        t_ok = time.monotonic()
        self.send_goal("odom")
        self.assert_drives(t_ok, "after a good goal")

    def _check_start_index_costmap(self):
        """A circular-buffer costmap: accepted, and read in logical order (its learned layer is a
        pattern of row and column, so a misread buffer would show as a shifted pattern)."""
        rec = self.rec
        t0 = time.monotonic()
        switched = rospy.Time.now() + rospy.Duration(0.15)  # later stamps are start-index maps
        self.costmap.set_mode("start_index")

        def fused_from_start_index_map():
            with rec.lock:
                m = rec.fused
            return m if m is not None and m.info.header.stamp > switched else None

        msg = wait_for(fused_from_start_index_map, 3.0)
        self.assertTrue(msg, "no fused costmap of a start-index costmap")
        fused = gridmap_to_arrays(msg)
        np.testing.assert_allclose(fused["learned"], start_index_pattern(fused.geometry), rtol=0, atol=1e-7)
        self.assert_drives(t0, "on a start-index costmap")
        self.assertIsNone(rec.diag_since(t0, DiagnosticStatus.ERROR), "a start-index costmap was refused")

    def _check_external_grid_is_fused(self):
        """An external occupancy grid (another stack's layer) is fused. Returns its publisher and message."""
        rec = self.rec
        ext_pub = rospy.Publisher("external_costmap", OccupancyGrid, queue_size=1)
        x, y, _, _ = self.vehicle.pose()
        ext = OccupancyGrid()
        ext.header.frame_id = "odom"
        ext.info.resolution = 0.5
        ext.info.width, ext.info.height = 8, 8  # 4 x 4 m, 8 m ahead, 50 % occupied
        ext.info.origin.position.x, ext.info.origin.position.y = x + 8.0, y - 2.0
        ext.info.origin.orientation.w = 1.0
        ext.data = [50] * 64
        centre = (x + 10.0, y)

        def fused_with_external():
            ext.header.stamp = rospy.Time.now()
            ext_pub.publish(ext)
            with rec.lock:
                m = rec.fused
            if m is None or "external" not in m.layers:
                return None
            f = gridmap_to_arrays(m)
            row, col, inside = f.geometry.index(*centre)
            return f if inside and f["external"][row, col] == 0.5 else None

        fused = wait_for(fused_with_external, 5.0, step=0.1)
        self.assertTrue(fused is not None, "no fused costmap with the external layer")
        row, col, _ = fused.geometry.index(*centre)
        self.assertAlmostEqual(float(fused["fused"][row, col]), float(fused["learned"][row, col]) + 0.5, places=5)
        row, col, inside = fused.geometry.index(x + 5.0, y)  # outside the external grid
        if inside:
            self.assertTrue(np.isnan(fused["external"][row, col]))
        return ext_pub, ext

    def _check_malformed_external_grid_is_noted(self, ext_pub, ext):
        """A malformed external grid is ignored with a note in the diagnostics, and does not stop the vehicle."""
        rec = self.rec
        t0 = time.monotonic()
        ext.data = [50] * 63  # one cell short

        def noted():
            ext.header.stamp = rospy.Time.now()
            ext_pub.publish(ext)
            d = rec.last_diag()
            return d if d and d[0] >= t0 and "data has 63 cells" in d[3].get("external costmap", "") else None

        d = wait_for(noted, 5.0, step=0.1)
        self.assertTrue(d, f"malformed external costmap not noted; last {rec.last_diag()}")
        self.assertEqual(d[1], DiagnosticStatus.OK)
        self.assertTrue(rec.driving_since(t0, 0.5), "a malformed external costmap stopped the vehicle")

    def test_infinite_costs_far_goals_and_refused_reconfigure(self):
        rec = self.rec
        self.assert_drives(0, "at the start")

        # A wall of +inf learned cost ahead is lethal (it used to be read as the unknown cost and
        # driven through): the vehicle stops in front of it and says the cells were infinite.
        x, _, _, _ = self.vehicle.pose()
        self.costmap.wall = (x + 6.0, x + 7.0)
        t0 = time.monotonic()
        self.costmap.set_mode("inf_wall")
        furthest = x
        deadline = time.monotonic() + 6.0
        while time.monotonic() < deadline:
            furthest = max(furthest, self.vehicle.pose()[0])
            time.sleep(0.05)
        self.assertLess(furthest, self.costmap.wall[0], "drove into the +inf cells")
        recent = [c[1] for c in rec.cmds_since(time.monotonic() - 0.5)]
        self.assertTrue(recent and max(recent) < 0.5, f"still commanding {max(recent or [0]):.2f} m/s at the wall")
        d = rec.last_diag()
        self.assertGreater(int(d[3].get("learned cells infinite (lethal)", "0")), 0, d)
        print(
            f"[mppi_bad_input] +inf wall {self.costmap.wall[0] - x:.1f} m ahead: closest {self.costmap.wall[0] - furthest:.2f} m, "
            f"command {max(recent):.2f} m/s after 6 s, diagnostic '{d[2]}'"
        )
        t_ok = time.monotonic()
        self.costmap.set_mode("ok")
        self.assert_drives(t_ok, "after the +inf wall")

        # A goal 1e300 m away is refused as such, not reported as "every rollout blocked".
        t0 = time.monotonic()
        goal = PoseStamped()
        goal.header.frame_id = "odom"
        goal.pose.position.x = 1e300
        goal.pose.orientation.w = 1.0
        self.goal_pub.publish(goal)
        self.assert_stops_and_says(t0, "not a reachable goal", "a goal at 1e300 m")
        t_ok = time.monotonic()
        self.send_goal("odom")
        self.assert_drives(t_ok, "after a good goal")

        # A dynamic_reconfigure change the solver refuses: handed back (the server shows the
        # values in force), a WARN that says so, and driving on with the previous values.
        from dynamic_reconfigure.client import Client

        client = Client("mppi_controller", timeout=10)
        before = client.get_configuration(timeout=5)
        t0 = time.monotonic()
        after = client.update_configuration({"smoothing_order": 10})  # must be < 2 * half window + 1
        self.assertEqual(after["smoothing_order"], before["smoothing_order"])
        self.assertEqual(client.get_configuration(timeout=5)["smoothing_order"], before["smoothing_order"])
        d = wait_for(lambda: rec.diag_since(t0, DiagnosticStatus.WARN, "refused"), 3.0)
        self.assertTrue(d, f"refused change not reported; last {rec.last_diag()}")
        self.assertIn("driving", d[2])
        self.assertTrue(rec.driving_since(t0, 0.5), "a refused change stopped the vehicle")
        client.update_configuration({"smoothing_order": before["smoothing_order"]})  # an accepted one clears it
        t1 = time.monotonic()
        self.assertTrue(wait_for(lambda: rec.diag_since(t1, DiagnosticStatus.OK, "driving"), 3.0))

    def test_uncertainty_layer_read_only_when_on(self):
        """The costmap's `uncertainty` layer through dynamic_reconfigure, the params and the fusion:
        with uncertainty_unknown_above on, its cells above the threshold and its NaN cells are
        unknown and counted in the diagnostics, and the vehicle drives on; off, nothing is counted."""
        from dynamic_reconfigure.client import Client

        rec = self.rec
        self.assert_drives(0, "at the start")
        client = Client("mppi_controller", timeout=10)
        self.costmap.set_mode("uncertain")

        def counts_since(t0):
            d = rec.last_diag()
            if not d or d[0] < t0:
                return None
            k = d[3]
            return int(k.get("cells unknown by uncertainty", "-1")), int(
                k.get("uncertainty cells not finite (unknown)", "-1")
            )

        def reaches(want):
            t = time.monotonic()
            ok = wait_for(lambda: counts_since(t) == want, 5.0, step=0.1)
            self.assertTrue(ok, f"diagnostic counts {counts_since(t)}, expected {want}; last {rec.last_diag()}")

        time.sleep(0.5)  # a few costmaps with the layer fused, the option still off
        reaches((0, 0))
        after = client.update_configuration({"uncertainty_unknown_above": 0.01})
        self.assertEqual(after["uncertainty_unknown_above"], 0.01)
        t_on = time.monotonic()
        reaches((UNCERTAIN_NAN + UNCERTAIN_HIGH, UNCERTAIN_NAN))
        self.assertTrue(rec.driving_since(t_on, 0.5), "a few uncertain cells stopped the vehicle")
        print(f"[mppi_bad_input] uncertainty layer on: counted as expected; '{rec.last_diag()[2]}'")
        client.update_configuration({"uncertainty_unknown_above": 0.0})
        reaches((0, 0))
        self.costmap.set_mode("ok")


if __name__ == "__main__":
    rospy.init_node("mppi_bad_input_test")
    rostest.rosrun("hdif", "mppi_bad_input_check", BadInput)
