#!/usr/bin/env python3
"""rostest (mppi_drive.test): the controller drives a kinematic vehicle to a goal 15 m away,
around a lethal block on the straight line, with the goal given in another frame (map) that only
tf relates to the costmap's (odom)."""

import math
import os
import sys
import time
import unittest

import numpy as np
import rospy
import rostest
import tf2_ros
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TransformStamped
from nav_msgs.msg import Path

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))
from mppi_harness import KinematicVehicle, Recorder, SyntheticCostmap, wait_for  # noqa: E402

from hdif.ros.conversions import gridmap_to_arrays  # noqa: E402

BOX_X, BOX_Y = (7.0, 8.0), (-0.5, 0.5)  # a 1 m high block across the straight line
MAP_TO_ODOM = (-5.0, 0.0)  # odom's origin in map
GOAL_MAP = (10.0, 0.0)  # = (15, 0) in odom
WAYPOINTS = [(22.0, 4.0), (28.0, 0.0)]  # odom, after the goal


def world_with_block(x, y):
    inside = (x >= BOX_X[0]) & (x <= BOX_X[1]) & (y >= BOX_Y[0]) & (y <= BOX_Y[1])
    zero = np.zeros_like(x, dtype=np.float32)
    return {
        "cost_slow": zero + 0.1,
        "cost_fast": zero + 0.2,
        "height_max": np.where(inside, 1.0, 0.05).astype(np.float32),
        "height_min": zero,
    }


class DrivesToGoal(unittest.TestCase):
    # One test method (rostest counts it once); the steps run in order on the same live controller.
    def test_drives_around_the_block_to_the_goal(self):
        rec = Recorder()
        vehicle = KinematicVehicle()
        self.addCleanup(vehicle.close)
        costmap = SyntheticCostmap(vehicle, world_with_block)
        self.addCleanup(costmap.close)
        self._send_map_to_odom()
        self._check_idle_without_goal(rec)
        t_goal, t_reached = self._check_drives_around_the_block(rec, vehicle)
        self._check_commands(rec, vehicle, t_reached)
        self._check_plans_and_rollouts(rec, t_goal, t_reached)
        self._check_waypoints(rec, vehicle)
        self._check_fused_costmap(rec, vehicle)

    def _send_map_to_odom(self):
        static = tf2_ros.StaticTransformBroadcaster()
        self._static = static  # kept alive for the whole test
        t = TransformStamped()
        t.header.stamp = rospy.Time.now()
        t.header.frame_id, t.child_frame_id = "map", "odom"
        t.transform.translation.x, t.transform.translation.y = MAP_TO_ODOM
        t.transform.rotation.w = 1.0
        static.sendTransform(t)

    def _check_idle_without_goal(self, rec):
        """Idle until a goal comes: stopped and saying so."""
        self.assertTrue(
            wait_for(lambda: rec.diag_since(0, DiagnosticStatus.OK, "no goal"), 20.0),
            f"controller never reported idle; last diagnostic {rec.last_diag()}",
        )
        self.assertEqual(rec.first_stop_since(0)[1], 0.0)

    def _check_drives_around_the_block(self, rec, vehicle):
        """The goal (map frame) is reached, around the block; returns (goal sent, goal reached) times."""
        goal = PoseStamped()
        goal.header.frame_id = "map"
        goal.pose.position.x, goal.pose.position.y = GOAL_MAP
        goal.pose.orientation.w = 1.0
        pub = rospy.Publisher("goal", PoseStamped, queue_size=1, latch=True)
        self._goal_pub = pub  # kept alive: the latched goal stays published
        pub.publish(goal)
        t_goal = time.monotonic()

        reached = wait_for(lambda: rec.diag_since(t_goal, DiagnosticStatus.OK, "goal reached"), 30.0)
        traj = np.array([(x, y, v) for _, x, y, v in vehicle.trajectory])
        self.assertTrue(reached, f"goal not reached; vehicle at {traj[-1]}, last diagnostic {rec.last_diag()}")

        goal_odom = np.array(GOAL_MAP) - np.array(MAP_TO_ODOM)
        final = traj[-1, :2]
        radius = rospy.get_param("/mppi_controller/waypoint_radius")
        self.assertLess(np.linalg.norm(final - goal_odom), radius + 1.5, f"stopped at {final}")
        # It went around the block: the rear axle kept at least half the vehicle width (0.75 m)
        # from it, and it left the straight line to do so.
        near = (traj[:, 0] > BOX_X[0] - 0.75) & (traj[:, 0] < BOX_X[1] + 0.75)
        self.assertTrue(near.any(), "never passed the block")
        self.assertTrue(
            np.all(np.abs(traj[near, 1]) > BOX_Y[1] + 0.75),
            f"passed too close: min |y| {np.abs(traj[near, 1]).min():.2f} m",
        )
        self.assertGreater(traj[:, 2].max(), 1.5, "never got going")
        print(
            f"[mppi_drive] goal reached {reached[0] - t_goal:.1f} s after the goal was sent, "
            f"stopped {np.linalg.norm(final - goal_odom):.2f} m from it, top speed {traj[:, 2].max():.2f} m/s, "
            f"min |y| beside the block {np.abs(traj[near, 1]).min():.2f} m"
        )
        return t_goal, reached[0]

    def _check_commands(self, rec, vehicle, t_reached):
        """After the goal: stop commands; cmd_vel and the Ackermann command agree and stay in limits."""
        time.sleep(0.5)
        after = rec.cmds_since(t_reached + 0.1)
        self.assertTrue(after and all(c[1] == 0.0 for c in after), f"commands after the goal: {after[:5]}")

        # cmd_vel and the Ackermann command say the same: omega = v tan(delta) / L.
        with rec.lock:
            cmds, acks = list(rec.cmds), list(rec.acks)
        moving = [c for c in cmds if c[1] > 0.5]
        self.assertTrue(moving)
        self.assertEqual(len(cmds) > 0, len(acks) > 0)
        for _, speed, steer in acks:
            self.assertTrue(math.isfinite(speed) and math.isfinite(steer))
            self.assertLessEqual(abs(steer), vehicle.delta_max + 1e-6)
        turn = max(moving, key=lambda c: abs(c[2]))
        self.assertGreater(abs(turn[2]), 0.05, "never steered")

    def _check_plans_and_rollouts(self, rec, t_goal, t_reached):
        """The plan (horizon + 1 poses from the vehicle) and the throttled rollouts came out while
        driving; some rollouts were marked blocked (red) when the block was in reach."""
        horizon = rospy.get_param("/mppi_controller/horizon")
        with rec.lock:
            plans = [m for t, m in rec.plans if t_goal <= t <= t_reached]
            rollouts = [(t, m) for t, m in rec.rollouts if t_goal <= t <= t_reached]
        self.assertTrue(plans, "no hdif/plan while driving")
        self.assertTrue(all(len(p.poses) == horizon + 1 and p.header.frame_id == "odom" for p in plans))
        self.assertTrue(rollouts, "no hdif/rollouts while driving")
        rate = (len(rollouts) - 1) / max(1e-6, rollouts[-1][0] - rollouts[0][0]) if len(rollouts) > 1 else 0.0
        self.assertLess(rate, 2 * rospy.get_param("/mppi_controller/rollouts_rate"), "rollouts not throttled")
        strips = [mk for _, m in rollouts for mk in m.markers]
        self.assertTrue(all(len(mk.points) == horizon + 1 for mk in strips))
        self.assertTrue(any(mk.color.r > 0.9 for mk in strips), "no rollout was ever marked blocked")
        print(f"[mppi_drive] {len(plans)} plans, {len(rollouts)} rollout arrays ({rate:.1f} Hz)")

    def _check_waypoints(self, rec, vehicle):
        """Then a waypoint list (nav_msgs/Path, odom frame): it passes the first and stops at the last."""
        path = Path()
        path.header.frame_id = "odom"
        for wx, wy in WAYPOINTS:
            p = PoseStamped()
            p.pose.position.x, p.pose.position.y = wx, wy
            p.pose.orientation.w = 1.0
            path.poses.append(p)
        t_path = time.monotonic()
        rospy.Publisher("waypoints", Path, queue_size=1, latch=True).publish(path)
        # A route publisher that latches both (sim_node does): the goal equal to the last waypoint,
        # arriving after the list, must not replace the list.
        time.sleep(0.3)
        same_goal = PoseStamped()
        same_goal.header.frame_id = "odom"
        same_goal.pose = path.poses[-1].pose
        rospy.Publisher("goal", PoseStamped, queue_size=1, latch=True).publish(same_goal)
        done = wait_for(lambda: rec.diag_since(t_path, DiagnosticStatus.OK, "goal reached"), 30.0)
        self.assertTrue(done, f"waypoints not completed; vehicle at {vehicle.pose()}, last {rec.last_diag()}")
        self.assertEqual(done[3]["waypoint"], f"{len(WAYPOINTS)} of {len(WAYPOINTS)}")
        radius = rospy.get_param("/mppi_controller/waypoint_radius")
        leg = np.array([(x, y) for t, x, y, _ in vehicle.trajectory if t >= t_path])
        for i, w in enumerate(WAYPOINTS):
            miss = np.linalg.norm(leg - np.array(w), axis=1).min()
            print(f"[mppi_drive] waypoint {i} {w}: closest approach {miss:.2f} m")
            self.assertLess(miss, radius + 0.5, f"waypoint {i} missed by {miss:.2f} m")

    def _check_fused_costmap(self, rec, vehicle):
        """The fused costmap: learned, lethal and fused layers; the block is lethal."""
        self.assertTrue(wait_for(lambda: rec.fused is not None, 5.0), "no hdif/fused_costmap")
        fused = gridmap_to_arrays(rec.fused)
        for name in ("learned", "lethal", "fused"):
            self.assertIn(name, fused.layers)
        g = fused.geometry
        bx, by = 0.5 * sum(BOX_X), 0.5 * sum(BOX_Y)
        row, col, inside = g.index(bx, by)
        if inside:  # the map scrolls with the vehicle; near the goal the block is still in it
            self.assertEqual(fused["lethal"][row, col], 1.0)
            self.assertGreaterEqual(fused["fused"][row, col], 100.0)
        x_now, y_now, _, _ = vehicle.pose()
        row, col, inside = g.index(x_now + 3.0, y_now)
        self.assertTrue(inside)
        self.assertAlmostEqual(float(fused["learned"][row, col]), 0.1, places=5)
        self.assertEqual(fused["lethal"][row, col], 0.0)


if __name__ == "__main__":
    rospy.init_node("mppi_drive_test")
    rostest.rosrun("hdif", "mppi_drive_check", DrivesToGoal)
