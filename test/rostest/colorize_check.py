#!/usr/bin/env python3
"""rostest node for colorize_sim.test: colourised clouds against the simulator's ground truth."""

import threading
import time
import unittest

import rospy
import rostest
from diagnostic_msgs.msg import DiagnosticArray
from sensor_msgs.msg import PointCloud2

from hdif.ros import colorize_truth

TOPICS = {
    "truth": "hdif/ground_truth/points",
    "occl": "points",
    "plain": "points_no_occlusion",
    "drop": "points_dropped",
}
CLOUDS = 6
WARM_UP = 10  # the first second: subscriptions still connecting
TOLERANCE = 40  # per channel: texture varies inside a pixel's footprint


class ColorizeCheck(unittest.TestCase):
    def test_colours_match_the_truth_and_hidden_points_stay_unpainted(self):
        lock = threading.Lock()
        by_stamp = {}
        diag = {}

        def keep(name):
            def cb(m):
                with lock:
                    by_stamp.setdefault(m.header.stamp.to_nsec(), {})[name] = m

            return cb

        def on_diag(m):
            for s in m.status:
                if "Colorize cloud" in s.name:
                    with lock:
                        diag[s.name] = {kv.key: kv.value for kv in s.values}

        for name, topic in TOPICS.items():
            rospy.Subscriber(topic, PointCloud2, keep(name), queue_size=10)
        rospy.Subscriber("/diagnostics", DiagnosticArray, on_diag)
        deadline = time.time() + 120
        while time.time() < deadline:
            with lock:
                complete = [k for k, v in by_stamp.items() if len(v) == len(TOPICS)]
                if len(complete) >= CLOUDS + WARM_UP and len(diag) >= 3:
                    break
            time.sleep(0.2)
        with lock:
            # The first clouds may reach a colouriser before its image subscription is connected.
            complete = sorted(k for k, v in by_stamp.items() if len(v) == len(TOPICS))[WARM_UP:]
            clouds = [by_stamp[k] for k in complete]
            diag = dict(diag)
        self.assertGreaterEqual(len(clouds), CLOUDS, f"only {len(clouds)} complete sets of clouds")
        totals = {}
        # A cloud whose image came too late for one colouriser (a loaded machine) is published
        # uncoloured by it (counted as stale in its diagnostics): such sets are not comparable.
        usable = [c for c in clouds if colorize_truth.usable(c["occl"], c["plain"]) and c["drop"].width]
        # Staleness is the machine's load, not the colouriser's accuracy: half the sets suffice.
        self.assertGreaterEqual(
            len(usable), 0.5 * len(clouds), f"{len(clouds) - len(usable)} of {len(clouds)} sets stale"
        )
        for c in usable:
            counts = colorize_truth.compare_with_truth(c["truth"], c["occl"], c["plain"], TOLERANCE)
            self.assertEqual(c["drop"].width, counts["painted"], "out_of_view drop keeps the coloured points only")
            rospy.loginfo(
                "colorize_check: stamp %d: %d points, %d shown, %d painted",
                c["truth"].header.stamp.to_nsec(),
                c["truth"].width * c["truth"].height,
                counts["shown"],
                counts["painted"],
            )
            totals = colorize_truth.add(totals, counts)
        rospy.loginfo("colorize_check: %s", totals)
        self.assertGreater(totals["shown"], 1000 * CLOUDS)
        self.assertGreaterEqual(totals["correct"] / totals["shown"], 0.95, totals)
        # The occluder case exists: the rocks hide ground from the camera, and without the check
        # most of it takes another colour (the rock's).
        self.assertGreater(totals["hidden"], 50 * CLOUDS, totals)
        self.assertGreater(totals["plain_hidden_wrong"], 0.5 * totals["hidden"], totals)
        self.assertLess(totals["hidden_painted"], 0.1 * totals["hidden"], totals)
        self.assertLess(totals["wrong"], 0.05 * totals["painted"], totals)
        # Diagnostics of each colouriser.
        for name, values in diag.items():
            self.assertIn("points occluded", values, name)
            self.assertGreater(int(values["camera: images matched"]), 0, name)
        occl = next(v for k, v in diag.items() if k.startswith("colorize:") or k.startswith("/colorize:"))
        self.assertGreater(int(occl["points occluded"]), 0)


if __name__ == "__main__":
    rospy.init_node("colorize_check")
    rostest.rosrun("hdif", "colorize_check", ColorizeCheck)
