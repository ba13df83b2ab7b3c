// High model uncertainty as unknown (FusionConfig::uncertainty_unknown_above): off, a map with an
// `uncertainty` layer fuses bit for bit as without it; on, exactly the cells whose uncertainty is
// above the threshold (or not finite) are unknown to whichever unknown model is configured, i.e.
// the fusion equals the fusion of the same map with those learned cells NaN.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "hdif/fusion.hpp"

namespace hdif {
namespace {

const float kNan = std::numeric_limits<float>::quiet_NaN();
const float kInf = std::numeric_limits<float>::infinity();
const UnknownModel kModels[] = {UnknownModel::kConstant, UnknownModel::kExpected, UnknownModel::kRay};

// The rule, cell by cell, written out independently of uncertainUnknown's array expression.
bool aboveOrNotFinite(float u, double threshold) {
  return std::isnan(u) || std::isinf(u) || static_cast<double>(u) > threshold;
}

// Every layer of `a` in `b` in the same order with the same bits (NaN included).
void expectSameBits(const Grid& a, const Grid& b, const std::string& what) {
  ASSERT_EQ(a.layers(), b.layers()) << what;
  for (const std::string& name : a.layers()) {
    const Grid::Layer &la = a.at(name), &lb = b.at(name);
    ASSERT_EQ(la.size(), lb.size()) << what << " " << name;
    EXPECT_EQ(std::memcmp(la.data(), lb.data(), sizeof(float) * la.size()), 0) << what << " layer " << name;
  }
}

// `learned` with the cells the rule marks NaN in every learned layer (all but "uncertainty"), and
// the uncertainty layer left in place (the reference is fused with the option off).
Grid maskedByHand(const Grid& learned, double threshold, int* masked) {
  Grid out = learned;
  const Grid::Layer& u = learned.at("uncertainty");
  *masked = 0;
  for (int c = 0; c < learned.cols(); ++c)
    for (int r = 0; r < learned.rows(); ++r) {
      if (!aboveOrNotFinite(u(r, c), threshold)) continue;
      ++*masked;
      for (const std::string& name : learned.layers())
        if (name != "uncertainty") out.at(name)(r, c) = kNan;
    }
  return out;
}

Grid without(const Grid& grid, const std::string& dropped) {
  Grid out(grid.geometry());
  for (const std::string& name : grid.layers())
    if (name != dropped) out.add(name, grid.at(name));
  return out;
}

GridGeometry squareGeometry() {
  GridGeometry g;
  g.resolution = 0.5;
  g.rows = 12;
  g.cols = 12;
  g.center = {0.0, 0.0};
  return g;
}

// 12 x 12 at 0.5 m: known 0.2 on the left third, 0.3 in the middle, unknown on the right third
// (x2 at 3 m/s). Five known cells hold a confident-looking 0.9: four the heads disagree on (one
// NaN, one +inf, one -inf), one exactly at the threshold. Uncertainty 0.001 elsewhere, 0.5 where
// the cost is unknown (what CostmapPredictor publishes there).
const double kThreshold = static_cast<double>(0.005f);
const std::vector<std::pair<int, int>> kAbove = {{2, 1}, {5, 5}, {9, 6}, {3, 3}, {4, 2}};
const std::pair<int, int> kEqual = {6, 2};

Grid guessedMap(const GridGeometry& g) {
  Grid learned(g);
  for (const char* name : {"cost_v1.0", "cost_v3.0"}) {
    Grid::Layer& l = learned.add(name, 0.0f);
    const float scale = name[6] == '1' ? 1.0f : 2.0f;
    for (int c = 0; c < g.cols; ++c)
      for (int r = 0; r < g.rows; ++r) l(r, c) = c < 4 ? 0.2f * scale : (c < 8 ? 0.3f * scale : kNan);
    for (const auto& rc : kAbove) l(rc.first, rc.second) = 0.9f * scale;
    l(kEqual.first, kEqual.second) = 0.9f * scale;
  }
  Grid::Layer& u = learned.add("uncertainty", 0.001f);
  for (int c = 8; c < g.cols; ++c) u.col(c).setConstant(0.5f);
  u(2, 1) = 0.01f;
  u(5, 5) = 0.0051f;
  u(9, 6) = kNan;
  u(3, 3) = kInf;
  u(4, 2) = -kInf;
  u(kEqual.first, kEqual.second) = 0.005f;  // exactly the threshold: not above it
  return learned;
}

TEST(UncertaintyUnknown, MaskIsAboveTheThresholdOrNotFinite) {
  Grid::Layer u(1, 7);
  u << 0.004f, 0.005f, 0.0051f, kNan, kInf, -kInf, -1.0f;
  const auto mask = uncertainUnknown(u, kThreshold);
  const bool want[] = {false, false, true, true, true, true, false};
  for (int i = 0; i < 7; ++i) EXPECT_EQ(mask(0, i), want[i]) << i;
  // A threshold that is not a float is compared as given, not rounded to the nearest float.
  Grid::Layer v(1, 1);
  v << 0.1f;  // 0.100000001490116...
  EXPECT_TRUE(uncertainUnknown(v, 0.1)(0, 0));
  EXPECT_FALSE(uncertainUnknown(v, static_cast<double>(0.1f))(0, 0));
}

TEST(UncertaintyUnknown, OffByDefaultAndConfigChecked) {
  FusionConfig cfg;
  EXPECT_EQ(cfg.uncertainty_unknown_above, 0.0);
  EXPECT_EQ(cfg.uncertainty_layer, "uncertainty");
  EXPECT_FALSE(cfg.masksUncertainty());
  for (double off : {0.0, -0.01, std::nan("")}) {
    cfg.uncertainty_unknown_above = off;
    EXPECT_FALSE(cfg.masksUncertainty()) << off;
    EXPECT_NO_THROW(cfg.validate()) << off;
  }
  cfg.uncertainty_unknown_above = 0.01;
  EXPECT_TRUE(cfg.masksUncertainty());
  cfg.use_learned = false;  // the baseline has no learned cells to mask
  EXPECT_FALSE(cfg.masksUncertainty());
  cfg.use_learned = true;
  cfg.uncertainty_unknown_above = std::numeric_limits<double>::infinity();
  EXPECT_THROW(cfg.validate(), std::invalid_argument);
  cfg.uncertainty_unknown_above = 0.01;
  cfg.uncertainty_layer = "";
  EXPECT_THROW(cfg.validate(), std::invalid_argument);
}

// Off (0, negative, NaN), baseline mode, or on without the layer: bit for bit what the map fuses to
// without the layer, for every unknown model and floor.
TEST(UncertaintyUnknown, OffIsBitIdenticalOnAMapWithAnUncertaintyLayer) {
  const GridGeometry g = squareGeometry();
  const Grid with = guessedMap(g);
  const Grid plain = without(with, "uncertainty");
  Grid::Layer lethal = Grid::Layer::Zero(g.rows, g.cols);
  lethal(7, 3) = 1.0f;
  for (const UnknownModel model : kModels)
    for (const LearnedFloor floor : {LearnedFloor::kNone, LearnedFloor::kQuantile}) {
      FusionConfig cfg;
      cfg.unknown_model = model;
      cfg.learned_floor = floor;
      cfg.unknown_radius = 1.0;
      OutsideCosts want_outside, got_outside;
      const Grid want = fuseCostmaps(g, &plain, &lethal, nullptr, cfg, &want_outside);
      const std::string what = std::string(toString(model)) + "/" + toString(floor);
      for (double off : {0.0, -0.01, std::nan("")}) {
        cfg.uncertainty_unknown_above = off;
        expectSameBits(want, fuseCostmaps(g, &with, &lethal, nullptr, cfg, &got_outside), what + " off");
        EXPECT_EQ(got_outside, want_outside) << what;
      }
      cfg.uncertainty_unknown_above = kThreshold;  // on, but the map has no uncertainty layer
      expectSameBits(want, fuseCostmaps(g, &plain, &lethal, nullptr, cfg, &got_outside), what + " no layer");
      cfg.uncertainty_layer = "spread";  // on, the layer it names absent
      expectSameBits(want, fuseCostmaps(g, &with, &lethal, nullptr, cfg, &got_outside), what + " other name");
    }
  FusionConfig baseline;
  baseline.use_learned = false;
  const Grid want = fuseCostmaps(g, &plain, &lethal, nullptr, baseline);
  baseline.uncertainty_unknown_above = kThreshold;
  expectSameBits(want, fuseCostmaps(g, &with, &lethal, nullptr, baseline), "baseline");
}

// On: the fusion of the map equals the fusion of the map with the uncertain cells NaN by hand, for
// each unknown model; the known cells at or below the threshold keep their cost, the others take
// what the model gives unobserved ground there.
TEST(UncertaintyUnknown, ExactlyTheCellsAboveTheThresholdAreUnknownForEachModel) {
  const GridGeometry g = squareGeometry();
  const Grid with = guessedMap(g);
  int masked = 0;
  const Grid reference = maskedByHand(with, kThreshold, &masked);
  EXPECT_EQ(masked, static_cast<int>(kAbove.size()) + 4 * g.rows);  // the guesses and the unknown third
  for (const UnknownModel model : kModels) {
    FusionConfig cfg;
    cfg.unknown_model = model;
    cfg.unknown_radius = 0.5;  // one cell: the neighbours
    OutsideCosts want_outside, got_outside;
    const Grid want = fuseCostmaps(g, &reference, nullptr, nullptr, cfg, &want_outside);
    const Grid trusted = fuseCostmaps(g, &with, nullptr, nullptr, cfg);  // the option off
    cfg.uncertainty_unknown_above = kThreshold;
    const Grid got = fuseCostmaps(g, &with, nullptr, nullptr, cfg, &got_outside);
    const std::string what = toString(model);
    expectSameBits(want, got, what);
    EXPECT_EQ(got_outside, want_outside) << what;
    for (const char* layer : {"fused_v1.0", "fused_v3.0"}) {
      const float scale = layer[7] == '1' ? 1.0f : 2.0f;
      EXPECT_FLOAT_EQ(got.at(layer)(kEqual.first, kEqual.second), 0.9f * scale) << what;  // equal: trusted
      EXPECT_FLOAT_EQ(got.at(layer)(0, 0), trusted.at(layer)(0, 0)) << what;
      for (const auto& rc : kAbove) {
        const float v = got.at(layer)(rc.first, rc.second);
        EXPECT_NE(v, 0.9f * scale) << what << " " << rc.first << "," << rc.second;
        // constant: the paper's unknown cost; expected and ray: the known ground around / before it
        // (every guess sits inside a band of one cost, a cell away from the next band at most).
        if (model == UnknownModel::kConstant) {
          EXPECT_FLOAT_EQ(v, 0.5f) << layer;
        } else {
          EXPECT_LE(v, 0.3f * scale + 1e-6f) << what << " " << layer;
          EXPECT_GE(v, 0.2f * scale - 1e-6f) << what << " " << layer;
        }
      }
    }
  }
}

// Property over random maps (sizes, holes, lethal cells, speed layers with and without `cost`,
// uncertainties with NaN, +-inf and values exactly at the threshold, every model and floor, weights,
// margins, ray origins): on equals the hand-masked reference bit for bit, off equals the map
// without the layer bit for bit, and the outside costs agree too.
TEST(UncertaintyUnknown, RandomMapsMatchTheHandMaskedReference) {
  std::mt19937 rng(17);
  std::uniform_real_distribution<double> unit(0.0, 1.0);
  const float odd[] = {kNan, kInf, -kInf, 0.5f, 0.0f};
  for (int trial = 0; trial < 60; ++trial) {
    GridGeometry g;
    g.resolution = 0.5;
    g.rows = 2 + static_cast<int>(unit(rng) * 13);
    g.cols = 2 + static_cast<int>(unit(rng) * 13);
    Grid learned(g);
    std::vector<std::string> names = {"cost_v0.5", "cost_v2.0"};
    if (trial % 3 == 0) names.push_back("cost");
    for (const std::string& name : names) learned.add(name, 0.0f);
    Grid::Layer& u = learned.add("uncertainty", 0.0f);
    const double threshold = 0.001 + 0.014 * unit(rng);
    for (int c = 0; c < g.cols; ++c)
      for (int r = 0; r < g.rows; ++r) {
        const bool hole = unit(rng) < 0.3;
        for (const std::string& name : names) learned.at(name)(r, c) = hole ? kNan : static_cast<float>(unit(rng));
        const double pick = unit(rng);
        u(r, c) = pick < 0.1 ? odd[static_cast<int>(unit(rng) * 5)]
                             : (pick < 0.2 ? static_cast<float>(threshold) : static_cast<float>(0.02 * unit(rng)));
      }
    for (const std::string& name : names) learned.at(name)(0, 0) = 0.1f;  // a known, trusted cell in every layer
    u(0, 0) = 0.0f;
    Grid::Layer lethal(g.rows, g.cols);
    for (int i = 0; i < lethal.size(); ++i) lethal.data()[i] = unit(rng) < 0.1 ? 1.0f : (unit(rng) < 0.1 ? kNan : 0.0f);
    FusionConfig cfg;
    cfg.unknown_model = kModels[trial % 3];
    cfg.learned_floor = (trial / 3) % 2 ? LearnedFloor::kQuantile : LearnedFloor::kNone;
    cfg.unknown_radius = 2.0 * unit(rng);
    cfg.unknown_margin = trial % 4 ? 0.0 : 0.1;
    cfg.learned_weight = trial % 5 ? 1.0 : 10.0;
    cfg.scale_unknown = trial % 2 == 1;
    const Eigen::Vector2d origin(g.center.x() + (unit(rng) - 0.5) * g.rows * 0.5, g.center.y());
    const std::string what = "trial " + std::to_string(trial);
    int masked = 0;
    const Grid reference = maskedByHand(learned, threshold, &masked);
    OutsideCosts want_outside, got_outside;
    const Grid want = fuseCostmaps(g, &reference, &lethal, nullptr, cfg, &want_outside, &origin);
    const Grid off = fuseCostmaps(g, &learned, &lethal, nullptr, cfg, &got_outside, &origin);
    const Grid plain = without(learned, "uncertainty");
    expectSameBits(fuseCostmaps(g, &plain, &lethal, nullptr, cfg, nullptr, &origin), off, what + " off");
    cfg.uncertainty_unknown_above = threshold;
    const Grid on = fuseCostmaps(g, &learned, &lethal, nullptr, cfg, &got_outside, &origin);
    expectSameBits(want, on, what + " on");
    EXPECT_EQ(got_outside, want_outside) << what;
    EXPECT_EQ(static_cast<int>(uncertainUnknown(u, threshold).count()), masked) << what;
  }
}

}  // namespace
}  // namespace hdif
