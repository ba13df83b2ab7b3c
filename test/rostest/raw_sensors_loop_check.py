#!/usr/bin/env python3
"""rostest node for raw_sensors_loop.test: the closed loop from raw lidar + camera leaves the grass,
and the colouriser's colours hold up against the simulator's ground truth along the way.

Left the grass: as in the reported grass_patch runs (docs/results.md), HDIF takes a dirt path
around the tall grass (x 20-90 m, |y| < 5 m), where a geometry-only stack drives through it
(y about 0). Here: along x 28-40 m, where both dirt paths run at |y| = 7.5 m, the vehicle's
position is outside the grass (|y| > 5 m) in >= 90 % of the odometry samples. The driving
colouriser uses sloped footprints.

Colours (hdif.ros.colorize_truth, as colorize_sim.test), for the default flat footprints and for
sloped ones: >= 95 % of the points the camera shows get their true colour, and < 1 % of the painted
points are ones the camera does not show. Occlusion: the truth's hidden points are those hidden
whatever the canopy's draw (the camera draws its own grass canopy, so about half of the grass
returns it does not show are hidden only by that draw, a coin toss no colouriser can call; they
are logged as hidden_by_draw). With sloped footprints < 10 % of the hidden points are painted.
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
MIN_HIDDEN = (
    10  # hidden points (whatever the canopy draw): grass_patch has ~0.13 per scan; the rocks are colorize_sim.test
)
TOLERANCE = 40
TOPICS = {
    "truth": "hdif/ground_truth/points",
    "occl": "points_nan",
    "sloped": "points_sloped",
    "plain": "points_no_occlusion",
}
CHECKED = ("occl", "sloped")  # the colourisers judged against the truth


class CloudSets:
    """The ground-truth, occlusion-checked (flat and sloped footprints) and unchecked clouds of each
    scan, matched by stamp and compared once all are in; and the odometry positions."""

    def __init__(self):
        self.lock = threading.Lock()
        self.pending = {}  # stamp -> {name: msg}, until all three are in
        self.st = {"sets": 0, "usable": 0, "stale": 0, "totals": {k: {} for k in CHECKED}, "odom": []}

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
                # Sets whose clouds never all arrive (a colouriser skipped a scan) are
                # dropped once newer ones exist, so memory stays bounded.
                for old in [k for k in pending if k < key - 2_000_000_000]:
                    del pending[old]
                if ready is None:
                    return
                st["sets"] += 1
                if st["sets"] <= WARM_UP:
                    return
            if not all(colorize_truth.usable(ready[k], ready["plain"]) for k in CHECKED):
                with lock:
                    st["stale"] += 1
                return
            counts = {
                k: colorize_truth.compare_with_truth(ready["truth"], ready[k], ready["plain"], TOLERANCE)
                for k in CHECKED
            }
            with lock:
                st["usable"] += 1
                for k in CHECKED:
                    st["totals"][k] = colorize_truth.add(st["totals"][k], counts[k])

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
        """(odometry positions, comparison totals per checked colouriser, sets, usable sets, stale sets)."""
        with self.lock:
            st = self.st
            totals = {k: dict(v) for k, v in st["totals"].items()}
            return list(st["odom"]), totals, st["sets"], st["usable"], st["stale"]


class RawSensorsLoop(unittest.TestCase):
    def test_leaves_the_grass_with_true_colours(self):
        sets_in = CloudSets()
        sets_in.subscribe()
        wall = sets_in.wait_until_past(X_END, 420.0)
        odom, per, sets, used, stale = sets_in.snapshot()
        self.assertTrue(odom, "no odometry: the simulator did not run")
        self.assertGreaterEqual(odom[-1][0], X_END, f"the vehicle got to x = {odom[-1][0]:.1f} m only in {wall:.0f} s")
        beside = [abs(y) > GRASS_HALF_WIDTH for x, y in odom if X_FROM <= x <= X_END]
        off_grass = sum(beside) / max(1, len(beside))
        ys = [y for x, y in odom if X_FROM <= x <= X_END]
        for name in CHECKED:
            log_summary(name, wall, odom, per[name], sets, used, stale)
        self.assertGreater(len(beside), 20, "too few odometry samples alongside the grass")
        self.assertGreaterEqual(
            off_grass, 0.9, f"the vehicle drove through the grass (mean y {sum(ys) / len(ys):.2f} m)"
        )
        self.assertGreaterEqual(used, 20, f"only {used} comparable sets of clouds ({stale} stale)")
        for name in CHECKED:
            totals = per[name]
            shown = totals.get("shown", 0)
            self.assertGreater(shown, 1000 * used)
            self.assertGreaterEqual(totals.get("correct", 0) / max(1, shown), 0.95, (name, totals))
            self.assertLess(totals["wrong"], 0.01 * totals["painted"], (name, totals))
        sloped, flat = per["sloped"], per["occl"]
        self.assertGreaterEqual(sloped["hidden"], MIN_HIDDEN, sloped)
        self.assertLess(sloped["hidden_painted"], 0.1 * sloped["hidden"], sloped)
        # The points only the camera's canopy draw hides: no bar (a coin toss), but sloped
        # footprints paint fewer of those behind nearer grass returns than flat ones.
        self.assertLess(sloped["hidden_by_draw_painted"], flat["hidden_by_draw_painted"], (sloped, flat))


def log_summary(name, wall, odom, totals, sets, used, stale):
    """One log line with what the run measured: off-grass share, and one colouriser's comparison."""
    beside = [abs(y) > GRASS_HALF_WIDTH for x, y in odom if X_FROM <= x <= X_END]
    off_grass = sum(beside) / max(1, len(beside))
    ys = [y for x, y in odom if X_FROM <= x <= X_END]
    shown = totals.get("shown", 0)
    hidden = totals.get("hidden", 0)
    correct = totals.get("correct", 0) / max(1, shown)
    hidden_painted = totals.get("hidden_painted", 0) / max(1, hidden)
    by_draw = totals.get("hidden_by_draw", 0)
    by_draw_painted = totals.get("hidden_by_draw_painted", 0) / max(1, by_draw)
    rospy.loginfo(
        "raw_sensors_loop_check [%s]: %.0f s wall; x %.0f-%.0f m: %.1f %% of %d samples off the grass, "
        "mean y %.2f m; %d sets (%d usable, %d stale after %d of warm-up): %.2f %% of %d shown points "
        "coloured right, %.2f %% of %d hidden ones painted, %.2f %% of %d hidden only by the camera's "
        "canopy draw painted; %s",
        name,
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
        100 * by_draw_painted,
        by_draw,
        totals,
    )


if __name__ == "__main__":
    rospy.init_node("raw_sensors_loop_check")
    rostest.rosrun("hdif", "raw_sensors_loop_check", RawSensorsLoop)
