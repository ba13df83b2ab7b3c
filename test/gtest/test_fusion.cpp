// Fusion of learned + lethal + external occupancy with unknowns; speed layers and the learned
// cost at an arbitrary speed; the MPPI cost volume agrees with both.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "hdif/cost_volume.hpp"
#include "hdif/fusion.hpp"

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
  EXPECT_EQ(g.valueAt(9.5, 2.5), 2);    // grid (2, 0)
  EXPECT_EQ(g.valueAt(8.5, 0.5), 3);    // grid (0, 1)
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

// Brute force of the expected unknown model at cell (r, c): the mean of the finite, non-lethal
// cells within +-radius, else of all of them.
double expectedAt(const Grid::Layer& layer, const Grid::Layer* lethal, int r, int c, int radius) {
  double sum = 0, n = 0, all_sum = 0, all_n = 0;
  for (int j = 0; j < layer.cols(); ++j)
    for (int i = 0; i < layer.rows(); ++i) {
      const float v = layer(i, j);
      if (!std::isfinite(v) || (lethal && (*lethal)(i, j) >= 0.5f)) continue;
      all_sum += v;
      ++all_n;
      if (std::abs(i - r) <= radius && std::abs(j - c) <= radius) {
        sum += v;
        ++n;
      }
    }
  return n > 0 ? sum / n : all_sum / all_n;
}

// Against brute force on random layers with random holes, lethal cells and radii (including
// holes with no known neighbour within the radius, which fall back to the whole map's mean).
TEST(FillExpected, MatchesBruteForce) {
  std::mt19937 rng(4);
  std::uniform_real_distribution<float> cost(0.f, 1.f), u(0.f, 1.f);
  for (int trial = 0; trial < 40; ++trial) {
    const int rows = 3 + static_cast<int>(u(rng) * 20), cols = 3 + static_cast<int>(u(rng) * 20);
    const float hole_rate = u(rng);
    Grid::Layer layer(rows, cols), lethal(rows, cols);
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r) {
        layer(r, c) = u(rng) < hole_rate ? kNan : cost(rng);
        const float l = u(rng);
        lethal(r, c) = l < 0.1f ? 1.f : (l < 0.2f ? kNan : 0.f);
      }
    layer(0, 0) = 0.5f;  // at least one known, non-lethal cell
    lethal(0, 0) = 0.f;
    const int radius = static_cast<int>(u(rng) * 4);
    const float margin = trial % 2 ? 0.f : 0.25f;
    Grid::Layer filled = layer;
    const float global = fillExpected(filled, &lethal, radius, margin);
    EXPECT_NEAR(global, expectedAt(layer, &lethal, -100, -100, 0) + margin, 1e-5);
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r) {
        if (std::isfinite(layer(r, c))) {
          EXPECT_EQ(filled(r, c), layer(r, c));  // known cells are left alone
        } else {
          EXPECT_NEAR(filled(r, c), expectedAt(layer, &lethal, r, c, radius) + margin, 1e-5)
              << "trial " << trial << " cell " << r << "," << c;
        }
      }
  }
  // Nothing known: nothing changes, NaN returned.
  Grid::Layer empty = Grid::Layer::Constant(4, 4, kNan);
  EXPECT_TRUE(std::isnan(fillExpected(empty, nullptr, 1, 0.f)));
  EXPECT_TRUE(std::isnan(empty(2, 2)));
  EXPECT_THROW(fillExpected(empty, nullptr, -1, 0.f), std::invalid_argument);
}

// 12 x 12 cells at 0.5 m: known 0.2 on the left third, 0.6 on the middle, unknown (NaN) on the
// right third, with a lethal stripe that is known at cost 9.
Grid partlyKnown(const GridGeometry& g) {
  Grid learned(g);
  for (const char* name : {"cost_v1.0", "cost_v3.0"}) {
    Grid::Layer& l = learned.add(name, 0.0f);
    const float scale = name[6] == '1' ? 1.0f : 2.0f;
    for (int c = 0; c < g.cols; ++c)
      for (int r = 0; r < g.rows; ++r) l(r, c) = c < 4 ? 0.2f * scale : (c < 8 ? 0.3f * scale : kNan);
  }
  return learned;
}

GridGeometry squareGeometry() {
  GridGeometry g;
  g.resolution = 0.5;
  g.rows = 12;
  g.cols = 12;
  g.center = {0.0, 0.0};
  return g;
}

TEST(UnknownModel, ConstantIsThePaperAndTheDefault) {
  EXPECT_EQ(FusionConfig().unknown_model, UnknownModel::kConstant);
  EXPECT_EQ(parseUnknownModel("constant"), UnknownModel::kConstant);
  EXPECT_EQ(parseUnknownModel("expected"), UnknownModel::kExpected);
  EXPECT_STREQ(toString(UnknownModel::kExpected), "expected");
  EXPECT_THROW(parseUnknownModel("mean"), std::invalid_argument);
  const GridGeometry g = squareGeometry();
  const Grid learned = partlyKnown(g);
  FusionConfig constant;
  constant.unknown_model = UnknownModel::kConstant;
  constant.unknown_margin = 0.3;  // ignored by the constant model
  OutsideCosts outside{{"stale", 1.f}};
  const Grid a = fuseCostmaps(g, &learned, nullptr, nullptr, FusionConfig());
  const Grid b = fuseCostmaps(g, &learned, nullptr, nullptr, constant, &outside);
  EXPECT_TRUE(outside.empty());  // cleared: the constant model charges unknown_cost beyond the map
  for (const std::string& name : a.layers()) {
    const Grid::Layer& la = a.at(name);
    const Grid::Layer& lb = b.at(name);
    EXPECT_TRUE(((la.array() == lb.array()) || (la.array().isNaN() && lb.array().isNaN())).all()) << name;
  }
  EXPECT_FLOAT_EQ(a.at("fused_v1.0")(3, 10), 0.5f);  // the paper's unknown cost
  const auto volume = CostVolume::fromFused(b, 0.5f, false, &outside);
  EXPECT_FALSE(volume->outsideBySpeed());
  EXPECT_FLOAT_EQ(volume->costAt(100.0, 0.0, 1.0), 0.5f);
}

TEST(UnknownModel, ExpectedIsTheLocalMeanOfKnownNonLethalGround) {
  const GridGeometry g = squareGeometry();
  const Grid learned = partlyKnown(g);
  Grid::Layer lethal = Grid::Layer::Zero(g.rows, g.cols);
  FusionConfig cfg;
  cfg.unknown_model = UnknownModel::kExpected;
  cfg.unknown_radius = 1.0;  // 2 cells
  // Row 5 of the middle third is lethal and known at an absurd cost: it must not enter any mean,
  // and it stays lethal.
  Grid with_rock = learned;
  for (const char* name : {"cost_v1.0", "cost_v3.0"})
    for (int c = 4; c < 8; ++c) with_rock.at(name)(5, c) = 9.0f;
  for (int c = 4; c < 8; ++c) lethal(5, c) = 1.0f;
  OutsideCosts outside;
  const Grid fused = fuseCostmaps(g, &with_rock, &lethal, nullptr, cfg, &outside);
  const Grid::Layer& f1 = fused.at("fused_v1.0");
  const Grid::Layer& f3 = fused.at("fused_v3.0");
  EXPECT_FLOAT_EQ(f1(0, 9), 0.3f);                           // next to the middle third only
  EXPECT_FLOAT_EQ(f3(0, 9), 0.6f);                           // per speed layer
  EXPECT_FLOAT_EQ(f1(5, 4), 9.0f + float(cfg.lethal_cost));  // a known lethal cell: as before
  for (int c = 8; c < 12; ++c)
    for (int r = 0; r < g.rows; ++r) {
      const double want = expectedAt(with_rock.at("cost_v1.0"), &lethal, r, c, 2);
      EXPECT_NEAR(f1(r, c), want, 1e-6) << r << "," << c;
      EXPECT_LT(f1(r, c), 1.0f);  // the rock's 9 never leaks in
    }
  // A lethal unknown cell stays lethal whatever the model says.
  Grid::Layer lethal_hole = lethal;
  lethal_hole(2, 10) = 1.0f;
  const Grid rocky = fuseCostmaps(g, &with_rock, &lethal_hole, nullptr, cfg, &outside);
  EXPECT_GE(rocky.at("fused_v1.0")(2, 10), float(cfg.lethal_cost));
  const auto volume = CostVolume::fromFused(rocky, 0.5f, false, &outside);
  const Eigen::Vector2d hole = rocky.position(2, 10);
  EXPECT_TRUE(volume->lethalAt(hole.x(), hole.y()));
  // Beyond the map: the mean of every known, non-lethal cell of that speed, blended in speed.
  ASSERT_EQ(outside.size(), 3u);  // fused_v1.0, fused_v3.0, fused
  const double mean1 = expectedAt(with_rock.at("cost_v1.0"), &lethal, -100, -100, 0);
  const double mean3 = expectedAt(with_rock.at("cost_v3.0"), &lethal, -100, -100, 0);
  EXPECT_NEAR(mean1, (48 * 0.2 + 44 * 0.3) / 92, 1e-6);  // the 4 lethal cells left out
  EXPECT_NEAR(outside.at("fused_v1.0"), mean1, 1e-6);
  EXPECT_NEAR(outside.at("fused_v3.0"), mean3, 1e-6);
  EXPECT_TRUE(volume->outsideBySpeed());
  EXPECT_NEAR(volume->costAt(100.0, 0.0, 1.0), mean1, 1e-6);
  EXPECT_NEAR(volume->costAt(100.0, 0.0, 2.0), 0.5 * (mean1 + mean3), 1e-6);
  EXPECT_NEAR(volume->costAt(-100.0, 7.0, 5.0), mean3, 1e-6);
  EXPECT_FALSE(volume->lethalAt(100.0, 0.0));
  // hold_map_edge still wins beyond the map.
  const auto held = CostVolume::fromFused(rocky, 0.5f, true, &outside);
  const Eigen::Vector2d edge = rocky.position(0, 0);
  EXPECT_NEAR(held->costAt(edge.x() + 5.0, edge.y(), 1.0), rocky.at("fused_v1.0")(0, 0), 1e-6);
}

TEST(UnknownModel, FallbackMarginAndWeights) {
  const GridGeometry g = squareGeometry();
  const Grid learned = partlyKnown(g);
  FusionConfig cfg;
  cfg.unknown_model = UnknownModel::kExpected;
  cfg.unknown_radius = 0.5;  // 1 cell: the far right columns see no known cell
  cfg.unknown_margin = 0.1;
  OutsideCosts outside;
  const Grid fused = fuseCostmaps(g, &learned, nullptr, nullptr, cfg, &outside);
  EXPECT_NEAR(fused.at("fused_v1.0")(6, 8), 0.3 + 0.1, 1e-6);    // local mean + margin
  EXPECT_NEAR(fused.at("fused_v1.0")(6, 11), 0.25 + 0.1, 1e-6);  // no known cell near: the map's mean
  EXPECT_NEAR(outside.at("fused_v1.0"), 0.25 + 0.1, 1e-6);
  // learned_weight scales the expected cost like any learned cost, margin included; scale_unknown
  // changes nothing here (it only scales the constant unknown cost).
  for (bool scale_unknown : {false, true}) {
    FusionConfig weighted = cfg;
    weighted.learned_weight = 10.0;
    weighted.scale_unknown = scale_unknown;
    OutsideCosts o;
    const Grid w = fuseCostmaps(g, &learned, nullptr, nullptr, weighted, &o);
    EXPECT_NEAR(w.at("fused_v1.0")(6, 8), 10 * (0.3 + 0.1), 1e-5);
    EXPECT_NEAR(w.at("fused_v1.0")(6, 1), 10 * 0.2, 1e-5);
    EXPECT_NEAR(o.at("fused_v1.0"), 10 * (0.25 + 0.1), 1e-5);
  }
  // A layer with nothing known keeps the constant model's value, scaled with scale_unknown.
  Grid blind(g);
  blind.add("cost", kNan);
  for (bool scale_unknown : {false, true}) {
    FusionConfig weighted = cfg;
    weighted.learned_weight = 10.0;
    weighted.scale_unknown = scale_unknown;
    OutsideCosts o;
    const Grid w = fuseCostmaps(g, &blind, nullptr, nullptr, weighted, &o);
    const float constant = scale_unknown ? 5.0f : 0.5f;
    EXPECT_FLOAT_EQ(w.at("fused")(3, 3), constant);
    EXPECT_FLOAT_EQ(o.at("fused"), constant);
  }
  // The baseline (learned cost off) never uses the model.
  FusionConfig baseline = cfg;
  baseline.use_learned = false;
  OutsideCosts o;
  const Grid b = fuseCostmaps(g, &learned, nullptr, nullptr, baseline, &o);
  EXPECT_TRUE(o.empty());
  EXPECT_FLOAT_EQ(b.at("fused")(3, 3), 0.5f);
  // Bad parameters are named.
  FusionConfig bad = cfg;
  bad.unknown_margin = -0.1;
  EXPECT_THROW(bad.validate(), std::invalid_argument);
  bad = cfg;
  bad.unknown_radius = std::nan("");
  EXPECT_THROW(bad.validate(), std::invalid_argument);
}

TEST(CostVolume, OutsideCostsAreValidated) {
  GridGeometry geom = geometry();
  Grid::Layer a = Grid::Layer::Zero(geom.rows, geom.cols);
  const std::vector<float> two{0.1f, 0.2f}, one{0.1f}, bad{std::nanf("")};
  EXPECT_THROW(CostVolume(geom, {1.0}, {&a}, nullptr, 0.5f, false, &two), std::invalid_argument);
  EXPECT_THROW(CostVolume(geom, {1.0}, {&a}, nullptr, 0.5f, false, &bad), std::invalid_argument);
  const CostVolume single(geom, {1.0}, {&a}, nullptr, 0.5f, false, &one);
  EXPECT_FLOAT_EQ(single.costAt(100.0, 0.0, 3.0), 0.1f);
}

// subtractFloor against a sort of the usable cells, on random layers with unknown and lethal cells.
TEST(LearnedFloor, SubtractFloorMatchesSorting) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<float> cost(0.0f, 2.0f);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int trial = 0; trial < 40; ++trial) {
    const int rows = 1 + trial % 9, cols = 1 + (trial * 7) % 11;
    Grid::Layer layer(rows, cols), lethal = Grid::Layer::Zero(rows, cols);
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r) {
        layer(r, c) = unit(rng) < 0.2 ? kNan : cost(rng);
        lethal(r, c) = unit(rng) < 0.1 ? 1.0f : 0.0f;
      }
    const double q = trial == 0 ? 0.0 : (trial == 1 ? 1.0 : unit(rng));
    std::vector<float> usable;
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r)
        if (std::isfinite(layer(r, c)) && lethal(r, c) < 0.5f) usable.push_back(layer(r, c));
    Grid::Layer out = layer;
    const float floor = subtractFloor(out, &lethal, q);
    if (usable.empty()) {
      EXPECT_TRUE(std::isnan(floor));
      continue;
    }
    std::sort(usable.begin(), usable.end());
    const float want = usable[static_cast<size_t>(std::floor(q * (usable.size() - 1)))];
    EXPECT_EQ(floor, want) << "trial " << trial;
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r) {
        if (!std::isfinite(layer(r, c))) {
          EXPECT_TRUE(std::isnan(out(r, c)));
          continue;
        }
        EXPECT_EQ(out(r, c), std::max(layer(r, c) - want, 0.0f)) << "trial " << trial;  // lethal cells too
      }
  }
  Grid::Layer empty = Grid::Layer::Constant(3, 3, kNan);
  EXPECT_TRUE(std::isnan(subtractFloor(empty, nullptr, 0.5)));
  EXPECT_THROW(subtractFloor(empty, nullptr, 1.5), std::invalid_argument);
  EXPECT_THROW(subtractFloor(empty, nullptr, -0.1), std::invalid_argument);
  Grid::Layer small(2, 2);
  EXPECT_THROW(subtractFloor(empty, &small, 0.5), std::invalid_argument);
}

TEST(LearnedFloor, NoneIsThePaperAndTheDefault) {
  EXPECT_EQ(FusionConfig().learned_floor, LearnedFloor::kNone);
  EXPECT_EQ(parseLearnedFloor("none"), LearnedFloor::kNone);
  EXPECT_EQ(parseLearnedFloor("quantile"), LearnedFloor::kQuantile);
  EXPECT_STREQ(toString(LearnedFloor::kQuantile), "quantile");
  EXPECT_THROW(parseLearnedFloor("min"), std::invalid_argument);
  FusionConfig bad;
  bad.learned_floor_quantile = 1.5;
  EXPECT_THROW(bad.validate(), std::invalid_argument);
  const GridGeometry g = squareGeometry();
  const Grid learned = partlyKnown(g);
  FusionConfig cfg;
  cfg.learned_floor_quantile = 0.9;  // ignored while the floor is off
  const Grid fused = fuseCostmaps(g, &learned, nullptr, nullptr, cfg);
  EXPECT_FLOAT_EQ(fused.at("fused_v1.0")(0, 0), 0.2f);
  EXPECT_FLOAT_EQ(fused.at("fused_v3.0")(0, 6), 0.6f);
  EXPECT_FLOAT_EQ(fused.at("fused_v3.0")(0, 9), float(cfg.unknown_cost));
}

TEST(LearnedFloor, EachSpeedLayerFromItsOwnFloorBeforeWeightAndUnknownModel) {
  const GridGeometry g = squareGeometry();
  Grid learned = partlyKnown(g);  // v1: 0.2 | 0.3 | NaN, v3: 0.4 | 0.6 | NaN
  // A lethal stripe known at a cost below every other: it must not set the floor.
  Grid::Layer lethal = Grid::Layer::Zero(g.rows, g.cols);
  for (const char* name : {"cost_v1.0", "cost_v3.0"})
    for (int c = 0; c < 8; ++c) learned.at(name)(5, c) = 0.01f;
  for (int c = 0; c < 8; ++c) lethal(5, c) = 1.0f;
  FusionConfig cfg;
  cfg.learned_floor = LearnedFloor::kQuantile;
  cfg.learned_floor_quantile = 0.0;  // the minimum of the usable cells
  cfg.learned_weight = 10.0;
  Grid fused = fuseCostmaps(g, &learned, &lethal, nullptr, cfg);
  EXPECT_NEAR(fused.at("fused_v1.0")(0, 0), 0.0, 1e-6);
  EXPECT_NEAR(fused.at("fused_v1.0")(0, 6), 10 * 0.1, 1e-5);
  EXPECT_NEAR(fused.at("fused_v3.0")(0, 0), 0.0, 1e-6);
  EXPECT_NEAR(fused.at("fused_v3.0")(0, 6), 10 * 0.2, 1e-5);
  EXPECT_NEAR(fused.at("fused_v1.0")(5, 0), cfg.lethal_cost, 1e-3);        // lethal: 0.01 - 0.2 clamps to 0
  EXPECT_FLOAT_EQ(fused.at("fused_v1.0")(0, 9), float(cfg.unknown_cost));  // constant unknown: as before
  // The expected unknown model fills with the floored costs: the local mean of 0.1 (v1), and beyond
  // the map the mean of every usable floored cell.
  cfg.unknown_model = UnknownModel::kExpected;
  cfg.unknown_radius = 1.0;
  OutsideCosts outside;
  fused = fuseCostmaps(g, &learned, &lethal, nullptr, cfg, &outside);
  EXPECT_NEAR(fused.at("fused_v1.0")(0, 9), 10 * 0.1, 1e-5);
  EXPECT_NEAR(fused.at("fused_v3.0")(0, 9), 10 * 0.2, 1e-5);
  EXPECT_NEAR(outside.at("fused_v1.0"), 10 * (44 * 0.1) / 88, 1e-5);
}

// The ray model against a walk down each cell's chain of predecessors (the cell one ring nearer
// the origin on the rounded line to it), on random layers with unknown and lethal cells.
float rayReference(const Grid::Layer& layer, const Grid::Layer& lethal, int r, int c, int ro, int co) {
  while (true) {
    if (std::isfinite(layer(r, c)) && lethal(r, c) < 0.5f) return layer(r, c);
    const int k = std::max(std::abs(r - ro), std::abs(c - co));
    if (k == 0) return kNan;
    const double shrink = static_cast<double>(k - 1) / k;
    r = ro + static_cast<int>(std::lround((r - ro) * shrink));
    c = co + static_cast<int>(std::lround((c - co) * shrink));
  }
}

TEST(FillAlongRays, MatchesThePredecessorWalk) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> cost(0.0f, 2.0f);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  for (int trial = 0; trial < 40; ++trial) {
    const int rows = 1 + trial % 13, cols = 1 + (trial * 5) % 17;
    const int ro = static_cast<int>(unit(rng) * rows), co = static_cast<int>(unit(rng) * cols);
    Grid::Layer layer(rows, cols), lethal = Grid::Layer::Zero(rows, cols);
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r) {
        layer(r, c) = unit(rng) < 0.5 ? kNan : cost(rng);
        lethal(r, c) = unit(rng) < 0.1 ? 1.0f : 0.0f;
      }
    Grid::Layer out = layer;
    const int filled = fillAlongRays(out, &lethal, ro, co, 0.25f);
    int want_filled = 0;
    for (int c = 0; c < cols; ++c)
      for (int r = 0; r < rows; ++r) {
        if (std::isfinite(layer(r, c))) {
          EXPECT_EQ(out(r, c), layer(r, c));  // known cells, lethal ones too, untouched
          continue;
        }
        const float want = rayReference(layer, lethal, r, c, ro, co);
        if (std::isnan(want)) {
          EXPECT_TRUE(std::isnan(out(r, c))) << "trial " << trial << " cell " << r << "," << c;
        } else {
          ++want_filled;
          EXPECT_EQ(out(r, c), want + 0.25f) << "trial " << trial << " cell " << r << "," << c;
        }
      }
    EXPECT_EQ(filled, want_filled);
  }
  Grid::Layer l = Grid::Layer::Constant(3, 3, kNan), small(2, 2);
  EXPECT_THROW(fillAlongRays(l, nullptr, 3, 0, 0.f), std::invalid_argument);
  EXPECT_THROW(fillAlongRays(l, nullptr, 0, -1, 0.f), std::invalid_argument);
  EXPECT_THROW(fillAlongRays(l, &small, 1, 1, 0.f), std::invalid_argument);
  EXPECT_EQ(fillAlongRays(l, nullptr, 1, 1, 0.f), 0);  // nothing known: nothing filled
}

TEST(FillAlongRays, ContinuesWhatTheViewEndsWithAlongEachRay) {
  // 21 x 21, origin in the middle; known within 5 cells of it: a corridor along the origin's row
  // (cols) at 0.1, 1.0 elsewhere; a known lethal cell on the corridor at 4 cells with a cost of 9.
  Grid::Layer layer = Grid::Layer::Constant(21, 21, kNan), lethal = Grid::Layer::Zero(21, 21);
  for (int c = 5; c <= 15; ++c)
    for (int r = 5; r <= 15; ++r) layer(r, c) = std::abs(r - 10) <= 1 ? 0.1f : 1.0f;
  layer(10, 14) = 9.0f;
  lethal(10, 14) = 1.0f;
  fillAlongRays(layer, &lethal, 10, 10, 0.0f);
  for (int c = 16; c <= 20; ++c) {
    EXPECT_FLOAT_EQ(layer(10, c), 0.1f) << c;  // the corridor goes on, past the rock too
    EXPECT_FLOAT_EQ(layer(10, 20 - c), 0.1f) << c;
    EXPECT_FLOAT_EQ(layer(0, c), 1.0f) << c;  // the ground beside it too
  }
  EXPECT_FLOAT_EQ(layer(10, 14), 9.0f);  // a known cell keeps its value
}

TEST(UnknownModel, RayContinuesTheTrailAndHoldsTheMapEdge) {
  const GridGeometry g = squareGeometry();  // 12 x 12 at 0.5 m around (0, 0)
  Grid learned(g);
  for (const char* name : {"cost_v1.0", "cost_v3.0"}) {
    Grid::Layer& l = learned.add(name, kNan);
    const float scale = name[6] == '1' ? 1.0f : 2.0f;
    for (int c = 0; c < g.cols; ++c)
      for (int r = 0; r < g.rows; ++r) {
        const Eigen::Vector2d p = learned.position(r, c);
        if (p.norm() < 2.0) l(r, c) = (std::abs(p.y()) < 0.6 ? 0.1f : 0.5f) * scale;  // known near the vehicle only
      }
  }
  FusionConfig cfg;
  cfg.unknown_model = UnknownModel::kRay;
  EXPECT_EQ(parseUnknownModel("ray"), UnknownModel::kRay);
  EXPECT_STREQ(toString(UnknownModel::kRay), "ray");
  EXPECT_TRUE(cfg.holdsMapEdge());
  const Eigen::Vector2d vehicle(0.0, 0.0);
  OutsideCosts outside;
  const Grid fused = fuseCostmaps(g, &learned, nullptr, nullptr, cfg, &outside, &vehicle);
  int r, c;
  ASSERT_TRUE(fused.index(2.8, 0.1, r, c));  // straight ahead, past the known view: the trail
  EXPECT_FLOAT_EQ(fused.at("fused_v1.0")(r, c), 0.1f);
  EXPECT_FLOAT_EQ(fused.at("fused_v3.0")(r, c), 0.2f);
  ASSERT_TRUE(fused.index(2.0, 2.0, r, c));  // off to the side: the ground beside the trail
  EXPECT_FLOAT_EQ(fused.at("fused_v1.0")(r, c), 0.5f);
  // Beyond the map the planner holds the edge, i.e. the trail goes on ahead.
  const auto volume = CostVolume::fromFused(fused, 0.5f, cfg.holdsMapEdge(), &outside);
  EXPECT_NEAR(volume->costAt(10.0, 0.1, 1.0), 0.1, 1e-6);
  EXPECT_NEAR(volume->costAt(10.0, 10.0, 3.0), 1.0, 1e-6);
  // The expected model on the same map: the unseen trail costs the view's mean, dearer.
  cfg.unknown_model = UnknownModel::kExpected;
  const Grid mean = fuseCostmaps(g, &learned, nullptr, nullptr, cfg, &outside, &vehicle);
  ASSERT_TRUE(mean.index(2.8, 0.1, r, c));
  EXPECT_GT(mean.at("fused_v1.0")(r, c), 0.2f);
}

}  // namespace
}  // namespace hdif
