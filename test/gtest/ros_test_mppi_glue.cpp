// The MPPI nodelet's glue (include/hdif/ros/mppi_glue.hpp): message checks, steering estimate,
// staleness, the costmap pipeline's layer rules and the command conversions, without a ROS master.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <hdif/ros/grid_map_conversions.hpp>
#include <hdif/ros/mppi_glue.hpp>
#include <limits>
#include <string>
#include <utility>
#include <vector>

namespace {

using hdif::Grid;
using hdif::GridGeometry;
using hdif::MessageFormatError;
namespace glue = hdif::glue;

const float kNaN = std::numeric_limits<float>::quiet_NaN();

geometry_msgs::Quaternion quat(double x, double y, double z, double w) {
  geometry_msgs::Quaternion q;
  q.x = x;
  q.y = y;
  q.z = z;
  q.w = w;
  return q;
}

// 40 x 30 cells at 0.25 m centred (5, -2) in "odom": a non-square, off-origin map.
GridGeometry geometry(double res = 0.25, int rows = 40, int cols = 30) {
  GridGeometry g;
  g.resolution = res;
  g.rows = rows;
  g.cols = cols;
  g.center = {5.0, -2.0};
  g.frame_id = "odom";
  return g;
}

Grid learnedCostmap(float cost = 0.2f) {
  Grid grid(geometry());
  grid.add("cost", cost);
  grid.add("unknown", 0.0f);
  return grid;
}

// Flat ground at 0 with a 0.5 x 0.5 m block of height 1 m centred at (6, -2).
void addHeights(Grid& grid) {
  grid.add("height_min", 0.0f);
  Grid::Layer& hmax = grid.add("height_max", 0.05f);
  for (int c = 0; c < grid.cols(); ++c)
    for (int r = 0; r < grid.rows(); ++r) {
      const Eigen::Vector2d p = grid.position(r, c);
      if (std::abs(p.x() - 6.0) < 0.25 && std::abs(p.y() + 2.0) < 0.25) hmax(r, c) = 1.0f;
    }
}

glue::CostmapPipelineConfig config() {
  glue::CostmapPipelineConfig c;
  c.lethal.height_threshold = 0.5;
  c.lethal.inflation_radius = 0.5;
  c.lethal.ground_window = 1.0;
  return c;
}

TEST(MppiGlue, YawOfQuaternion) {
  EXPECT_DOUBLE_EQ(glue::yawOf(quat(0, 0, 0, 1)), 0.0);
  EXPECT_NEAR(glue::yawOf(quat(0, 0, std::sin(0.6), std::cos(0.6))), 1.2, 1e-12);
  // Any norm: a scaled quaternion is the same rotation.
  EXPECT_NEAR(glue::yawOf(quat(0, 0, 3 * std::sin(-0.4), 3 * std::cos(-0.4))), -0.8, 1e-12);
  EXPECT_TRUE(std::isnan(glue::yawOf(quat(0, 0, 0, 0))));  // an uninitialised message
  EXPECT_TRUE(std::isnan(glue::yawOf(quat(0, 0, NAN, 1))));
}

TEST(MppiGlue, FrameIdsAndGoalDistances) {
  EXPECT_EQ(glue::normalizeFrameId("/lidar"), "lidar");
  EXPECT_EQ(glue::normalizeFrameId("//a/b"), "a/b");
  EXPECT_EQ(glue::normalizeFrameId("odom"), "odom");
  EXPECT_EQ(glue::normalizeFrameId("/"), "");
  EXPECT_EQ(glue::normalizeFrameId(""), "");
  EXPECT_TRUE(glue::quaternionNormalised(quat(0, 0, 0.8, 0.8)));
  EXPECT_FALSE(glue::quaternionNormalised(quat(0, 0, 0, 1)));
  EXPECT_FALSE(glue::quaternionNormalised(quat(0, 0, 0, 0)));  // invalid, not "normalised"
  EXPECT_EQ(glue::waypointProblem({{10.0, 5.0}, {1e5, 0.0}}, 0.0, 0.0), "");
  const std::string far = glue::waypointProblem({{1e300, 0.0}}, 0.0, 0.0);
  EXPECT_NE(far.find("not a reachable goal"), std::string::npos) << far;
  EXPECT_NE(glue::waypointProblem({{1.0, 1.0}, {2e6, 0.0}}, 0.0, 0.0).find("waypoint 1"), std::string::npos);
}

TEST(MppiGlue, StaleReason) {
  EXPECT_EQ(glue::staleReason("costmap", true, 10.0, 10.2, 0.3), "");
  EXPECT_EQ(glue::staleReason("costmap", false, 0.0, 10.0, 0.3), "no costmap received yet");
  const std::string old = glue::staleReason("costmap", true, 10.0, 10.45, 0.3);
  EXPECT_NE(old.find("costmap is 0.45 s old"), std::string::npos) << old;
  EXPECT_NE(old.find("timeout 0.30 s"), std::string::npos) << old;
  const std::string future = glue::staleReason("odometry", true, 12.0, 10.0, 0.3);
  EXPECT_NE(future.find("2.00 s in the future"), std::string::npos) << future;
  EXPECT_NE(glue::staleReason("odometry", true, NAN, 10.0, 0.3).find("not finite"), std::string::npos);
}

TEST(MppiGlue, OdometryProblems) {
  nav_msgs::Odometry odom;
  odom.pose.pose.orientation.w = 1.0;
  EXPECT_EQ(glue::odometryProblem(odom), "");
  nav_msgs::Odometry bad = odom;
  bad.pose.pose.position.x = NAN;
  EXPECT_NE(glue::odometryProblem(bad).find("position"), std::string::npos);
  bad = odom;
  bad.pose.pose.orientation.w = 0.0;
  EXPECT_NE(glue::odometryProblem(bad).find("quaternion"), std::string::npos);
  bad = odom;
  bad.twist.twist.linear.x = std::numeric_limits<double>::infinity();
  EXPECT_NE(glue::odometryProblem(bad).find("twist"), std::string::npos);
}

TEST(MppiGlue, SteeringEstimate) {
  hdif::BicycleParams v;
  v.wheelbase = 2.0;
  v.delta_max = 0.5;
  // Fast enough: from the yaw rate, theta' = v tan(delta) / L.
  const double delta = 0.3;
  const double yaw_rate = 4.0 * std::tan(delta) / 2.0;
  EXPECT_NEAR(glue::estimateSteering(4.0, yaw_rate, v, -0.1, 0.5), delta, 1e-12);
  // Too slow, or a non-finite yaw rate: the actuator model's estimate.
  EXPECT_DOUBLE_EQ(glue::estimateSteering(0.2, yaw_rate, v, -0.1, 0.5), -0.1);
  EXPECT_DOUBLE_EQ(glue::estimateSteering(4.0, NAN, v, -0.1, 0.5), -0.1);
  // Clamped to the steering limit either way.
  EXPECT_DOUBLE_EQ(glue::estimateSteering(4.0, 100.0, v, 0.0, 0.5), 0.5);
  EXPECT_DOUBLE_EQ(glue::estimateSteering(0.0, 0.0, v, -2.0, 0.5), -0.5);
}

TEST(MppiGlue, LagSteeringIsTheExactFirstOrderLag) {
  // delta(t) = d_des + (d0 - d_des) e^{-K t}
  EXPECT_NEAR(glue::lagSteering(0.0, 0.4, 4.0, 0.25, 0.5), 0.4 * (1.0 - std::exp(-1.0)), 1e-12);
  EXPECT_DOUBLE_EQ(glue::lagSteering(0.1, 0.4, 4.0, 0.0, 0.5), 0.1);
  EXPECT_DOUBLE_EQ(glue::lagSteering(0.1, 0.4, 4.0, NAN, 0.5), 0.1);
  EXPECT_DOUBLE_EQ(glue::lagSteering(0.0, 2.0, 4.0, 10.0, 0.5), 0.5);
}

TEST(MppiGlue, OccupancyGridMessage) {
  nav_msgs::OccupancyGrid msg;
  msg.info.resolution = 0.5;
  msg.info.width = 4;
  msg.info.height = 2;
  msg.data = {0, 10, 20, 30, 40, 50, 60, -1};
  const glue::Pose2D origin{1.0, 2.0, 0.0};
  const hdif::OccupancyGrid grid = glue::occupancyFromMessage(msg, origin);
  EXPECT_EQ(grid.valueAt(1.0 + 0.25 + 1.0, 2.0 + 0.25), 20);  // i = 2, j = 0
  EXPECT_EQ(grid.valueAt(1.0 + 0.25, 2.0 + 0.75), 40);        // i = 0, j = 1
  EXPECT_EQ(grid.valueAt(0.9, 2.1), -1);                      // outside

  nav_msgs::OccupancyGrid short_data = msg;
  short_data.data.pop_back();
  EXPECT_THROW(glue::occupancyFromMessage(short_data, origin), MessageFormatError);
  nav_msgs::OccupancyGrid bad_value = msg;
  bad_value.data[3] = 101;
  try {
    glue::occupancyFromMessage(bad_value, origin);
    FAIL() << "value 101 accepted";
  } catch (const MessageFormatError& e) {
    EXPECT_NE(std::string(e.what()).find("101"), std::string::npos) << e.what();
  }
  EXPECT_THROW(glue::occupancyFromMessage(msg, glue::Pose2D{NAN, 0.0, 0.0}), MessageFormatError);
}

TEST(MppiGlue, LearnedOnlyCostmap) {
  Grid costmap = learnedCostmap(0.2f);
  costmap.at("cost")(3, 4) = 0.7f;
  const glue::FusedCostmap fused = glue::fuseCostmap(costmap, nullptr, nullptr, config());
  EXPECT_EQ(fused.lethal_from, "");
  EXPECT_NE(fused.note.find("no local map"), std::string::npos) << fused.note;
  ASSERT_TRUE(fused.grid.has("learned"));
  EXPECT_FLOAT_EQ(fused.grid.at("learned")(3, 4), 0.7f);
  EXPECT_FLOAT_EQ(fused.grid.at("fused")(3, 4), 0.7f);
  const Eigen::Vector2d p = costmap.position(3, 4);
  EXPECT_NEAR(fused.volume->costAt(p.x(), p.y(), 2.0), 0.7, 1e-6);
  EXPECT_FALSE(fused.volume->lethalAt(p.x(), p.y()));
}

TEST(MppiGlue, LethalFromCostmapHeights) {
  Grid costmap = learnedCostmap();
  addHeights(costmap);
  const glue::FusedCostmap fused = glue::fuseCostmap(costmap, nullptr, nullptr, config());
  EXPECT_EQ(fused.lethal_from, "costmap");
  EXPECT_TRUE(fused.volume->lethalAt(6.0, -2.0));
  EXPECT_TRUE(fused.volume->lethalAt(6.0, -2.45));  // inside the 0.5 m inflation
  EXPECT_FALSE(fused.volume->lethalAt(6.0, -3.2));  // beyond it
  EXPECT_FALSE(fused.volume->lethalAt(3.0, -2.0));
}

TEST(MppiGlue, LethalFromLocalMapOfAnotherGeometry) {
  Grid costmap = learnedCostmap();
  // A finer local map over a different extent, same frame.
  GridGeometry lg = geometry(0.1, 60, 60);
  lg.center = {6.0, -2.0};
  Grid local(lg);
  addHeights(local);
  glue::FusedCostmap fused = glue::fuseCostmap(costmap, &local, nullptr, config());
  EXPECT_EQ(fused.lethal_from, "local_map");
  EXPECT_TRUE(fused.volume->lethalAt(6.0, -2.0));
  EXPECT_FALSE(fused.volume->lethalAt(6.0, -3.2));
  // Costmap cells outside the local map have unknown height (NaN), not "free".
  int r, c;
  ASSERT_TRUE(costmap.index(1.0, -2.0, r, c));
  EXPECT_TRUE(std::isnan(fused.grid.at("lethal")(r, c)));

  // A local map in another frame is not used, and the note says why.
  local.geometry().frame_id = "map";
  fused = glue::fuseCostmap(costmap, &local, nullptr, config());
  EXPECT_EQ(fused.lethal_from, "");
  EXPECT_NE(fused.note.find("frame 'map'"), std::string::npos) << fused.note;

  // lethal_source costmap ignores the local map.
  local.geometry().frame_id = "odom";
  glue::CostmapPipelineConfig only_costmap = config();
  only_costmap.lethal_source = glue::LethalSource::kCostmap;
  fused = glue::fuseCostmap(costmap, &local, nullptr, only_costmap);
  EXPECT_EQ(fused.lethal_from, "");
}

TEST(MppiGlue, UnknownMaskGetsThePlannersUnknownCost) {
  Grid costmap = learnedCostmap(0.2f);
  costmap.at("cost")(5, 6) = 0.5f;     // the producer's fill value ...
  costmap.at("unknown")(5, 6) = 1.0f;  // ... flagged unknown
  glue::CostmapPipelineConfig c = config();
  c.fusion.unknown_cost = 0.8;
  const glue::FusedCostmap fused = glue::fuseCostmap(costmap, nullptr, nullptr, c);
  EXPECT_FLOAT_EQ(fused.grid.at("fused")(5, 6), 0.8f);
  EXPECT_FLOAT_EQ(fused.grid.at("fused")(5, 7), 0.2f);
  // With scale_unknown the mask, the fused map and the planner's outside-the-map cost all get the
  // scaled unknown cost.
  c.fusion.learned_weight = 10.0;
  c.fusion.scale_unknown = true;
  const glue::FusedCostmap scaled = glue::fuseCostmap(costmap, nullptr, nullptr, c);
  EXPECT_FLOAT_EQ(scaled.grid.at("fused")(5, 6), 8.0f);
  EXPECT_FLOAT_EQ(scaled.grid.at("fused")(5, 7), 2.0f);
  EXPECT_FLOAT_EQ(scaled.volume->unknownCost(), 8.0f);
}

// The optional `confidence` layer: with min_confidence > 0, cells below it (or NaN) are unknown
// to the fusion's unknown model; min_confidence 0 or a costmap without the layer changes nothing.
TEST(MppiGlue, LowConfidenceCellsAreUnknown) {
  Grid costmap = learnedCostmap(0.2f);
  Grid::Layer& confidence = costmap.add("confidence", 1.0f);
  costmap.at("cost")(5, 6) = 0.9f;  // filled from neighbours, weakly
  confidence(5, 6) = 0.3f;
  costmap.at("cost")(5, 8) = 0.9f;  // nothing there
  confidence(5, 8) = kNaN;
  costmap.at("cost")(5, 10) = 0.9f;  // confident enough
  confidence(5, 10) = 0.7f;
  glue::CostmapPipelineConfig c = config();
  c.fusion.unknown_cost = 0.8;
  const glue::FusedCostmap ignored = glue::fuseCostmap(costmap, nullptr, nullptr, c);  // min_confidence 0
  EXPECT_FLOAT_EQ(ignored.grid.at("fused")(5, 6), 0.9f);
  EXPECT_FLOAT_EQ(ignored.grid.at("fused")(5, 8), 0.9f);
  c.min_confidence = 0.5;
  const glue::FusedCostmap constant = glue::fuseCostmap(costmap, nullptr, nullptr, c);
  EXPECT_FLOAT_EQ(constant.grid.at("fused")(5, 6), 0.8f);  // the constant model's unknown cost
  EXPECT_FLOAT_EQ(constant.grid.at("fused")(5, 8), 0.8f);
  EXPECT_FLOAT_EQ(constant.grid.at("fused")(5, 10), 0.9f);
  EXPECT_FLOAT_EQ(constant.grid.at("fused")(5, 7), 0.2f);
  c.fusion.unknown_model = hdif::UnknownModel::kExpected;
  c.fusion.unknown_radius = 0.25;  // one cell: the neighbours at 0.2
  const glue::FusedCostmap expected = glue::fuseCostmap(costmap, nullptr, nullptr, c);
  EXPECT_NEAR(expected.grid.at("fused")(5, 6), 0.2, 1e-6);
  EXPECT_NEAR(expected.grid.at("fused")(5, 8), 0.2, 1e-6);
  EXPECT_FLOAT_EQ(expected.grid.at("fused")(5, 10), 0.9f);
  EXPECT_TRUE(expected.volume->outsideBySpeed());
  // Without the layer the same settings leave the costmap as it is.
  Grid plain = learnedCostmap(0.2f);
  plain.at("cost")(5, 6) = 0.9f;
  const glue::FusedCostmap without = glue::fuseCostmap(plain, nullptr, nullptr, c);
  EXPECT_FLOAT_EQ(without.grid.at("fused")(5, 6), 0.9f);
  c.min_confidence = 1.5;
  EXPECT_THROW(glue::fuseCostmap(costmap, nullptr, nullptr, c), std::invalid_argument);
}

// The optional `uncertainty` layer: with fusion.uncertainty_unknown_above > 0, cells above it (or
// not finite) are unknown to the fusion's unknown model, counted, the non-finite ones apart; off
// or a costmap without the layer changes nothing and counts nothing.
TEST(MppiGlue, HighUncertaintyCellsAreUnknownAndCounted) {
  Grid costmap = learnedCostmap(0.2f);
  Grid::Layer& uncertainty = costmap.add("uncertainty", 0.001f);
  costmap.at("cost")(5, 6) = 0.9f;  // the heads disagree
  uncertainty(5, 6) = 0.02f;
  costmap.at("cost")(5, 8) = 0.9f;  // a producer that could not say
  uncertainty(5, 8) = kNaN;
  costmap.at("cost")(5, 10) = 0.9f;  // exactly at the threshold: trusted
  uncertainty(5, 10) = 0.005f;
  glue::CostmapPipelineConfig c = config();
  c.fusion.unknown_cost = 0.8;
  const glue::FusedCostmap off = glue::fuseCostmap(costmap, nullptr, nullptr, c);
  EXPECT_FLOAT_EQ(off.grid.at("fused")(5, 6), 0.9f);
  EXPECT_FLOAT_EQ(off.grid.at("fused")(5, 8), 0.9f);
  EXPECT_EQ(off.uncertain_cells, 0);
  EXPECT_EQ(off.uncertainty_nonfinite_cells, 0);
  c.fusion.uncertainty_unknown_above = static_cast<double>(0.005f);
  const glue::FusedCostmap constant = glue::fuseCostmap(costmap, nullptr, nullptr, c);
  EXPECT_FLOAT_EQ(constant.grid.at("fused")(5, 6), 0.8f);  // the constant model's unknown cost
  EXPECT_FLOAT_EQ(constant.grid.at("fused")(5, 8), 0.8f);
  EXPECT_FLOAT_EQ(constant.grid.at("fused")(5, 10), 0.9f);
  EXPECT_FLOAT_EQ(constant.grid.at("fused")(5, 7), 0.2f);
  EXPECT_EQ(constant.uncertain_cells, 2);
  EXPECT_EQ(constant.uncertainty_nonfinite_cells, 1);
  c.fusion.unknown_model = hdif::UnknownModel::kExpected;
  c.fusion.unknown_radius = 0.25;  // one cell: the neighbours at 0.2
  const glue::FusedCostmap expected = glue::fuseCostmap(costmap, nullptr, nullptr, c);
  EXPECT_NEAR(expected.grid.at("fused")(5, 6), 0.2, 1e-6);
  EXPECT_NEAR(expected.grid.at("fused")(5, 8), 0.2, 1e-6);
  EXPECT_FLOAT_EQ(expected.grid.at("fused")(5, 10), 0.9f);
  // Without the layer the same settings leave the costmap as it is.
  Grid plain = learnedCostmap(0.2f);
  plain.at("cost")(5, 6) = 0.9f;
  const glue::FusedCostmap without = glue::fuseCostmap(plain, nullptr, nullptr, c);
  EXPECT_FLOAT_EQ(without.grid.at("fused")(5, 6), 0.9f);
  EXPECT_EQ(without.uncertain_cells, 0);
  c.fusion.uncertainty_unknown_above = std::numeric_limits<double>::infinity();
  EXPECT_THROW(glue::fuseCostmap(costmap, nullptr, nullptr, c), std::invalid_argument);
}

// An `uncertainty` layer the message's own dims disagree with is a malformed costmap, refused
// with the layer named, as any other layer is (the nodelet reports "costmap rejected: ...").
TEST(MppiGlue, UncertaintyLayerOfTheWrongSizeIsNamed) {
  Grid costmap = learnedCostmap(0.2f);
  costmap.add("uncertainty", 0.001f);
  hdif::GridMap msg;
  hdif::toMessage(costmap, msg);
  const size_t k = std::find(msg.layers.begin(), msg.layers.end(), "uncertainty") - msg.layers.begin();
  ASSERT_LT(k, msg.layers.size());
  msg.data[k].layout.dim[1].size -= 1;
  msg.data[k].data.resize(msg.data[k].data.size() - costmap.cols());
  try {
    hdif::fromMessage(msg);
    ADD_FAILURE() << "a short uncertainty layer was accepted";
  } catch (const MessageFormatError& e) {
    EXPECT_NE(std::string(e.what()).find("'uncertainty'"), std::string::npos) << e.what();
  }
}

// The expected model through the pipeline: the producer's `unknown` mask and NaN are unknown, and
// beyond the map the planner charges the known ground's mean instead of unknown_cost.
TEST(MppiGlue, ExpectedUnknownModelFillsMaskedAndOutsideCells) {
  Grid costmap = learnedCostmap(0.2f);
  for (int c = 20; c < 30; ++c)
    for (int r = 0; r < 40; ++r) {
      costmap.at("cost")(r, c) = 0.5f;     // the producer's fill ...
      costmap.at("unknown")(r, c) = 1.0f;  // ... flagged unknown
    }
  costmap.at("cost")(3, 3) = kNaN;
  glue::CostmapPipelineConfig c = config();
  c.fusion.unknown_model = hdif::UnknownModel::kExpected;
  c.fusion.unknown_margin = 0.05;
  c.fusion.learned_weight = 10.0;
  c.fusion.scale_unknown = true;
  const glue::FusedCostmap fused = glue::fuseCostmap(costmap, nullptr, nullptr, c);
  EXPECT_NEAR(fused.grid.at("fused")(10, 25), 10 * (0.2 + 0.05), 1e-5);
  EXPECT_NEAR(fused.grid.at("fused")(3, 3), 10 * (0.2 + 0.05), 1e-5);
  EXPECT_NEAR(fused.grid.at("fused")(10, 5), 10 * 0.2, 1e-5);
  EXPECT_NEAR(fused.volume->costAt(50.0, -2.0, 1.0), 10 * (0.2 + 0.05), 1e-5);
}

TEST(MppiGlue, InfiniteLearnedCostIsLethalNaNIsUnknown) {
  Grid costmap = learnedCostmap(0.2f);
  const float inf = std::numeric_limits<float>::infinity();
  costmap.at("cost")(3, 4) = inf;
  costmap.at("cost")(5, 6) = -inf;
  costmap.at("cost")(7, 8) = kNaN;
  glue::FusedCostmap fused = glue::fuseCostmap(costmap, nullptr, nullptr, config());
  EXPECT_EQ(fused.infinite_cells, 2);
  EXPECT_EQ(fused.lethal_from, "");  // no height layer: the diagnostics still say so
  for (const auto& rc : {std::make_pair(3, 4), std::make_pair(5, 6)}) {
    const Eigen::Vector2d p = costmap.position(rc.first, rc.second);
    EXPECT_TRUE(fused.volume->lethalAt(p.x(), p.y())) << rc.first << ", " << rc.second;
  }
  const Eigen::Vector2d q = costmap.position(7, 8);
  EXPECT_FALSE(fused.volume->lethalAt(q.x(), q.y()));
  EXPECT_NEAR(fused.volume->costAt(q.x(), q.y(), 2.0), 0.5, 1e-6);  // the unknown cost
  const Eigen::Vector2d free = costmap.position(10, 10);
  EXPECT_FALSE(fused.volume->lethalAt(free.x(), free.y()));

  // With a height layer too: both the block and the infinite cell are lethal.
  addHeights(costmap);
  fused = glue::fuseCostmap(costmap, nullptr, nullptr, config());
  EXPECT_EQ(fused.lethal_from, "costmap");
  EXPECT_TRUE(fused.volume->lethalAt(6.0, -2.0));
  const Eigen::Vector2d p = costmap.position(3, 4);
  EXPECT_TRUE(fused.volume->lethalAt(p.x(), p.y()));

  // An infinity in one speed layer makes the cell lethal at every speed.
  Grid speeds(geometry());
  speeds.add("cost_v2.0", 0.2f);
  speeds.add("cost_v6.0", 0.3f);
  speeds.at("cost_v6.0")(3, 4) = inf;
  glue::CostmapPipelineConfig c = config();
  c.fusion.use_speed_layers = true;
  fused = glue::fuseCostmap(speeds, nullptr, nullptr, c);
  EXPECT_EQ(fused.infinite_cells, 1);
  EXPECT_TRUE(fused.volume->lethalAt(p.x(), p.y()));
}

TEST(MppiGlue, SpeedLayersAreInterpolated) {
  Grid costmap(geometry());
  costmap.add("cost_v1.0", 0.1f);
  costmap.add("cost_v5.0", 0.9f);
  const glue::FusedCostmap fused = glue::fuseCostmap(costmap, nullptr, nullptr, config());
  EXPECT_TRUE(fused.grid.has("fused_v1.0"));
  EXPECT_TRUE(fused.grid.has("fused_v5.0"));
  EXPECT_FLOAT_EQ(fused.grid.at("learned")(0, 0), 0.1f);  // the slowest when there is no "cost"
  EXPECT_NEAR(fused.volume->costAt(5.0, -2.0, 3.0), 0.5, 1e-6);
  EXPECT_NEAR(fused.volume->costAt(5.0, -2.0, 9.0), 0.9, 1e-6);
}

TEST(MppiGlue, BadCostmapsAreRejectedWithAReason) {
  auto expectRejected = [](const Grid& costmap, const glue::CostmapPipelineConfig& c, const std::string& needle) {
    try {
      glue::fuseCostmap(costmap, nullptr, nullptr, c);
      ADD_FAILURE() << "accepted a costmap that should fail with '" << needle << "'";
    } catch (const MessageFormatError& e) {
      EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
    }
  };
  Grid missing(geometry());
  missing.add("unknown", 0.0f);
  missing.add("elevation", 0.0f);
  expectRejected(missing, config(), "no learned cost layer");

  Grid all_nan = learnedCostmap();
  all_nan.at("cost").setConstant(kNaN);
  expectRejected(all_nan, config(), "'cost' has no finite cell");

  Grid bad_speed = learnedCostmap();
  bad_speed.add("cost_vfast", 0.1f);
  expectRejected(bad_speed, config(), "cost_vfast");

  Grid tiny(geometry(0.25, 1, 5));
  tiny.add("cost", 0.1f);
  expectRejected(tiny, config(), "at least 2 x 2");

  glue::CostmapPipelineConfig baseline = config();
  baseline.fusion.use_learned = false;
  expectRejected(learnedCostmap(), baseline, "baseline mode");

  // Partial NaN is just unknown, not an error.
  Grid some_nan = learnedCostmap(0.2f);
  some_nan.at("cost")(1, 1) = kNaN;
  const glue::FusedCostmap fused = glue::fuseCostmap(some_nan, nullptr, nullptr, config());
  EXPECT_FLOAT_EQ(fused.grid.at("fused")(1, 1), 0.5f);
}

TEST(MppiGlue, BaselineIgnoresTheLearnedCost) {
  Grid costmap = learnedCostmap(0.9f);
  addHeights(costmap);
  glue::CostmapPipelineConfig baseline = config();
  baseline.fusion.use_learned = false;
  const glue::FusedCostmap fused = glue::fuseCostmap(costmap, nullptr, nullptr, baseline);
  int r, c;
  ASSERT_TRUE(costmap.index(3.0, -2.0, r, c));
  EXPECT_FLOAT_EQ(fused.grid.at("fused")(r, c), 0.0f);    // known height, not lethal: free
  EXPECT_FLOAT_EQ(fused.grid.at("learned")(r, c), 0.9f);  // still published for comparison
  EXPECT_TRUE(fused.volume->lethalAt(6.0, -2.0));
  // Baseline with only an external layer has something to plan on.
  hdif::OccupancyGrid ext;
  ext.resolution = 1.0;
  ext.width = ext.height = 1;
  ext.data = {0};
  EXPECT_NO_THROW(glue::fuseCostmap(learnedCostmap(), nullptr, &ext, baseline));
}

TEST(MppiGlue, ExternalOccupancyIsFusedAndCanBeLethal) {
  Grid costmap = learnedCostmap(0.2f);
  hdif::OccupancyGrid ext;
  ext.resolution = 1.0;
  ext.width = 2;
  ext.height = 1;
  ext.origin_x = 2.0;
  ext.origin_y = -3.0;
  ext.data = {50, 100};  // x in [2, 3): 50 %, x in [3, 4): lethal
  const glue::FusedCostmap fused = glue::fuseCostmap(costmap, nullptr, &ext, config());
  EXPECT_NEAR(fused.volume->costAt(2.625, -2.625, 1.0), 0.2 + 0.5, 1e-6);
  EXPECT_TRUE(fused.volume->lethalAt(3.625, -2.625));
  EXPECT_FALSE(fused.volume->lethalAt(2.625, -2.625));
  ASSERT_TRUE(fused.grid.has("external"));
}

TEST(MppiGlue, StartIndexMessageThroughThePipeline) {
  // A circular-buffer GridMap decodes to logical order before fusion: the fused learned layer
  // equals the logical one cell for cell.
  Grid logical(geometry(0.25, 6, 4));
  Grid::Layer& cost = logical.add("cost", 0.0f);
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 6; ++r) cost(r, c) = 0.01f * (10 * r + c);
  hdif::GridMap msg;
  hdif::toMessage(logical, msg);
  const int outer = 2, inner = 3;
  // Storage (r, c) holds logical ((r - outer) mod rows, (c - inner) mod cols).
  std::vector<float> storage(24);
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 6; ++r) storage[c * 6 + r] = cost((r - outer + 6) % 6, (c - inner + 4) % 4);
  msg.data[0].data = storage;
  msg.outer_start_index = outer;
  msg.inner_start_index = inner;
  const glue::FusedCostmap fused = glue::fuseCostmap(hdif::fromMessage(msg), nullptr, nullptr, config());
  EXPECT_TRUE(fused.grid.at("learned").isApprox(cost));
}

TEST(MppiGlue, ResampleNearest) {
  Grid src(geometry(0.5, 4, 4));
  Grid::Layer& v = src.add("v", 0.0f);
  for (int c = 0; c < 4; ++c)
    for (int r = 0; r < 4; ++r) v(r, c) = static_cast<float>(10 * r + c);
  GridGeometry tg = geometry(0.25, 12, 4);  // finer, longer along x
  const Grid::Layer out = glue::resampleNearest(src, v, tg);
  Grid target(tg);
  for (int c = 0; c < tg.cols; ++c)
    for (int r = 0; r < tg.rows; ++r) {
      const Eigen::Vector2d p = target.position(r, c);
      int sr, sc;
      if (src.index(p.x(), p.y(), sr, sc))
        EXPECT_FLOAT_EQ(out(r, c), v(sr, sc));
      else
        EXPECT_TRUE(std::isnan(out(r, c)));
    }
  EXPECT_TRUE(std::isnan(out(0, 0)));  // x = 7.875 is beyond the source's 6.0
}

TEST(MppiGlue, Commands) {
  const hdif::Control u{3.0, 0.2};
  const geometry_msgs::Twist t = glue::toTwist(u, 2.0);
  EXPECT_DOUBLE_EQ(t.linear.x, 3.0);
  EXPECT_DOUBLE_EQ(t.angular.z, 3.0 * std::tan(0.2) / 2.0);
  const hdif::AckermannDrive a = glue::toAckermann(u);
  EXPECT_FLOAT_EQ(a.speed, 3.0f);
  EXPECT_FLOAT_EQ(a.steering_angle, 0.2f);
  EXPECT_DOUBLE_EQ(glue::toTwist(hdif::Control{0.0, 0.4}, 2.0).angular.z, 0.0);  // a stop turns nothing
}

TEST(MppiGlue, LethalSourceNames) {
  EXPECT_EQ(glue::parseLethalSource("auto"), glue::LethalSource::kAuto);
  EXPECT_EQ(glue::parseLethalSource("local_map"), glue::LethalSource::kLocalMap);
  EXPECT_THROW(glue::parseLethalSource("lidar"), std::invalid_argument);
}

// Every case of the one lethal-source rule: source x costmap height layers x local map state.
TEST(MppiGlue, LethalSourceDecision) {
  using glue::LethalFrom;
  using glue::LethalSource;
  const hdif::LethalConfig lc;
  const std::string heights = "'" + lc.height_max_layer + "' and '" + lc.ground_layer + "'";
  const glue::LocalMapStatus none{false, ""}, usable{true, ""}, bad{true, "local map is 3 s apart"};
  struct Case {
    LethalSource source;
    bool costmap_heights;
    glue::LocalMapStatus local;
    LethalFrom from;
    std::string note;
  };
  const std::vector<Case> cases = {
      {LethalSource::kAuto, true, none, LethalFrom::kCostmap, ""},
      {LethalSource::kAuto, true, usable, LethalFrom::kCostmap, ""},
      {LethalSource::kAuto, true, bad, LethalFrom::kCostmap, ""},
      {LethalSource::kAuto, false, none, LethalFrom::kNone,
       "costmap has no " + heights + " layers and no local map received"},
      {LethalSource::kAuto, false, usable, LethalFrom::kLocalMap, ""},
      {LethalSource::kAuto, false, bad, LethalFrom::kNone, "local map is 3 s apart"},
      {LethalSource::kCostmap, true, usable, LethalFrom::kCostmap, ""},
      {LethalSource::kCostmap, false, none, LethalFrom::kNone, "costmap has no " + heights + " layers"},
      {LethalSource::kCostmap, false, usable, LethalFrom::kNone, "costmap has no " + heights + " layers"},
      {LethalSource::kLocalMap, true, usable, LethalFrom::kLocalMap, ""},
      {LethalSource::kLocalMap, false, usable, LethalFrom::kLocalMap, ""},
      {LethalSource::kLocalMap, true, none, LethalFrom::kNone, "no local map received"},
      {LethalSource::kLocalMap, false, bad, LethalFrom::kNone, "local map is 3 s apart"},
      {LethalSource::kNone, true, usable, LethalFrom::kNone, "lethal_source is 'none'"},
      {LethalSource::kNone, false, none, LethalFrom::kNone, "lethal_source is 'none'"},
  };
  for (size_t i = 0; i < cases.size(); ++i) {
    const Case& c = cases[i];
    const glue::LethalDecision d = glue::decideLethalSource(c.source, c.costmap_heights, c.local, lc);
    EXPECT_EQ(d.from, c.from) << "case " << i;
    EXPECT_EQ(d.note, c.note) << "case " << i;
    // The nodelet decodes a local map exactly when the rule would take a usable one.
    EXPECT_EQ(glue::lethalWantsLocalMap(c.source, c.costmap_heights),
              glue::decideLethalSource(c.source, c.costmap_heights, usable, lc).from == LethalFrom::kLocalMap)
        << "case " << i;
  }
  EXPECT_TRUE(glue::lethalWantsLocalMap(LethalSource::kAuto, false));
  EXPECT_FALSE(glue::lethalWantsLocalMap(LethalSource::kAuto, true));
  EXPECT_TRUE(glue::lethalWantsLocalMap(LethalSource::kLocalMap, true));
  EXPECT_FALSE(glue::lethalWantsLocalMap(LethalSource::kCostmap, false));
  EXPECT_FALSE(glue::lethalWantsLocalMap(LethalSource::kNone, false));
  EXPECT_STREQ(glue::toString(LethalFrom::kCostmap), "costmap");
  EXPECT_STREQ(glue::toString(LethalFrom::kLocalMap), "local_map");
  EXPECT_STREQ(glue::toString(LethalFrom::kNone), "");
}

TEST(MppiGlue, LocalMapProblems) {
  const hdif::LethalConfig lc;
  Grid local(geometry());
  EXPECT_NE(glue::localMapProblem(local, "odom", lc).find("local map has no 'height_max' and 'height_min' layers"),
            std::string::npos)
      << glue::localMapProblem(local, "odom", lc);
  EXPECT_FALSE(glue::hasHeightLayers(local, lc));
  addHeights(local);
  EXPECT_TRUE(glue::hasHeightLayers(local, lc));
  EXPECT_EQ(glue::localMapProblem(local, "odom", lc), "");
  EXPECT_EQ(glue::localMapProblem(local, "map", lc), "local map is in frame 'odom', costmap in 'map'");
}

// lethal_source local_map takes the local map even when the costmap has height layers of its own,
// and a held local map that was not handed over is the note.
TEST(MppiGlue, LethalSourceLocalMapThroughThePipeline) {
  Grid costmap = learnedCostmap();
  addHeights(costmap);  // a block at (6, -2) in the costmap's own heights
  Grid local(geometry());
  local.add("height_min", 0.0f);
  Grid::Layer& hmax = local.add("height_max", 0.0f);
  int r, c;
  ASSERT_TRUE(local.index(3.0, -2.0, r, c));
  hmax(r, c) = 2.0f;  // the local map's block is elsewhere
  glue::CostmapPipelineConfig only_local = config();
  only_local.lethal_source = glue::LethalSource::kLocalMap;
  glue::FusedCostmap fused = glue::fuseCostmap(costmap, &local, nullptr, only_local);
  EXPECT_EQ(fused.lethal_from, "local_map");
  EXPECT_TRUE(fused.volume->lethalAt(3.0, -2.0));
  EXPECT_FALSE(fused.volume->lethalAt(6.0, -2.0));
  // auto prefers the costmap's own heights.
  fused = glue::fuseCostmap(costmap, &local, nullptr, config());
  EXPECT_EQ(fused.lethal_from, "costmap");
  EXPECT_TRUE(fused.volume->lethalAt(6.0, -2.0));

  // A local map held but not handed over: its problem is the note, for auto and local_map alike.
  Grid learned_only = learnedCostmap();
  fused = glue::fuseCostmap(learned_only, nullptr, nullptr, config(), "local map unusable: bad layer");
  EXPECT_EQ(fused.lethal_from, "");
  EXPECT_EQ(fused.note, "local map unusable: bad layer");
  fused =
      glue::fuseCostmap(learned_only, nullptr, nullptr, only_local, "local map is 2.000000 s apart from the costmap");
  EXPECT_EQ(fused.note, "local map is 2.000000 s apart from the costmap");
  fused = glue::fuseCostmap(learned_only, nullptr, nullptr, config());
  EXPECT_EQ(fused.note, "costmap has no 'height_max' and 'height_min' layers and no local map received");
}

// --- the robot profile ---------------------------------------------------------------------------

// A valid profile; `without` names a kinematics key (or the kinematics section) to leave out.
XmlRpc::XmlRpcValue robotProfile(const std::string& without = "") {
  XmlRpc::XmlRpcValue robot;
  robot["name"] = std::string("atv");
  robot["description"] = std::string("test vehicle");
  robot["lidar"]["beams"] = 32;
  if (without == "kinematics") return robot;
  // k_steer is an integer: one in the YAML is a number too.
  const std::vector<std::pair<std::string, XmlRpc::XmlRpcValue>> kinematics = {
      {"wheelbase_m", 2.5},   {"k_v", 1.5},     {"k_steer", 3},  {"max_speed_mps", 8.0},
      {"max_steer_rad", 0.4}, {"width_m", 1.5}, {"track_m", 1.3}};
  for (const auto& kv : kinematics)
    if (kv.first != without) robot["kinematics"][kv.first] = kv.second;
  return robot;
}

std::string profileError(XmlRpc::XmlRpcValue robot) {
  try {
    glue::vehicleFromRobotProfile(robot);
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

TEST(RobotProfile, ReadsTheKinematicsTheControllerUses) {
  XmlRpc::XmlRpcValue robot = robotProfile();
  const glue::RobotVehicle r = glue::vehicleFromRobotProfile(robot);
  EXPECT_DOUBLE_EQ(r.vehicle.wheelbase, 2.5);
  EXPECT_DOUBLE_EQ(r.vehicle.k_v, 1.5);
  EXPECT_DOUBLE_EQ(r.vehicle.k_delta, 3.0);
  EXPECT_DOUBLE_EQ(r.vehicle.v_max, 8.0);
  EXPECT_DOUBLE_EQ(r.vehicle.v_des_max, 8.0);
  EXPECT_DOUBLE_EQ(r.vehicle.v_min, 0.0);
  EXPECT_DOUBLE_EQ(r.vehicle.delta_max, 0.4);
  EXPECT_DOUBLE_EQ(r.vehicle.delta_des_max, 0.4);
  EXPECT_DOUBLE_EQ(r.width_m, 1.5);
}

TEST(RobotProfile, UnknownKeysAndWrongTypesNameTheKey) {
  XmlRpc::XmlRpcValue robot = robotProfile();
  robot["kinematics"]["wheel_base_m"] = 2.0;
  EXPECT_EQ(profileError(robot), "robot profile: kinematics: unknown key wheel_base_m");

  robot = robotProfile();
  robot["sensors"]["x"] = 1.0;
  EXPECT_EQ(profileError(robot), "robot profile: unknown key sensors");

  robot = robotProfile();
  robot["kinematics"]["k_v"] = std::string("fast");
  EXPECT_EQ(profileError(robot), "robot profile: kinematics.k_v: expected a number");

  robot = robotProfile();
  robot["kinematics"]["track_m"] = true;  // not read by the controller, still checked
  EXPECT_EQ(profileError(robot), "robot profile: kinematics.track_m: expected a number");

  robot = robotProfile();
  robot["lidar"] = 3.0;
  EXPECT_EQ(profileError(robot), "robot profile: lidar: expected a mapping");

  robot = robotProfile();
  robot["name"] = 7;
  EXPECT_EQ(profileError(robot), "robot profile: name: expected a string");

  XmlRpc::XmlRpcValue flat;
  flat[0] = 1.0;
  EXPECT_EQ(profileError(flat), "robot profile: expected a mapping at the top level");
}

TEST(RobotProfile, MissingKeysAndBadValuesAreErrors) {
  EXPECT_EQ(profileError(robotProfile("max_steer_rad")), "robot profile: kinematics.max_steer_rad: missing");
  EXPECT_EQ(profileError(robotProfile("kinematics")), "robot profile: missing section kinematics");
  EXPECT_EQ(profileError(robotProfile("track_m")), "");  // the controller does not need every key

  XmlRpc::XmlRpcValue robot;

  robot = robotProfile();
  robot["kinematics"]["wheelbase_m"] = -1.0;  // the core's own check (BicycleParams::validate)
  EXPECT_FALSE(profileError(robot).empty());
}

}  // namespace
