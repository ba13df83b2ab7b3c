#include <cmath>
#include <hdif/ros/mppi_inputs.hpp>

namespace hdif {
namespace glue {

std::string poseProblem(const geometry_msgs::PoseStamped& pose, const std::string& what) {
  if (!std::isfinite(pose.pose.position.x) || !std::isfinite(pose.pose.position.y))
    return what + " position is not finite";
  if (pose.header.frame_id.empty()) return what + " has an empty frame_id";
  return "";
}

bool goalKeepsWaypoints(const std::vector<geometry_msgs::PoseStamped>& held, const std::string& held_problem,
                        const geometry_msgs::PoseStamped& goal) {
  if (held.size() <= 1 || !held_problem.empty()) return false;
  const geometry_msgs::PoseStamped& last = held.back();
  return last.header.frame_id == goal.header.frame_id && std::abs(last.pose.position.x - goal.pose.position.x) < 1e-3 &&
         std::abs(last.pose.position.y - goal.pose.position.y) < 1e-3;
}

std::vector<geometry_msgs::PoseStamped> waypointPoses(const nav_msgs::Path& path, std::string* problem) {
  std::vector<geometry_msgs::PoseStamped> poses = path.poses;
  problem->clear();
  for (size_t i = 0; i < poses.size() && problem->empty(); ++i) {
    if (poses[i].header.frame_id.empty()) poses[i].header.frame_id = path.header.frame_id;
    *problem = poseProblem(poses[i], "waypoint " + std::to_string(i));
  }
  return poses;
}

std::string localMapSkewProblem(double age, double timeout) {
  const double skew = std::abs(age);
  if (skew > timeout) return "local map is " + std::to_string(skew) + " s apart from the costmap";
  return "";
}

std::string externalAgeProblem(double age, double timeout) {
  if (std::abs(age) > timeout)
    return "external costmap is " + std::to_string(age) + " s older than the costmap: ignored";
  return "";
}

std::string odomChildNote(const std::string& child_frame, const std::string& base_frame) {
  if (child_frame.empty() || child_frame == base_frame) return "";
  return "odometry child_frame_id '" + child_frame + "' is not ~base_frame '" + base_frame + "'";
}

double distanceToGo(const std::vector<Eigen::Vector2d>& waypoints, double x, double y) {
  double d = 0.0;
  for (size_t i = 0; i < waypoints.size(); ++i)
    d += (waypoints[i] - (i ? waypoints[i - 1] : Eigen::Vector2d(x, y))).norm();
  return d;
}

}  // namespace glue
}  // namespace hdif
