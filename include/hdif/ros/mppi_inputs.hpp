// The MPPI nodelet's input selection, without ROS: which goal messages replace the goal held, which
// local map and external costmap a costmap is fused with, and how far the remaining waypoints
// reach. The nodelet holds the messages and the locks; the rules live here so gtests pin them.
#pragma once

#include <geometry_msgs/PoseStamped.h>
#include <nav_msgs/Path.h>

#include <Eigen/Core>
#include <string>
#include <vector>

namespace hdif {
namespace glue {

// Why a goal pose cannot be driven to ("" when it can): a non-finite position or an empty frame.
// `what` names it in the message ("goal", "waypoint 3").
std::string poseProblem(const geometry_msgs::PoseStamped& pose, const std::string& what);

// A goal equal (within 1 mm, same frame) to the final pose of the waypoint list held is the same
// destination (a route publisher that latches both): the waypoints are kept, whichever came last.
bool goalKeepsWaypoints(const std::vector<geometry_msgs::PoseStamped>& held, const std::string& held_problem,
                        const geometry_msgs::PoseStamped& goal);

// The poses of a waypoint path, each without a frame given the path's; `problem` is the first
// waypoint's problem ("" when all are usable). An empty path is an empty list (cancels the goal).
std::vector<geometry_msgs::PoseStamped> waypointPoses(const nav_msgs::Path& path, std::string* problem);

// Why the local map held is not fused with a costmap ("" when it is): stamped more than `timeout`
// apart from it. `age`: the costmap's stamp minus the other message's, in seconds (the nodelet
// subtracts the ros::Time stamps exactly, then converts).
std::string localMapSkewProblem(double age, double timeout);
// Why the external costmap held is not fused with a costmap ("" when it is): stamped more than
// `timeout` apart from it (either way).
std::string externalAgeProblem(double age, double timeout);

// The odometry pose is used as the pose of ~base_frame: another (non-empty) child frame is said
// so in the diagnostics, not hidden ("" when it matches). Both ids already normalised.
std::string odomChildNote(const std::string& child_frame, const std::string& base_frame);

// The length of the path from (x, y) through the waypoints in order.
double distanceToGo(const std::vector<Eigen::Vector2d>& waypoints, double x, double y);

}  // namespace glue
}  // namespace hdif
