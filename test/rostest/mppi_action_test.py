#!/usr/bin/env python3
"""rostest (mppi_action.test): move_base's action on the MPPI controller, driven through
actionlib's SimpleActionClient against the kinematic vehicle and synthetic costmap of
mppi_harness."""

import math
import os
import sys
import threading
import time
import unittest

import actionlib
import rospy
import rostest
import tf2_ros
from actionlib_msgs.msg import GoalStatus
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PoseStamped, TransformStamped, Twist
from move_base_msgs.msg import MoveBaseAction, MoveBaseActionResult, MoveBaseGoal

sys.path.insert(0, os.path.dirname(os.path.realpath(__file__)))
from mppi_harness import KinematicVehicle, Recorder, SyntheticCostmap, wait_for  # noqa: E402

MAP_TO_ODOM = (-5.0, 0.0)  # odom's origin in map
STUCK_TIMEOUT = 1.0  # mppi_action.test's ~action_stuck_timeout


def pose(frame, x, y):
    p = PoseStamped()
    p.header.frame_id = frame
    p.header.stamp = rospy.Time(0)
    p.pose.position.x, p.pose.position.y = x, y
    p.pose.orientation.w = 1.0
    return p


def goal(frame, x, y):
    return MoveBaseGoal(target_pose=pose(frame, x, y))


class RosTimedCommands:
    """cmd_vel with the ROS time it arrived (the cancel-to-stop latency is measured in ROS time)."""

    def __init__(self):
        self.lock = threading.Lock()
        self.cmds = []  # (ROS time s, v)
        rospy.Subscriber("cmd_vel", Twist, self.on_cmd, queue_size=50)

    def on_cmd(self, m):
        with self.lock:
            self.cmds.append((rospy.Time.now().to_sec(), m.linear.x))

    def since(self, t0):
        with self.lock:
            return [c for c in self.cmds if c[0] >= t0]


class ActionResults:
    """Every move_base/result, to see the state of a goal the SimpleActionClient no longer tracks."""

    def __init__(self):
        self.lock = threading.Lock()
        self.results = []  # (status, text)
        rospy.Subscriber("move_base/result", MoveBaseActionResult, self.on_result, queue_size=20)

    def on_result(self, m):
        with self.lock:
            self.results.append((m.status.status, m.status.text))

    def find(self, status, needle=""):
        with self.lock:
            return next((r for r in self.results if r[0] == status and needle in r[1]), None)


class MoveBaseActionTest(unittest.TestCase):
    # One test method (rostest counts it once); the numbered steps run in order on one live controller.
    def test_move_base_action(self):
        rec = Recorder()
        cmds = RosTimedCommands()
        results = ActionResults()
        vehicle = KinematicVehicle()
        self.addCleanup(vehicle.close)
        costmap = SyntheticCostmap(vehicle)
        self.addCleanup(costmap.close)
        static = tf2_ros.StaticTransformBroadcaster()
        t = TransformStamped()
        t.header.stamp = rospy.Time.now()
        t.header.frame_id, t.child_frame_id = "map", "odom"
        t.transform.translation.x, t.transform.translation.y = MAP_TO_ODOM
        t.transform.rotation.w = 1.0
        static.sendTransform(t)
        simple_goal_pub = rospy.Publisher("/move_base_simple/goal", PoseStamped, queue_size=1, latch=True)

        client = actionlib.SimpleActionClient("move_base", MoveBaseAction)
        self.assertTrue(client.wait_for_server(rospy.Duration(20.0)), "no move_base action server")
        self.assertTrue(
            wait_for(lambda: rec.diag_since(0, DiagnosticStatus.OK, "no goal"), 20.0),
            f"controller never reported idle; last diagnostic {rec.last_diag()}",
        )
        x0, y0 = self._check_goal_in_map_succeeds(client, vehicle)
        self._check_refused_goals_abort(client)
        self._check_preempted_by_a_new_goal(client, vehicle, results, x0, y0)
        self._check_cancel_stops(client, cmds, rec)
        self._check_simple_goal_topic(simple_goal_pub, vehicle, cmds, rec)
        self._check_blocked_goal_aborts(client, vehicle, costmap, rec)

    def _check_goal_in_map_succeeds(self, client, vehicle):
        """1. A goal in map (12 m ahead in odom): feedback in the planning frame, then succeeded.
        Returns the vehicle's (x, y) there."""
        feedback = []
        client.send_goal(goal("map", 7.0, 0.0), feedback_cb=feedback.append)
        self.assertTrue(client.wait_for_result(rospy.Duration(40.0)), f"no result; vehicle at {vehicle.pose()}")
        self.assertEqual(client.get_state(), GoalStatus.SUCCEEDED, client.get_goal_status_text())
        self.assertEqual(client.get_goal_status_text(), "goal reached")
        self.assertGreater(len(feedback), 5)
        self.assertEqual(feedback[-1].base_position.header.frame_id, "odom")
        radius = rospy.get_param("/mppi_controller/waypoint_radius")
        fx, fy = feedback[-1].base_position.pose.position.x, feedback[-1].base_position.pose.position.y
        self.assertLess(math.hypot(fx - 12.0, fy), radius + 0.5, f"last feedback at ({fx:.2f}, {fy:.2f})")
        self.assertLess(feedback[0].base_position.pose.position.x, fx)
        x0, y0, _, _ = vehicle.pose()
        return x0, y0

    def _check_refused_goals_abort(self, client):
        """2. Refused goals: aborted at once, with the reason."""
        client.send_goal(goal("odom", float("nan"), 0.0))
        self.assertTrue(client.wait_for_result(rospy.Duration(5.0)))
        self.assertEqual(client.get_state(), GoalStatus.ABORTED)
        self.assertIn("not finite", client.get_goal_status_text())
        client.send_goal(goal("odom", 2e6, 0.0))
        self.assertTrue(client.wait_for_result(rospy.Duration(5.0)))
        self.assertEqual(client.get_state(), GoalStatus.ABORTED)
        self.assertIn("not a reachable goal", client.get_goal_status_text())

    def _check_preempted_by_a_new_goal(self, client, vehicle, results, x0, y0):
        """3. Preempted by a new goal: the first ends PREEMPTED, the vehicle drives on to the second."""
        client.send_goal(goal("odom", x0 + 40.0, y0))
        self.assertTrue(wait_for(lambda: vehicle.pose()[3] > 1.0, 15.0), "not driving to the far goal")
        client.send_goal(goal("odom", x0 + 40.0, y0 + 4.0))
        self.assertTrue(
            wait_for(lambda: results.find(GoalStatus.PREEMPTED, "preempted by a new goal"), 5.0),
            f"first goal not preempted; results {results.results}",
        )
        # The second goal's ACTIVE comes on the status topic, which may trail the first goal's result.
        wait_for(lambda: client.get_state() != GoalStatus.PENDING, 5.0)
        self.assertEqual(client.get_state(), GoalStatus.ACTIVE)
        self.assertTrue(wait_for(lambda: vehicle.pose()[3] > 1.5, 10.0), "not driving to the second goal")

    def _check_cancel_stops(self, client, cmds, rec):
        """4. Cancel: a zero command within 0.5 s of ROS time, PREEMPTED, and it stays stopped."""
        t_cancel = rospy.Time.now().to_sec()
        client.cancel_goal()
        self.assertTrue(wait_for(lambda: any(v == 0.0 for _, v in cmds.since(t_cancel)), 5.0), "no stop")
        t_zero = next(t for t, v in cmds.since(t_cancel) if v == 0.0)
        print(f"[mppi_action] cancel -> zero command: {t_zero - t_cancel:.3f} s (ROS time)")
        self.assertLessEqual(t_zero - t_cancel, 0.5)
        self.assertTrue(client.wait_for_result(rospy.Duration(5.0)))
        self.assertEqual(client.get_state(), GoalStatus.PREEMPTED)
        self.assertEqual(client.get_goal_status_text(), "cancelled: stopped")
        rospy.sleep(1.0)
        moving = [c for c in cmds.since(t_zero) if c[1] != 0.0]
        self.assertEqual(moving, [], "a moving command after the cancel's stop")
        self.assertTrue(rec.diag_since(0, DiagnosticStatus.OK, "no goal"))

    def _check_simple_goal_topic(self, simple_goal_pub, vehicle, cmds, rec):
        """5. rviz's 2D Nav Goal topic is a goal like `goal`."""
        x1, y1, yaw1, _ = vehicle.pose()
        t_simple, w_simple = rospy.Time.now().to_sec(), time.monotonic()
        simple_goal_pub.publish(pose("odom", x1 + 8.0 * math.cos(yaw1), y1 + 8.0 * math.sin(yaw1)))
        self.assertTrue(wait_for(lambda: any(v > 0.3 for _, v in cmds.since(t_simple)), 10.0), "simple goal ignored")
        self.assertTrue(
            wait_for(lambda: rec.diag_since(w_simple, DiagnosticStatus.OK, "goal reached"), 30.0),
            f"simple goal not reached; vehicle at {vehicle.pose()}",
        )

    def _check_blocked_goal_aborts(self, client, vehicle, costmap, rec):
        """6. Blocked: a lethal (+inf learned cost) band across the whole map around the vehicle, so
        every rollout starts in it: aborted after the stuck timeout, with the reason."""
        x2, y2, yaw2, _ = vehicle.pose()
        client.send_goal(goal("odom", x2 + 30.0 * math.cos(yaw2), y2 + 30.0 * math.sin(yaw2)))
        self.assertTrue(wait_for(lambda: vehicle.pose()[3] > 1.0, 15.0), "not driving to the blocked goal")
        xb = vehicle.pose()[0]
        costmap.wall = (xb - 4.0, xb + 12.0)
        costmap.set_mode("inf_wall")
        t_wall = rospy.Time.now().to_sec()
        self.assertTrue(client.wait_for_result(rospy.Duration(15.0)), f"never aborted; last {rec.last_diag()}")
        t_end = rospy.Time.now().to_sec()
        self.assertEqual(client.get_state(), GoalStatus.ABORTED, client.get_goal_status_text())
        text = client.get_goal_status_text()
        print(f"[mppi_action] blocked: '{text}' {t_end - t_wall:.2f} s after the wall")
        self.assertIn("every rollout is blocked by a lethal cell for", text)
        self.assertIn("m to go", text)
        self.assertGreaterEqual(t_end - t_wall, STUCK_TIMEOUT)
        costmap.set_mode("ok")


if __name__ == "__main__":
    rospy.init_node("mppi_action_test")
    rostest.rosrun("hdif", "mppi_action_check", MoveBaseActionTest)
