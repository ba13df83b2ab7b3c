#!/usr/bin/env python3
"""rostest node for lockstep_loop.test."""

import struct
import threading
import time
import unittest

import rospy
import rostest
from nav_msgs.msg import Odometry


def stamp_of(raw) -> float:
    secs, nsecs = struct.unpack_from("<II", raw._buff, 4)  # GridMap / PointCloud2: the header first
    return secs + 1e-9 * nsecs


class LockStep(unittest.TestCase):
    def test_every_second_cloud_gets_a_fused_costmap(self):
        lock = threading.Lock()
        clouds, fused, odom = [], [], []
        rospy.Subscriber("points", rospy.AnyMsg, lambda m: clouds.append(stamp_of(m)), queue_size=100)
        rospy.Subscriber("hdif/fused_costmap", rospy.AnyMsg, lambda m: fused.append(stamp_of(m)), queue_size=100)

        def on_odom(m):
            with lock:
                odom.append((m.header.stamp.to_sec(), m.pose.pose.position.x, m.pose.pose.position.y))

        rospy.Subscriber("odom", Odometry, on_odom, queue_size=100)
        deadline = time.monotonic() + 170.0
        while time.monotonic() < deadline and not rospy.is_shutdown():
            with lock:
                if len(odom) > 2 and odom[-1][0] - odom[0][0] > 12.0:
                    break
            time.sleep(0.1)
        with lock:
            self.assertGreater(len(odom), 2, "no odometry: the simulator did not run")
            t0, x0, _ = odom[0]
            t1, x1, y1 = odom[-1]
        self.assertGreater(t1 - t0, 12.0, "simulated time did not advance 12 s: the lock-step stalled")
        self.assertGreater(x1 - x0, 10.0, f"the vehicle moved only {x1 - x0:.1f} m toward the goal in {t1 - t0:.0f} s")
        # The invariant: the sim waited for a fused costmap stamped with every second cloud. The
        # subscribers joined late, so compare from the first fused costmap on.
        first = fused[0]
        sent = [c for c in clouds if c >= first - 1e-6]
        paced = sent[::2][:-1]
        got = set(round(f, 3) for f in fused)
        missing = [c for c in paced if round(c, 3) not in got]
        self.assertGreater(len(paced), 40)
        self.assertLessEqual(
            len(missing), 1, f"{len(missing)} of {len(paced)} paced clouds got no fused costmap: {missing[:5]}"
        )
        self.assertEqual(fused, sorted(fused), "fused costmaps out of order")


if __name__ == "__main__":
    rospy.init_node("lockstep_check")
    rostest.rosrun("hdif", "lockstep_check", LockStep)
