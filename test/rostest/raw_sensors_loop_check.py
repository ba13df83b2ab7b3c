#!/usr/bin/env python3
"""rostest node for raw_sensors_loop.test: the closed loop from raw lidar + camera leaves the grass,
and the colouriser's colours hold up against the simulator's ground truth along the way.

Left the grass: as in the reported grass_patch runs (docs/results.md), HDIF takes a dirt path
around the tall grass (x 20-90 m, |y| < 5 m), where a geometry-only stack drives through it
(y about 0). Here: along x 28-40 m, where both dirt paths run at |y| = 7.5 m, the vehicle's
position is outside the grass (|y| > 5 m) in >= 90 % of the odometry samples.

Colours (hdif.ros.colorize_truth, as colorize_sim.test): >= 95 % of the points the camera shows
get their true colour, and < 1 % of the painted points are ones the camera does not show.

What this course cannot show is the occlusion check's bar of colorize_sim.test (< 10 % of the
hidden points painted, behind rocks): grass_patch's only occluder is the tall grass itself, and
its hidden points (~1 % of those in the image) are grass returns just behind nearer grass, within
the check's margin (0.3 m + 0.15 x depth), so about half of them are painted, with the colour of
the grass in front. They are logged, and bounded only through the < 1 % above.
"""

import threading
import time
import unittest

import rospy
import rostest
from nav_msgs.msg import Odometry
from sensor_msgs.msg import PointCloud2

from hdif.ros import colorize_truth

X_FROM, X_END = 28.0, 40.0  # m along the course, alongside the grass
GRASS_HALF_WIDTH = 5.0
WARM_UP = 10  # complete sets: subscriptions still connecting
TOLERANCE = 40
TOPICS = {"truth": "hdif/ground_truth/points", "occl": "points_nan", "plain": "points_no_occlusion"}


class CloudSets:
    """The ground-truth, occlusion-checked and unchecked clouds of each scan, matched by stamp and
    compared once all three are in; and the odometry positions."""

    def __init__(self):
        self.lock = threading.Lock()
        self.pending = {}  # stamp -> {name: msg}, until all three are in
        self.st = {"sets": 0, "usable": 0, "stale": 0, "totals": {}, "odom": []}

    def subscribe(self):
        for name, topic in TOPICS.items():
            rospy.Subscriber(topic, PointCloud2, self.keep(name), queue_size=5, buff_size=1 << 24)
        rospy.Subscriber("odom", Odometry, self.on_odom, queue_size=50)

    def keep(self, name):
        lock, pending, st = self.lock, self.pending, self.st

        def cb(m):
            key = m.header.stamp.to_nsec()
            with lock:
                pending.setdefault(key, {})[name] = m
                ready = pending[key] if len(pending[key]) == len(TOPICS) else None
                if ready is not None:
                    del pending[key]
                # Sets one of the clouds never completes (a colouriser skipped a scan) are
                # dropped once newer ones exist, so memory stays bounded.
                for old in [k for k in pending if k < key - 2_000_000_000]:
                    del pending[old]
                if ready is None:
                    return
                st["sets"] += 1
                if st["sets"] <= WARM_UP:
                    return
            if not colorize_truth.usable(ready["occl"], ready["plain"]):
                with lock:
                    st["stale"] += 1
                return
            counts = colorize_truth.compare_with_truth(ready["truth"], ready["occl"], ready["plain"], TOLERANCE)
            with lock:
                st["usable"] += 1
                st["totals"] = colorize_truth.add(st["totals"], counts)

        return cb

    def on_odom(self, m):
        with self.lock:
            self.st["odom"].append((m.pose.pose.position.x, m.pose.pose.position.y))

    def wait_until_past(self, x_end, timeout):
        """Until the vehicle is at x >= x_end (or timeout s of wall time); returns the seconds waited."""
        start = time.monotonic()
        deadline = start + timeout
        while time.monotonic() < deadline and not rospy.is_shutdown():
            with self.lock:
                if self.st["odom"] and self.st["odom"][-1][0] >= x_end:
                    break
            time.sleep(0.5)
        return time.monotonic() - start

    def snapshot(self):
        """(odometry positions, comparison totals, sets, usable sets, stale sets)."""
        with self.lock:
            st = self.st
            return list(st["odom"]), dict(st["totals"]), st["sets"], st["usable"], st["stale"]


class RawSensorsLoop(unittest.TestCase):
    def test_leaves_the_grass_with_true_colours(self):
        sets_in = CloudSets()
        sets_in.subscribe()
        wall = sets_in.wait_until_past(X_END, 420.0)
        odom, totals, sets, used, stale = sets_in.snapshot()
        self.assertTrue(odom, "no odometry: the simulator did not run")
        self.assertGreaterEqual(odom[-1][0], X_END, f"the vehicle got to x = {odom[-1][0]:.1f} m only in {wall:.0f} s")
        beside = [abs(y) > GRASS_HALF_WIDTH for x, y in odom if X_FROM <= x <= X_END]
        off_grass = sum(beside) / max(1, len(beside))
        ys = [y for x, y in odom if X_FROM <= x <= X_END]
        shown = totals.get("shown", 0)
        correct = totals.get("correct", 0) / max(1, shown)
        log_summary(wall, odom, totals, sets, used, stale)
        self.assertGreater(len(beside), 20, "too few odometry samples alongside the grass")
        self.assertGreaterEqual(
            off_grass, 0.9, f"the vehicle drove through the grass (mean y {sum(ys) / len(ys):.2f} m)"
        )
        self.assertGreaterEqual(used, 20, f"only {used} comparable sets of clouds ({stale} stale)")
        self.assertGreater(shown, 1000 * used)
        self.assertGreaterEqual(correct, 0.95, totals)
        self.assertLess(totals["wrong"], 0.01 * totals["painted"], totals)


def log_summary(wall, odom, totals, sets, used, stale):
    """One log line with what the run measured: off-grass share, and the colour comparison."""
    beside = [abs(y) > GRASS_HALF_WIDTH for x, y in odom if X_FROM <= x <= X_END]
    off_grass = sum(beside) / max(1, len(beside))
    ys = [y for x, y in odom if X_FROM <= x <= X_END]
    shown = totals.get("shown", 0)
    hidden = totals.get("hidden", 0)
    correct = totals.get("correct", 0) / max(1, shown)
    hidden_painted = totals.get("hidden_painted", 0) / max(1, hidden)
    rospy.loginfo(
        "raw_sensors_loop_check: %.0f s wall; x %.0f-%.0f m: %.1f %% of %d samples off the grass, "
        "mean y %.2f m; %d sets (%d usable, %d stale after %d of warm-up): %.2f %% of %d shown points "
        "coloured right, %.2f %% of %d hidden ones painted; %s",
        wall,
        X_FROM,
        X_END,
        100 * off_grass,
        len(beside),
        sum(ys) / max(1, len(ys)),
        sets,
        used,
        stale,
        WARM_UP,
        100 * correct,
        shown,
        100 * hidden_painted,
        hidden,
        totals,
    )


if __name__ == "__main__":
    rospy.init_node("raw_sensors_loop_check")
    rostest.rosrun("hdif", "raw_sensors_loop_check", RawSensorsLoop)
