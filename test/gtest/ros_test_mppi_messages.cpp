// The MPPI nodelet's outgoing messages (include/hdif/ros/mppi_messages.hpp): plan, rollout
// markers, the watchdog's diagnostic and the fused costmap's layer list.
#include <gtest/gtest.h>

#include <cmath>
#include <hdif/ros/mppi_messages.hpp>
#include <memory>
#include <string>
#include <vector>

namespace {

namespace glue = hdif::glue;
using hdif::VehicleState;

VehicleState at(double x, double y, double theta = 0.0) {
  VehicleState s;
  s.x = x;
  s.y = y;
  s.theta = theta;
  return s;
}

TEST(MppiMessages, YawQuaternionAndPlan) {
  const geometry_msgs::Quaternion q = glue::yawQuaternion(M_PI / 2);
  EXPECT_NEAR(q.z, std::sqrt(0.5), 1e-12);
  EXPECT_NEAR(q.w, std::sqrt(0.5), 1e-12);
  EXPECT_DOUBLE_EQ(q.x, 0.0);

  const ros::Time stamp(12, 500);
  const nav_msgs::Path path = glue::planPath({at(0, 0), at(1, 2, M_PI)}, "odom", stamp);
  EXPECT_EQ(path.header.frame_id, "odom");
  EXPECT_EQ(path.header.stamp, stamp);
  ASSERT_EQ(path.poses.size(), 2u);
  EXPECT_EQ(path.poses[1].header.frame_id, "odom");
  EXPECT_EQ(path.poses[1].header.stamp, stamp);
  EXPECT_DOUBLE_EQ(path.poses[1].pose.position.x, 1.0);
  EXPECT_DOUBLE_EQ(path.poses[1].pose.position.y, 2.0);
  EXPECT_NEAR(path.poses[1].pose.orientation.z, 1.0, 1e-12);
  EXPECT_TRUE(glue::planPath({}, "odom", stamp).poses.empty());
}

TEST(MppiMessages, ShownRolloutsSpreadOverTheSamples) {
  EXPECT_EQ(glue::shownRollouts(4, 16), (std::vector<int>{0, 4, 8, 12}));
  EXPECT_EQ(glue::shownRollouts(16, 3), (std::vector<int>{0, 1, 2}));  // at most K
  EXPECT_TRUE(glue::shownRollouts(0, 16).empty());
  EXPECT_EQ(glue::shownRollouts(3, 1000).back(), 666);
}

TEST(MppiMessages, RolloutMarkersColourTheBlockedOnes) {
  // A 1 m block of lethal cells at x in [2, 3).
  hdif::GridGeometry g;
  g.resolution = 0.5;
  g.rows = g.cols = 20;
  g.center = {2.5, 0.0};
  g.frame_id = "odom";
  hdif::Grid fused(g);
  fused.add("fused", 0.1f);
  hdif::Grid::Layer& lethal = fused.add("lethal", 0.0f);
  for (int c = 0; c < g.cols; ++c)
    for (int r = 0; r < g.rows; ++r) {
      const double x = fused.position(r, c).x();
      if (x > 2.0 && x < 3.0) lethal(r, c) = 1.0f;
    }
  const auto volume = hdif::CostVolume::fromFused(fused, 0.5f, false);
  const std::vector<std::vector<VehicleState>> rollouts = {{at(0, 0), at(1, 0)}, {at(0, 0), at(2.5, 0)}};
  const ros::Time stamp(3, 0);
  visualization_msgs::MarkerArray m = glue::rolloutMarkers(rollouts, volume.get(), "odom", stamp, 2.0);
  ASSERT_EQ(m.markers.size(), 2u);
  const visualization_msgs::Marker& free = m.markers[0];
  const visualization_msgs::Marker& blocked = m.markers[1];
  EXPECT_EQ(free.ns, "rollouts");
  EXPECT_EQ(free.id, 0);
  EXPECT_EQ(blocked.id, 1);
  EXPECT_EQ(free.type, visualization_msgs::Marker::LINE_STRIP);
  EXPECT_EQ(free.header.frame_id, "odom");
  EXPECT_EQ(free.header.stamp, stamp);
  EXPECT_EQ(free.lifetime, ros::Duration(1.0));  // two snapshot periods at 2 Hz
  ASSERT_EQ(blocked.points.size(), 2u);
  EXPECT_DOUBLE_EQ(blocked.points[1].x, 2.5);
  EXPECT_FLOAT_EQ(free.color.g, 0.8f);  // green
  EXPECT_FLOAT_EQ(free.color.r, 0.1f);
  EXPECT_FLOAT_EQ(blocked.color.r, 1.0f);  // red
  EXPECT_FLOAT_EQ(blocked.color.g, 0.1f);
  EXPECT_FLOAT_EQ(free.color.a, 1.0f);  // the nominal, brighter
  EXPECT_FLOAT_EQ(blocked.color.a, 0.5f);
  // Without a volume nothing is blocked; without a rate the markers live 1 s.
  m = glue::rolloutMarkers(rollouts, nullptr, "odom", stamp, 0.0);
  EXPECT_FLOAT_EQ(m.markers[1].color.g, 0.8f);
  EXPECT_EQ(m.markers[1].lifetime, ros::Duration(1.0));
  EXPECT_EQ(glue::rolloutMarkers(rollouts, nullptr, "odom", stamp, 0.5).markers[0].lifetime, ros::Duration(4.0));
}

TEST(MppiMessages, WatchdogDiagnostic) {
  const diagnostic_msgs::DiagnosticArray a =
      glue::watchdogDiagnostic("/mppi", "base_link", "costmap is 1.00 s old", ros::Time(7, 0));
  EXPECT_EQ(a.header.stamp, ros::Time(7, 0));
  ASSERT_EQ(a.status.size(), 1u);
  EXPECT_EQ(a.status[0].level, diagnostic_msgs::DiagnosticStatus::ERROR);
  EXPECT_EQ(a.status[0].name, "mppi: MPPI controller");
  EXPECT_EQ(a.status[0].hardware_id, "base_link");
  EXPECT_EQ(a.status[0].message, "stopped by the watchdog during a solve: costmap is 1.00 s old");
}

TEST(MppiMessages, FusedLayersToPublish) {
  hdif::GridGeometry g;
  g.resolution = 1.0;
  g.rows = g.cols = 2;
  hdif::Grid fused(g);
  for (const char* name : {"fused_v2.0", "fused", "lethal", "fused_v0.5", "learned"}) fused.add(name, 0.0f);
  EXPECT_EQ(glue::fusedLayersToPublish(fused, false), (std::vector<std::string>{"learned", "lethal", "fused"}));
  EXPECT_EQ(glue::fusedLayersToPublish(fused, true),
            (std::vector<std::string>{"learned", "lethal", "fused", "fused_v2.0", "fused_v0.5"}));
  fused.add("external", 0.0f);
  EXPECT_EQ(glue::fusedLayersToPublish(fused, false).size(), 4u);
}

}  // namespace
