// Random-input fuzzing of the nodelet's message readers (the C++ side of test_fuzz_parsers.py):
// OccupancyGrid (glue::occupancyFromMessage) and GridMap (fromMessage, then the costmap pipeline).
// Every message either parses or raises MessageFormatError; any other exception, or a crash, fails.
// HDIF_FUZZ_EXAMPLES sets the count (default 2000; the long run uses 10000).
#include <gtest/gtest.h>

#include <cmath>
#include <cstdlib>
#include <hdif/ros/grid_map_conversions.hpp>
#include <hdif/ros/mppi_glue.hpp>
#include <limits>
#include <random>
#include <string>

namespace {

namespace glue = hdif::glue;

int examples() {
  const char* env = std::getenv("HDIF_FUZZ_EXAMPLES");
  return env ? std::max(1, std::atoi(env)) : 2000;
}

double hostile(std::mt19937& rng) {
  static const double values[] = {0.0,
                                  -0.0,
                                  0.05,
                                  0.1,
                                  0.2,
                                  1.0,
                                  -1.0,
                                  1e-300,
                                  1e300,
                                  -1e300,
                                  1e38,
                                  std::numeric_limits<double>::quiet_NaN(),
                                  std::numeric_limits<double>::infinity(),
                                  -std::numeric_limits<double>::infinity()};
  std::uniform_int_distribution<int> pick(0, 2 * static_cast<int>(sizeof(values) / sizeof(values[0])) - 1);
  const int k = pick(rng);
  if (k < static_cast<int>(sizeof(values) / sizeof(values[0]))) return values[k];
  return std::uniform_real_distribution<double>(-50.0, 50.0)(rng);
}

TEST(FuzzParsers, OccupancyGridMessagesParseOrRaiseMessageFormatError) {
  std::mt19937 rng(1);
  std::uniform_int_distribution<int> size(0, 12), delta(-2, 2), byte(-128, 127), coin(0, 3);
  int parsed = 0, refused = 0;
  for (int i = 0; i < examples(); ++i) {
    nav_msgs::OccupancyGrid msg;
    msg.header.frame_id = coin(rng) ? "odom" : "";
    msg.info.width = size(rng);
    msg.info.height = size(rng);
    msg.info.resolution = static_cast<float>(coin(rng) ? 0.25 : hostile(rng));
    msg.info.origin.position.x = hostile(rng);
    msg.info.origin.position.y = hostile(rng);
    msg.info.origin.orientation.z = coin(rng) ? 0.0 : hostile(rng);
    msg.info.origin.orientation.w = coin(rng) ? 1.0 : hostile(rng);
    const int n = std::max(0, static_cast<int>(msg.info.width * msg.info.height) + (coin(rng) ? 0 : delta(rng)));
    msg.data.resize(n);
    for (auto& v : msg.data)
      v = static_cast<int8_t>(coin(rng) ? std::uniform_int_distribution<int>(-1, 100)(rng) : byte(rng));
    glue::Pose2D origin{hostile(rng), hostile(rng), coin(rng) ? 0.0 : hostile(rng)};
    try {
      const hdif::OccupancyGrid grid = glue::occupancyFromMessage(msg, origin);
      (void)grid.valueAt(origin.x + 0.1, origin.y + 0.1);
      ++parsed;
    } catch (const hdif::MessageFormatError&) {
      ++refused;
    } catch (const std::exception& e) {
      ADD_FAILURE() << "example " << i << ": uncaught " << e.what();
    }
  }
  std::printf("[fuzz] OccupancyGrid: %d parsed, %d refused (MessageFormatError), 0 other\n", parsed, refused);
  EXPECT_GT(parsed, 0);
  EXPECT_GT(refused, 0);
}

TEST(FuzzParsers, GridMapMessagesParseOrRaiseMessageFormatError) {
  std::mt19937 rng(2);
  std::uniform_int_distribution<int> size(0, 6), delta(-2, 2), coin(0, 3), start(0, 7), label(0, 2);
  const std::string names[] = {"cost", "unknown", "cost_v2.0", "height_max", "height_min", "", "cost", "uncertainty"};
  std::uniform_int_distribution<int> name(0, 7), nlayers(0, 4);
  const std::string labels[] = {"column_index", "row_index", "x"};
  int parsed = 0, refused = 0, fused = 0;
  for (int i = 0; i < examples(); ++i) {
    hdif::GridMap msg;
    msg.info.header.frame_id = coin(rng) ? "odom" : "";
    const int rows = size(rng), cols = size(rng);
    const double res = coin(rng) ? 0.25 : hostile(rng);
    msg.info.resolution = res;
    msg.info.length_x = coin(rng) ? rows * res : hostile(rng);
    msg.info.length_y = coin(rng) ? cols * res : hostile(rng);
    msg.info.pose.position.x = hostile(rng);
    msg.info.pose.position.y = coin(rng) ? 0.0 : hostile(rng);
    msg.info.pose.orientation.w = 1.0;
    const int L = nlayers(rng);
    for (int l = 0; l < L; ++l) {
      msg.layers.push_back(names[name(rng)]);
      std_msgs::Float32MultiArray a;
      const bool good = coin(rng) != 0;
      a.layout.dim.resize(good ? 2 : size(rng) % 4);
      for (size_t d = 0; d < a.layout.dim.size(); ++d) {
        a.layout.dim[d].label = good ? labels[d] : labels[label(rng)];
        a.layout.dim[d].size = good ? (d == 0 ? cols : rows) : size(rng);
        a.layout.dim[d].stride = good ? (d == 0 ? rows * cols : rows) : size(rng);
      }
      a.layout.data_offset = coin(rng) ? 0 : size(rng) % 3;
      const int n = std::max(0, rows * cols + static_cast<int>(a.layout.data_offset) + (good ? 0 : delta(rng)));
      a.data.resize(n);
      for (auto& v : a.data)
        v = static_cast<float>(coin(rng) ? std::uniform_real_distribution<double>(0, 1)(rng) : hostile(rng));
      msg.data.push_back(a);
    }
    if (coin(rng) == 0 && !msg.layers.empty()) msg.basic_layers.push_back(names[name(rng)]);
    msg.outer_start_index = coin(rng) ? 0 : start(rng);
    msg.inner_start_index = coin(rng) ? 0 : start(rng);
    try {
      hdif::Grid grid = hdif::fromMessage(msg);
      ++parsed;
      glue::CostmapPipelineConfig config;
      config.lethal.height_threshold = 0.5;
      config.lethal.inflation_radius = 0.5;
      config.lethal.ground_window = 1.0;
      config.fusion.uncertainty_unknown_above = coin(rng) ? 0.0 : 0.01;  // a quarter read `uncertainty` too
      glue::fuseCostmap(std::move(grid), nullptr, nullptr, config);
      ++fused;
    } catch (const hdif::MessageFormatError&) {
      ++refused;
    } catch (const std::exception& e) {
      ADD_FAILURE() << "example " << i << ": uncaught " << e.what();
    }
  }
  std::printf("[fuzz] GridMap: %d parsed, %d of them also fused, %d refused by the reader or the pipeline, 0 other\n",
              parsed, fused, refused);
  EXPECT_GT(parsed, 0);
  EXPECT_GT(refused, 0);
}

}  // namespace
