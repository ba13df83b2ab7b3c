// Fusion of learned + lethal + external occupancy with unknowns; speed layers and the learned
// cost at an arbitrary speed; the MPPI cost volume agrees with both.
#include "hdif/cost_volume.hpp"
#include "hdif/fusion.hpp"

#include <gtest/gtest.h>

#include <cmath>
#include <limits>
#include <random>

namespace hdif {
namespace {

const float kNan = std::numeric_limits<float>::quiet_NaN();

GridGeometry geometry() {
  GridGeometry g;
  g.resolution = 0.5;
  g.rows = 8;
  g.cols = 6;
  g.center = {1.0, -1.0};
  return g;
}

TEST(SpeedLayers, ParsedSortedAndValidated) {
  Grid g(geometry());
  g.add("cost_v5.0", 0.0f);
  g.add("cost", 0.0f);
  g.add("cost_v3.0", 0.0f);
  g.add("cost_v10", 0.0f);
  const std::vector<SpeedLayer> s = findSpeedLayers(g);
  ASSERT_EQ(s.size(), 3u);
  EXPECT_EQ(s[0].name, "cost_v3.0");
  EXPECT_EQ(s[0].suffix, "3.0");
  EXPECT_DOUBLE_EQ(s[1].speed, 5.0);
  EXPECT_DOUBLE_EQ(s[2].speed, 10.0);
  g.add("cost_vfast", 0.0f);
  EXPECT_THROW(findSpeedLayers(g), std::invalid_argument);
  Grid dup(geometry());
  dup.add("cost_v3", 0.0f);
  dup.add("cost_v3.0", 0.0f);
  EXPECT_THROW(findSpeedLayers(dup), std::invalid_argument);
}

TEST(SpeedLayers, BracketClampsAtTheEnds) {
  const std::vector<double> speeds{3.0, 5.0, 7.0};
  int i0, i1;
  double w;
  bracketSpeed(speeds, 4.0, i0, i1, w);
  EXPECT_EQ(i0, 0);
  EXPECT_EQ(i1, 1);
  EXPECT_DOUBLE_EQ(w, 0.5);
  bracketSpeed(speeds, 6.5, i0, i1, w);
  EXPECT_EQ(i0, 1);
  EXPECT_DOUBLE_EQ(w, 0.75);
  bracketSpeed(speeds, 1.0, i0, i1, w);
  EXPECT_EQ(i0, 0);
  EXPECT_EQ(i1, 0);
  bracketSpeed(speeds, 9.0, i0, i1, w);
  EXPECT_EQ(i0, 2);
  EXPECT_EQ(i1, 2);
  EXPECT_THROW(bracketSpeed({}, 1.0, i0, i1, w), std::invalid_argument);
}

TEST(SpeedCostLookup, InterpolatesBetweenNearestSpeedLayers) {
  Grid g(geometry());
  g.add("cost_v3.0", 0.2f);
  g.add("cost_v5.0", 0.6f);
  g.add("cost_v7.0", 0.7f);
  const SpeedCostLookup lookup(g);
  EXPECT_FLOAT_EQ(lookup.at(1.0, -1.0, 4.0, 0.5f), 0.4f);
  EXPECT_FLOAT_EQ(lookup.at(1.0, -1.0, 6.0, 0.5f), 0.65f);
  EXPECT_FLOAT_EQ(lookup.at(1.0, -1.0, 0.0, 0.5f), 0.2f);   // clamped below
  EXPECT_FLOAT_EQ(lookup.at(1.0, -1.0, 12.0, 0.5f), 0.7f);  // clamped above
  EXPECT_FLOAT_EQ(lookup.at(50.0, 0.0, 4.0, 0.5f), 0.5f);   // outside: unknown
  Grid single(geometry());
  single.add("cost", 0.3f);
  EXPECT_FLOAT_EQ(SpeedCostLookup(single).at(1.0, -1.0, 9.0, 0.5f), 0.3f);
  Grid none(geometry());
  none.add("height", 0.0f);
  EXPECT_THROW(SpeedCostLookup{none}, std::invalid_argument);
}

TEST(Fusion, LearnedPlusLethalWithUnknowns) {
  const GridGeometry geom = geometry();
  Grid learned(geom);
  Grid::Layer& v3 = learned.add("cost_v3.0", 0.2f);
  learned.add("cost_v5.0", 0.4f);
  v3(2, 2) = kNan;
  Grid::Layer lethal = Grid::Layer::Zero(geom.rows, geom.cols);
  lethal(4, 4) = 1.0f;
  lethal(5, 5) = kNan;  // geometry unknown: not lethal, base term from the learned layer
  FusionConfig cfg;
  const Grid f = fuseCostmaps(geom, &learned, &lethal, nullptr, cfg);
  EXPECT_TRUE(f.has("fused_v3.0") && f.has("fused_v5.0") && f.has("fused") && f.has("lethal"));
  EXPECT_FALSE(f.has("external"));
  EXPECT_FLOAT_EQ(f.at("fused_v3.0")(0, 0), 0.2f);
  EXPECT_FLOAT_EQ(f.at("fused_v5.0")(0, 0), 0.4f);
  EXPECT_FLOAT_EQ(f.at("fused_v3.0")(2, 2), 0.5f);  // unknown learned cost
  EXPECT_FLOAT_EQ(f.at("fused_v3.0")(4, 4), 0.2f + 1000.0f);
  EXPECT_FLOAT_EQ(f.at("fused_v5.0")(5, 5), 0.4f);
  EXPECT_FLOAT_EQ(f.at("fused")(0, 0), 0.2f);  // slowest speed layer when there is no "cost"
}

TEST(Fusion, FixedSpeedUsesTheCostLayerOnly) {
  const GridGeometry geom = geometry();
  Grid learned(geom);
  learned.add("cost_v3.0", 0.2f);
  learned.add("cost_v5.0", 0.4f);
  learned.add("cost", 0.3f);
  FusionConfig cfg;
  cfg.use_speed_layers = false;
  const Grid f = fuseCostmaps(geom, &learned, nullptr, nullptr, cfg);
  EXPECT_TRUE(f.has("fused"));
  EXPECT_FALSE(f.has("fused_v3.0") || f.has("fused_v5.0"));
  EXPECT_FLOAT_EQ(f.at("fused")(1, 1), 0.3f);
  const auto volume = CostVolume::fromFused(f, 0.5f);
  EXPECT_EQ(volume->speeds().size(), 1u);
  Grid no_cost(geom);
  no_cost.add("cost_v3.0", 0.2f);
  EXPECT_THROW(fuseCostmaps(geom, &no_cost, nullptr, nullptr, cfg), std::invalid_argument);
}

// A learned map costing 0.2 at 3 m/s, with one unknown cell at (1, 1).
Grid learnedWithHole(const GridGeometry& geom) {
  Grid learned(geom);
  learned.add("cost_v3.0", 0.2f)(1, 1) = kNan;
  return learned;
}

TEST(Fusion, LearnedWeightScalesKnownCostOnly) {
  const GridGeometry geom = geometry();
  const Grid learned = learnedWithHole(geom);
  Grid::Layer lethal = Grid::Layer::Zero(geom.rows, geom.cols);
  lethal(3, 3) = 1.0f;
  FusionConfig cfg;
  cfg.learned_weight = 10.0;
  const Grid f = fuseCostmaps(geom, &learned, &lethal, nullptr, cfg);
  EXPECT_FLOAT_EQ(f.at("fused_v3.0")(0, 0), 2.0f);
  EXPECT_FLOAT_EQ(f.at("fused_v3.0")(1, 1), 0.5f);  // unknown: the unknown cost, not scaled
  EXPECT_FLOAT_EQ(f.at("fused_v3.0")(3, 3), 2.0f + 1000.0f);
  cfg.learned_weight = -1.0;
  EXPECT_THROW(fuseCostmaps(geom, &learned, &lethal, nullptr, cfg), std::invalid_argument);
}

TEST(Fusion, ScaleUnknownKeepsUnknownOnTheLearnedScale) {
  const GridGeometry geom = geometry();
  const Grid learned = learnedWithHole(geom);
  Grid::Layer lethal = Grid::Layer::Zero(geom.rows, geom.cols);
  lethal(2, 2) = kNan;  // unknown height
  FusionConfig cfg;
  cfg.learned_weight = 10.0;
  cfg.scale_unknown = true;
  EXPECT_DOUBLE_EQ(cfg.effectiveUnknownCost(), 5.0);
  const Grid f = fuseCostmaps(geom, &learned, &lethal, nullptr, cfg);
  EXPECT_FLOAT_EQ(f.at("fused_v3.0")(0, 0), 2.0f);
  EXPECT_FLOAT_EQ(f.at("fused_v3.0")(1, 1), 5.0f);  // 0.5 on the learned scale, times the weight
  // The planner's cost outside the map is the same unknown cost.
  const auto volume = CostVolume::fromFused(f, static_cast<float>(cfg.effectiveUnknownCost()));
  EXPECT_FLOAT_EQ(volume->unknownCost(), 5.0f);
  // Baseline mode has no learned scale: its unknown cost is the configured one.
  cfg.use_learned = false;
  EXPECT_DOUBLE_EQ(cfg.effectiveUnknownCost(), 0.5);
  const Grid b = fuseCostmaps(geom, nullptr, &lethal, nullptr, cfg);
  EXPECT_FLOAT_EQ(b.at("fused")(2, 2), 0.5f);
  EXPECT_FLOAT_EQ(b.at("fused")(0, 0), 0.0f);
}

TEST(Fusion, ExternalOccupancyAddsAndBlocks) {
  const GridGeometry geom = geometry();
  Grid learned(geom);
  learned.add("cost", 0.1f);
  // External grid covering the whole map at 0.25 m, origin at the map's (-x, -y) corner.
  OccupancyGrid ext;
  ext.resolution = 0.25;
  ext.width = 16;   // along x: 4 m
  ext.height = 12;  // along y: 3 m
  ext.origin_x = geom.center.x() - 2.0;
  ext.origin_y = geom.center.y() - 1.5;
  ext.data.assign(16 * 12, 0);
  Grid pos(geom);
  auto setAt = [&](int r, int c, int8_t v) {
    const Eigen::Vector2d p = pos.position(r, c);
    const int i = int((p.x() - ext.origin_x) / ext.resolution), j = int((p.y() - ext.origin_y) / ext.resolution);
    ext.data[i + j * ext.width] = v;
  };
  setAt(1, 1, 50);
  setAt(2, 3, -1);
  setAt(6, 2, 100);
  FusionConfig cfg;
  const Grid f = fuseCostmaps(geom, &learned, nullptr, &ext, cfg);
  EXPECT_FLOAT_EQ(f.at("fused")(1, 1), 0.1f + 0.5f);
  EXPECT_FLOAT_EQ(f.at("external")(1, 1), 0.5f);
  EXPECT_TRUE(std::isnan(f.at("external")(2, 3)));
  EXPECT_FLOAT_EQ(f.at("fused")(2, 3), 0.1f);  // unknown external adds nothing
  EXPECT_EQ(f.at("lethal")(6, 2), 1.0f);
  EXPECT_GT(f.at("fused")(6, 2), 1000.0f);
  EXPECT_TRUE(std::isnan(f.at("lethal")(0, 0)));  // no lethal layer given: unknown
}

TEST(Fusion, BaselineModeIsLethalOnlyWithUnknownHalf) {
  const GridGeometry geom = geometry();
  Grid::Layer lethal = Grid::Layer::Zero(geom.rows, geom.cols);
  lethal(3, 3) = 1.0f;
  lethal(0, 0) = kNan;
  FusionConfig cfg;
  cfg.use_learned = false;
  const Grid f = fuseCostmaps(geom, nullptr, &lethal, nullptr, cfg);
  EXPECT_FLOAT_EQ(f.at("fused")(1, 1), 0.0f);
  EXPECT_FLOAT_EQ(f.at("fused")(0, 0), 0.5f);
  EXPECT_FLOAT_EQ(f.at("fused")(3, 3), 1000.0f);
}

TEST(Fusion, BadInputThrows) {
  const GridGeometry geom = geometry();
  FusionConfig cfg;
  EXPECT_THROW(fuseCostmaps(geom, nullptr, nullptr, nullptr, cfg), std::invalid_argument);
  GridGeometry other = geom;
  other.rows = 9;
  Grid wrong(other);
  wrong.add("cost", 0.0f);
  EXPECT_THROW(fuseCostmaps(geom, &wrong, nullptr, nullptr, cfg), std::invalid_argument);
  other = geom;
  other.center.x() += 0.5;
  Grid moved(other);
  moved.add("cost", 0.0f);
  EXPECT_THROW(fuseCostmaps(geom, &moved, nullptr, nullptr, cfg), std::invalid_argument);
  Grid empty(geom);
  empty.add("height", 0.0f);
  EXPECT_THROW(fuseCostmaps(geom, &empty, nullptr, nullptr, cfg), std::invalid_argument);
  Grid ok(geom);
  ok.add("cost", 0.0f);
  const Grid::Layer small = Grid::Layer::Zero(2, 2);
  EXPECT_THROW(fuseCostmaps(geom, &ok, &small, nullptr, cfg), std::invalid_argument);
  OccupancyGrid ext;
  ext.width = 2;
  ext.height = 2;
  ext.data = {0, 0, 0};
  EXPECT_THROW(fuseCostmaps(geom, &ok, nullptr, &ext, cfg), std::invalid_argument);
  ext.data = {0, 0, 0, 101};
  EXPECT_THROW(ext.validate(), std::invalid_argument);
  cfg.unknown_cost = std::nan("");
  EXPECT_THROW(fuseCostmaps(geom, &ok, nullptr, nullptr, cfg), std::invalid_argument);
}

TEST(OccupancyGrid, RotatedOrigin) {
  OccupancyGrid g;
  g.resolution = 1.0;
  g.width = 3;
  g.height = 2;
  g.origin_x = 10.0;
  g.origin_y = 0.0;
  g.origin_yaw = M_PI / 2;  // grid x axis points along world +y
  g.data = {0, 1, 2, 3, 4, 5};
  EXPECT_EQ(g.valueAt(9.5, 2.5), 2);   // grid (2, 0)
  EXPECT_EQ(g.valueAt(8.5, 0.5), 3);   // grid (0, 1)
  EXPECT_EQ(g.valueAt(10.5, 0.5), -1);  // behind the origin along grid y
}

TEST(CostVolume, AgreesWithBilinearAndSpeedLookup) {
  GridGeometry geom;
  geom.resolution = 0.1;
  geom.rows = 40;
  geom.cols = 30;
  geom.center = {100.0, -50.0};  // far from the origin: the local frame keeps precision
  Grid learned(geom);
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> u(0.0f, 1.0f);
  for (const char* name : {"cost_v1.0", "cost_v2.5", "cost_v6.0"}) {
    Grid::Layer& l = learned.add(name, 0.0f);
    for (int c = 0; c < geom.cols; ++c)
      for (int r = 0; r < geom.rows; ++r) l(r, c) = u(rng) < 0.05f ? kNan : u(rng);
  }
  Grid::Layer lethal = Grid::Layer::Zero(geom.rows, geom.cols);
  lethal(10, 10) = 1.0f;
  const Grid fused = fuseCostmaps(geom, &learned, &lethal, nullptr, FusionConfig());
  const auto vol = CostVolume::fromFused(fused, 0.5f);
  ASSERT_EQ(vol->speeds().size(), 3u);
  // Reference: bilinear on the fused layers, linear between speeds (fused layers have no NaN).
  Grid ref(geom);
  ref.add("cost_v1.0", fused.at("fused_v1.0"));
  ref.add("cost_v2.5", fused.at("fused_v2.5"));
  ref.add("cost_v6.0", fused.at("fused_v6.0"));
  const SpeedCostLookup lookup(ref);
  const Eigen::Vector2d origin(99.0, -49.0);
  const CostVolume::Frame frame = vol->frameAt(origin.x(), origin.y());
  std::uniform_real_distribution<double> px(97.5, 102.5), py(-51.6, -48.4), pv(0.0, 8.0);
  for (int i = 0; i < 2000; ++i) {
    const double x = px(rng), y = py(rng), v = pv(rng);
    bool is_lethal;
    const float got = vol->lookup(frame, float(x - origin.x()), float(y - origin.y()), float(v), is_lethal);
    const float want = lookup.at(x, y, v, 0.5f);
    EXPECT_NEAR(got, want, 2e-3f * (1.0f + std::abs(want))) << x << "," << y << "," << v;
    int r, c;
    if (ref.index(x, y, r, c)) {
      EXPECT_EQ(is_lethal, r == 10 && c == 10);
    } else {
      EXPECT_FALSE(is_lethal);
      EXPECT_EQ(got, 0.5f);
    }
  }
  const Eigen::Vector2d lethal_centre = ref.position(10, 10);
  EXPECT_TRUE(vol->lethalAt(lethal_centre.x(), lethal_centre.y()));
}

TEST(CostVolume, HoldEdgeChargesTheNearestEdgeCellBeyondTheMap) {
  const GridGeometry geom = geometry();  // 0.5 m cells
  Grid learned(geom);
  Grid::Layer& cost = learned.add("cost", 0.0f);
  for (int c = 0; c < geom.cols; ++c)
    for (int r = 0; r < geom.rows; ++r) cost(r, c) = 0.01f * float(r) + 0.1f * float(c);
  Grid::Layer lethal = Grid::Layer::Zero(geom.rows, geom.cols);
  const Grid fused = fuseCostmaps(geom, &learned, &lethal, nullptr, FusionConfig());
  const auto paper = CostVolume::fromFused(fused, 0.5f);
  const auto held = CostVolume::fromFused(fused, 0.5f, true);
  EXPECT_FALSE(paper->holdsEdge());
  EXPECT_TRUE(held->holdsEdge());
  for (double far : {0.3, 2.0, 50.0}) {
    for (int r : {0, geom.rows - 1}) {  // beyond the +x / -x edges, along a column's centre
      const Eigen::Vector2d edge = fused.position(r, 2);
      const double x = edge.x() + (r == 0 ? 1.0 : -1.0) * (far + 0.25);
      EXPECT_FLOAT_EQ(paper->costAt(x, edge.y(), 1.0), 0.5f);
      EXPECT_NEAR(held->costAt(x, edge.y(), 1.0), fused.at("fused")(r, 2), 1e-5);
      EXPECT_FALSE(held->lethalAt(x, edge.y()));
    }
  }
  // Inside the map both agree.
  EXPECT_FLOAT_EQ(held->costAt(geom.center.x(), geom.center.y(), 1.0),
                  paper->costAt(geom.center.x(), geom.center.y(), 1.0));
}

TEST(CostVolume, RejectsBadInput) {
  GridGeometry geom = geometry();
  Grid::Layer a = Grid::Layer::Zero(geom.rows, geom.cols);
  EXPECT_THROW(CostVolume(geom, {1.0, 1.0}, {&a, &a}, nullptr, 0.5f), std::invalid_argument);
  EXPECT_THROW(CostVolume(geom, {1.0}, {&a, &a}, nullptr, 0.5f), std::invalid_argument);
  EXPECT_THROW(CostVolume(geom, {1.0}, {&a}, nullptr, std::nanf("")), std::invalid_argument);
  Grid::Layer small = Grid::Layer::Zero(2, 2);
  EXPECT_THROW(CostVolume(geom, {1.0}, {&small}, nullptr, 0.5f), std::invalid_argument);
  GridGeometry tiny = geom;
  tiny.rows = 1;
  Grid::Layer one = Grid::Layer::Zero(1, geom.cols);
  EXPECT_THROW(CostVolume(tiny, {1.0}, {&one}, nullptr, 0.5f), std::invalid_argument);
  Grid nothing(geom);
  EXPECT_THROW(CostVolume::fromFused(nothing, 0.5f), std::invalid_argument);
}

}  // namespace
}  // namespace hdif
