// Lethal-height layer: threshold above local ground, circular inflation, unknown cells; and its
// O(N) building blocks against brute force.
#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

#include "hdif/lethal.hpp"

namespace hdif {
namespace {

const float kNan = std::numeric_limits<float>::quiet_NaN();

Grid flatMap(int n = 101, double res = 0.1) {
  GridGeometry g;
  g.resolution = res;
  g.rows = g.cols = n;
  Grid m(g);
  m.add("height_min", 0.0f);
  m.add("height_max", 0.05f);
  return m;
}

TEST(SlidingMinimum, MatchesBruteForceWithNans) {
  std::mt19937 rng(1);
  std::uniform_real_distribution<float> u(-1.0f, 1.0f);
  Grid::Layer l(23, 17);
  for (int c = 0; c < 17; ++c)
    for (int r = 0; r < 23; ++r) l(r, c) = u(rng) > 0.7f ? kNan : u(rng);
  for (int half : {0, 1, 3, 30}) {
    const Grid::Layer m = slidingMinimum(l, half);
    for (int c = 0; c < 17; ++c)
      for (int r = 0; r < 23; ++r) {
        float best = std::numeric_limits<float>::infinity();
        for (int cc = std::max(0, c - half); cc <= std::min(16, c + half); ++cc)
          for (int rr = std::max(0, r - half); rr <= std::min(22, r + half); ++rr)
            if (!std::isnan(l(rr, cc))) best = std::min(best, l(rr, cc));
        if (std::isinf(best))
          EXPECT_TRUE(std::isnan(m(r, c)));
        else
          EXPECT_EQ(m(r, c), best) << r << "," << c << " half " << half;
      }
  }
  EXPECT_THROW(slidingMinimum(l, -1), std::invalid_argument);
}

TEST(DistanceTransform, MatchesBruteForce) {
  std::mt19937 rng(2);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  Eigen::Matrix<unsigned char, Eigen::Dynamic, Eigen::Dynamic> mask(31, 19);
  for (int c = 0; c < 19; ++c)
    for (int r = 0; r < 31; ++r) mask(r, c) = u(rng) > 0.97f;
  mask(0, 0) = 1;
  const Eigen::MatrixXd d2 = squaredDistanceTransform(mask);
  for (int c = 0; c < 19; ++c)
    for (int r = 0; r < 31; ++r) {
      double best = std::numeric_limits<double>::infinity();
      for (int cc = 0; cc < 19; ++cc)
        for (int rr = 0; rr < 31; ++rr)
          if (mask(rr, cc)) best = std::min(best, double((r - rr) * (r - rr) + (c - cc) * (c - cc)));
      EXPECT_EQ(d2(r, c), best) << r << "," << c;
    }
  mask.setZero();
  EXPECT_TRUE(std::isinf(squaredDistanceTransform(mask)(3, 3)));
}

TEST(LethalLayer, ThresholdAboveLocalGround) {
  Grid m = flatMap();
  LethalConfig cfg;
  cfg.inflation_radius = 0.0;
  m.at("height_max")(50, 50) = 0.6f;  // 0.6 m above ground: lethal at 0.5
  m.at("height_max")(20, 20) = 0.4f;  // below threshold
  const Grid::Layer l = lethalLayer(m, cfg);
  EXPECT_EQ(l(50, 50), 1.0f);
  EXPECT_EQ(l(20, 20), 0.0f);
  EXPECT_EQ(l.sum(), 1.0f);
  cfg.height_threshold = 1.5;  // the paper's short-scale runs
  EXPECT_EQ(lethalLayer(m, cfg).sum(), 0.0f);
}

TEST(LethalLayer, GroundIsLocalSoARaisedPlateauIsNotLethal) {
  Grid m = flatMap();
  LethalConfig cfg;
  cfg.inflation_radius = 0.0;
  // Everything 3 m higher (a hill top relative to the robot's base): nothing is an obstacle.
  m.at("height_min").setConstant(3.0f);
  m.at("height_max").setConstant(3.05f);
  m.at("height_max")(10, 10) = 3.8f;  // a 0.8 m rock on it is
  const Grid::Layer l = lethalLayer(m, cfg);
  EXPECT_EQ(l.sum(), 1.0f);
  EXPECT_EQ(l(10, 10), 1.0f);
}

TEST(LethalLayer, InflationIsACircleOfTheFootprintRadius) {
  Grid m = flatMap();
  LethalConfig cfg;
  cfg.inflation_radius = 1.0;  // 10 cells
  m.at("height_max")(50, 50) = 2.0f;
  const Grid::Layer l = lethalLayer(m, cfg);
  int count = 0;
  for (int c = 0; c < 101; ++c)
    for (int r = 0; r < 101; ++r) {
      const bool inside = (r - 50) * (r - 50) + (c - 50) * (c - 50) <= 100;
      EXPECT_EQ(l(r, c), inside ? 1.0f : 0.0f) << r << "," << c;
      count += inside;
    }
  EXPECT_EQ(l.sum(), float(count));
}

TEST(LethalLayer, UnknownCellsAreNanUnlessInflatedOver) {
  Grid m = flatMap();
  LethalConfig cfg;
  cfg.inflation_radius = 0.3;
  m.at("height_max")(50, 50) = 2.0f;
  m.at("height_max")(51, 50) = kNan;
  m.at("height_min")(51, 50) = kNan;
  m.at("height_max")(80, 80) = kNan;
  m.at("height_min")(80, 80) = kNan;
  const Grid::Layer l = lethalLayer(m, cfg);
  EXPECT_EQ(l(51, 50), 1.0f);  // unknown, but within the footprint of a known obstacle
  EXPECT_TRUE(std::isnan(l(80, 80)));
}

TEST(LethalLayer, BadInputThrowsNamingIt) {
  Grid m = flatMap(11);
  LethalConfig cfg;
  cfg.height_max_layer = "elevation";
  try {
    lethalLayer(m, cfg);
    ADD_FAILURE();
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("elevation"), std::string::npos);
  }
  cfg = LethalConfig();
  cfg.inflation_radius = -1.0;
  EXPECT_THROW(lethalLayer(m, cfg), std::invalid_argument);
  cfg = LethalConfig();
  cfg.height_threshold = std::nan("");
  EXPECT_THROW(lethalLayer(m, cfg), std::invalid_argument);
}

}  // namespace
}  // namespace hdif
