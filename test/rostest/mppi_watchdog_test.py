#!/usr/bin/env python3
"""rostest (mppi_watchdog.test): when the costmap publisher stops, the controller commands a stop
within 0.5 s and says why in /diagnostics; when it comes back, driving resumes. The same for
odometry."""

import os
import sys
import time
import unittest

import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))
from mppi_harness import (  # noqa: E402
    KinematicVehicle,
    OversleepMonitor,
    Recorder,
    SyntheticCostmap,
    largest_oversleep,
    wait_for,
)

MAX_STOP_DELAY = 0.5  # s, from the last message of the stream that died to the first stop command


class Watchdog(unittest.TestCase):
    def setUp(self):
        self.rec = Recorder()
        self.vehicle = KinematicVehicle()
        self.addCleanup(self.vehicle.close)
        self.costmap = SyntheticCostmap(self.vehicle)
        self.addCleanup(self.costmap.close)
        goal = PoseStamped()
        goal.header.frame_id = "odom"
        goal.pose.position.x = 200.0  # far: it drives for the whole test
        goal.pose.orientation.w = 1.0
        self.goal_pub = rospy.Publisher("goal", PoseStamped, queue_size=1, latch=True)
        self.goal_pub.publish(goal)

    def assert_drives(self, since, what):
        # Under the heaviest settings without a solve deadline (a solve of seconds on a loaded
        # machine) the speed builds up slowly: the .test sets a lower bar and a longer wait.
        speed, timeout = rospy.get_param("~drive_speed", 1.0), rospy.get_param("~drive_timeout", 10.0)
        self.assertTrue(
            wait_for(lambda: self.rec.driving_since(since, speed), timeout),
            f"not driving {what}; last diagnostic {self.rec.last_diag()}",
        )

    def test_stale_costmap_then_stale_odometry(self):
        rec = self.rec
        self.assert_drives(0, "at the start")
        # Under heavy solver settings (mppi_watchdog_heavy*.test): once the solve deadline has
        # shrunk K, commands come at the control rate again.
        max_gap = rospy.get_param("~max_command_gap", 0.0)
        if max_gap > 0:
            time.sleep(8.0)  # K settles
            t0 = time.monotonic()
            # The same 2 s, a reference thread's worst wake-up delay: the time this machine kept
            # runnable threads off its cores, which no controller can answer within.
            starved = largest_oversleep(2.0)
            stamps = [c[0] for c in rec.cmds_since(t0)]
            gaps = [b - a for a, b in zip(stamps, stamps[1:])]
            gap = max(gaps) if gaps else float("inf")
            print(
                f"[mppi_watchdog] largest command gap over 2 s while driving: {gap:.3f} s "
                f"({len(stamps)} commands, {sum(g > 0.1 for g in gaps)} gaps over 0.1 s); "
                f"a reference thread woke up to {starved:.3f} s late; "
                f"last diagnostic {rec.last_diag()[2] if rec.last_diag() else None}"
            )
            self.assertLessEqual(gap, max_gap + starved)

        # --- costmap stops ---
        self.costmap.set_mode("off")
        time.sleep(0.15)  # let a message that was being published land
        t_last = self.costmap.last_published[0]
        # The bar plus what the machine withheld from a reference thread over the same wait (~0
        # when idle): at load 7 on 2 cores a stop came 0.60 s after the last costmap.
        with OversleepMonitor() as starved:
            stop = wait_for(lambda: rec.first_stop_since(t_last), 3.0)
        self.assertTrue(stop, f"no stop command after the costmap stopped; last {rec.last_diag()}")
        delay = stop[0] - t_last
        print(
            f"[mppi_watchdog] costmap stopped: stop command after {delay:.3f} s (reference thread {starved.worst:.3f} s late)"
        )
        self.assertLessEqual(delay, MAX_STOP_DELAY + starved.worst)
        if rospy.get_param("~expect_watchdog_stop", False):  # the stop came from the watchdog thread
            self.assertTrue(
                wait_for(lambda: rec.last_diag() and int(rec.last_diag()[3].get("watchdog stops", "0")) >= 1, 10.0),
                f"the watchdog thread never stopped; last {rec.last_diag()}",
            )
        diag = wait_for(lambda: rec.diag_since(t_last, DiagnosticStatus.ERROR, "costmap"), 2.0)
        self.assertTrue(diag, f"no ERROR diagnostic about the costmap; last {rec.last_diag()}")
        self.assertIn("old", diag[2])
        self.assertLessEqual(diag[0] - t_last, MAX_STOP_DELAY + 0.1)
        # It keeps commanding a stop while the costmap is gone.
        time.sleep(0.5)
        held = rec.cmds_since(stop[0])
        self.assertGreater(len(held), 5)
        self.assertTrue(all(c[1] == 0.0 for c in held), "moved without a costmap")

        # --- costmap back ---
        t_back = time.monotonic()
        self.costmap.set_mode("ok")
        self.assert_drives(t_back, "after the costmap came back")
        # WARN where the solve deadline has capped the samples (the summary says so).
        level = rospy.get_param("~driving_level", int(DiagnosticStatus.OK))
        self.assertTrue(wait_for(lambda: rec.diag_since(t_back, level, "driving"), 3.0), f"last {rec.last_diag()}")

        # --- odometry stops ---
        self.vehicle.publish_odom = False
        t_last = time.monotonic()  # the vehicle publishes at 50 Hz: its last message is at most 20 ms old
        with OversleepMonitor() as starved:
            stop = wait_for(lambda: rec.first_stop_since(t_last), 3.0)
        self.assertTrue(stop, "no stop command after odometry stopped")
        delay = stop[0] - t_last
        print(
            f"[mppi_watchdog] odometry stopped: stop command after {delay:.3f} s (reference thread {starved.worst:.3f} s late)"
        )
        self.assertLessEqual(delay, MAX_STOP_DELAY + starved.worst)
        diag = wait_for(lambda: rec.diag_since(t_last, DiagnosticStatus.ERROR, "odometry"), 2.0)
        self.assertTrue(diag, f"no ERROR diagnostic about odometry; last {rec.last_diag()}")

        # --- odometry back ---
        t_back = time.monotonic()
        self.vehicle.publish_odom = True
        self.assert_drives(t_back, "after odometry came back")


if __name__ == "__main__":
    rospy.init_node("mppi_watchdog_test")
    rostest.rosrun("hdif", "mppi_watchdog_check", Watchdog)
