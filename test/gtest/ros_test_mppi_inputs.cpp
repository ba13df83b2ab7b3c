// The MPPI nodelet's input selection (include/hdif/ros/mppi_inputs.hpp): goal and waypoint
// messages, the time windows for the local map and the external costmap, the distance to go.
#include <gtest/gtest.h>

#include <cmath>
#include <hdif/ros/mppi_inputs.hpp>
#include <limits>
#include <string>
#include <vector>

namespace {

namespace glue = hdif::glue;

geometry_msgs::PoseStamped pose(double x, double y, const std::string& frame = "map") {
  geometry_msgs::PoseStamped p;
  p.header.frame_id = frame;
  p.pose.position.x = x;
  p.pose.position.y = y;
  p.pose.orientation.w = 1.0;
  return p;
}

TEST(MppiInputs, PoseProblems) {
  EXPECT_EQ(glue::poseProblem(pose(1, 2), "goal"), "");
  EXPECT_EQ(glue::poseProblem(pose(std::nan(""), 2), "goal"), "goal position is not finite");
  EXPECT_EQ(glue::poseProblem(pose(1, std::numeric_limits<double>::infinity()), "waypoint 2"),
            "waypoint 2 position is not finite");
  EXPECT_EQ(glue::poseProblem(pose(1, 2, ""), "goal"), "goal has an empty frame_id");
}

TEST(MppiInputs, AGoalAtTheRoutesEndKeepsTheWaypoints) {
  const std::vector<geometry_msgs::PoseStamped> route = {pose(1, 0), pose(5, 5)};
  EXPECT_TRUE(glue::goalKeepsWaypoints(route, "", pose(5.0005, 5)));
  EXPECT_FALSE(glue::goalKeepsWaypoints(route, "", pose(5.01, 5)));       // another destination
  EXPECT_FALSE(glue::goalKeepsWaypoints(route, "", pose(5, 5, "odom")));  // another frame
  EXPECT_FALSE(glue::goalKeepsWaypoints(route, "waypoint 1 has an empty frame_id", pose(5, 5)));
  EXPECT_FALSE(glue::goalKeepsWaypoints({pose(5, 5)}, "", pose(5, 5)));  // a single goal is replaced
  EXPECT_FALSE(glue::goalKeepsWaypoints({}, "", pose(5, 5)));
}

TEST(MppiInputs, WaypointPathsTakeThePathsFrame) {
  nav_msgs::Path path;
  path.header.frame_id = "map";
  path.poses = {pose(1, 0, ""), pose(2, 0, "odom")};
  std::string problem = "stale";
  std::vector<geometry_msgs::PoseStamped> poses = glue::waypointPoses(path, &problem);
  EXPECT_EQ(problem, "");
  ASSERT_EQ(poses.size(), 2u);
  EXPECT_EQ(poses[0].header.frame_id, "map");
  EXPECT_EQ(poses[1].header.frame_id, "odom");

  path.poses.push_back(pose(std::nan(""), 0, "map"));
  path.poses.push_back(pose(3, 0, ""));
  path.header.frame_id = "";
  glue::waypointPoses(path, &problem);
  EXPECT_EQ(problem, "waypoint 0 has an empty frame_id");  // the first problem only
  path.header.frame_id = "map";
  glue::waypointPoses(path, &problem);
  EXPECT_EQ(problem, "waypoint 2 position is not finite");

  path.poses.clear();
  EXPECT_TRUE(glue::waypointPoses(path, &problem).empty());
  EXPECT_EQ(problem, "");
}

TEST(MppiInputs, TimeWindowsForTheFusedInputs) {
  EXPECT_EQ(glue::localMapSkewProblem(0.5, 1.0), "");
  EXPECT_EQ(glue::localMapSkewProblem(-1.0, 1.0), "");
  EXPECT_EQ(glue::localMapSkewProblem(-1.5, 1.0), "local map is 1.500000 s apart from the costmap");
  EXPECT_EQ(glue::externalAgeProblem(2.0, 2.0), "");
  EXPECT_EQ(glue::externalAgeProblem(2.5, 2.0), "external costmap is 2.500000 s older than the costmap: ignored");
  EXPECT_EQ(glue::externalAgeProblem(-2.5, 2.0), "external costmap is -2.500000 s older than the costmap: ignored");
  EXPECT_EQ(glue::localMapSkewProblem(std::nan(""), 1.0), "");  // NaN compares false: used, as before
}

TEST(MppiInputs, OdometryChildFrameNote) {
  EXPECT_EQ(glue::odomChildNote("base_link", "base_link"), "");
  EXPECT_EQ(glue::odomChildNote("", "base_link"), "");  // no child frame given: nothing to say
  EXPECT_EQ(glue::odomChildNote("imu_link", "base_link"),
            "odometry child_frame_id 'imu_link' is not ~base_frame 'base_link'");
}

TEST(MppiInputs, DistanceToGo) {
  EXPECT_DOUBLE_EQ(glue::distanceToGo({}, 1, 1), 0.0);
  EXPECT_DOUBLE_EQ(glue::distanceToGo({{3, 4}}, 0, 0), 5.0);
  EXPECT_DOUBLE_EQ(glue::distanceToGo({{3, 4}, {3, 10}}, 0, 0), 11.0);
}

}  // namespace
