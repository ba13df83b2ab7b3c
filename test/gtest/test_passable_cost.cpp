// The passable-cost bound (FusionConfig::passable_cost_cap, boundPassableCost, passableCostCap):
// the transform's properties (identity up to the knee, monotone, below the cap, never above the
// cost, contrast never widened); the fusion with it off is bit for bit the paper's, with it on every
// non-lethal cell, the unknown cost and the costs beyond the map are bounded and lethal cells stay
// lethal; and the guarantee itself on the rollout kernel: over random non-lethal ground as costly as
// one likes, driving towards the goal is cheaper than standing still.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "hdif/cost_volume.hpp"
#include "hdif/fusion.hpp"
#include "hdif/mppi.hpp"

namespace hdif {
namespace {

const float kNan = std::numeric_limits<float>::quiet_NaN();
const float kInf = std::numeric_limits<float>::infinity();
const UnknownModel kModels[] = {UnknownModel::kConstant, UnknownModel::kExpected, UnknownModel::kRay};

TEST(BoundPassableCost, IdentityUpToTheKneeThenBelowTheCap) {
  const float cap = 1.2f;
  for (float c : {-3.0f, -0.0f, 0.0f, 1e-30f, 0.1f, 0.4f, 0.6f}) EXPECT_EQ(boundPassableCost(c, cap), c) << c;
  EXPECT_TRUE(std::isnan(boundPassableCost(kNan, cap)));
  EXPECT_EQ(boundPassableCost(kInf, cap), cap);
  EXPECT_EQ(boundPassableCost(-kInf, cap), -kInf);  // not a cost the fusion produces; kept as it is
  // cap - (cap / 2)^2 / c above the knee: 1.2 - 0.36 / 3 = 1.08 for the cobbles' 3 at cap 1.2.
  EXPECT_FLOAT_EQ(boundPassableCost(3.0f, cap), 1.08f);
  EXPECT_FLOAT_EQ(boundPassableCost(1.2f, cap), 0.9f);
  EXPECT_LT(boundPassableCost(1e30f, cap), cap + 1e-6f);
  EXPECT_LE(boundPassableCost(std::numeric_limits<float>::max(), cap), cap);
}

// Over a dense sweep and random pairs, for caps over six orders of magnitude: monotone in float
// (no rounding inverts an order), strictly increasing where the costs differ by more than rounding,
// within [min(c, knee), cap], never above the cost, and the difference of two costs never widened.
TEST(BoundPassableCost, MonotoneBoundedAndNeverWidensADifference) {
  std::mt19937 rng(7);
  for (float cap : {1e-3f, 0.05f, 0.75f, 1.2f, 40.0f, 900.0f}) {
    const float knee = 0.5f * cap;
    float previous_cost = -kInf, previous = -kInf;
    for (int i = 0; i <= 200000; ++i) {
      const float c = -cap + 12.0f * cap * static_cast<float>(i) / 200000.0f;
      const float f = boundPassableCost(c, cap);
      ASSERT_GE(f, previous) << "cap " << cap << " at " << c << " after " << previous_cost;
      ASSERT_LE(f, cap) << c;
      ASSERT_GE(f, std::min(c, knee)) << c;
      ASSERT_LE(f, std::nextafter(c, kInf)) << c;  // f(c) <= c (equal below the knee); one ulp of rounding
      previous = f;
      previous_cost = c;
    }
    std::uniform_real_distribution<float> log_cost(-8.0f, 8.0f);
    for (int i = 0; i < 20000; ++i) {
      float a = cap * std::exp(log_cost(rng)), b = cap * std::exp(log_cost(rng));
      if (a > b) std::swap(a, b);
      const float fa = boundPassableCost(a, cap), fb = boundPassableCost(b, cap);
      ASSERT_LE(fa, fb) << a << " " << b;
      if (b > a * 1.001f && b < 1e3f * cap) {
        ASSERT_LT(fa, fb) << "cap " << cap << ": " << a << " " << b;
      }
      // Slope <= 1: f(b) - f(a) <= b - a, up to the rounding of the three values.
      ASSERT_LE(static_cast<double>(fb) - fa, (static_cast<double>(b) - a) + 4e-7 * (std::abs(b) + cap))
          << a << " " << b;
    }
  }
}

TEST(PassableCostCap, FromTheObjective) {
  MppiConfig c;
  c.vehicle.v_max = c.vehicle.v_des_max = 3.5;
  c.map_cost = MapCost::kPerDistance;
  c.map_cost_reference_speed = 3.5;
  // The Blue settings: a metre of any ground at most 0.7 x K_g = 3.5: 0.7 x 5 x 3.5 x 0.1 per step.
  EXPECT_DOUBLE_EQ(passableCostCap(c, 0.7), 0.7 * 5.0 * 3.5 * 0.1);
  c.map_weight = 2.0;  // the objective doubles every map cost: the cap halves
  EXPECT_DOUBLE_EQ(passableCostCap(c, 0.7), 0.7 * 5.0 * 3.5 * 0.1 / 2.0);
  c.map_weight = 1.0;
  // Per step: the speed is full throttle's mean from standstill over the horizon, 3.5 (1 - (1 - e^-5) / 5).
  c.map_cost = MapCost::kPerStep;
  const double mean = 3.5 * (1.0 - (1.0 - std::exp(-5.0)) / 5.0);
  EXPECT_NEAR(fullThrottleMeanSpeed(c), mean, 1e-12);
  EXPECT_DOUBLE_EQ(passableCostCap(c, 0.7), 0.7 * 5.0 * fullThrottleMeanSpeed(c) * 0.1);
  c.vehicle.v_max = 2.0;  // the slower of the setpoint cap and the vehicle's limit
  EXPECT_NEAR(fullThrottleMeanSpeed(c), mean * 2.0 / 3.5, 1e-12);
  for (double bad : {0.0, 1.0, -0.5, 1.5, std::nan("")}) EXPECT_THROW(passableCostCap(c, bad), std::invalid_argument);
  MppiConfig no_goal = c;
  no_goal.goal_weight = 0.0;
  EXPECT_THROW(passableCostCap(no_goal, 0.5), std::invalid_argument);
  MppiConfig no_map = c;
  no_map.map_weight = 0.0;
  EXPECT_THROW(passableCostCap(no_map, 0.5), std::invalid_argument);
  MppiConfig stopped = c;
  stopped.vehicle.v_des_max = 0.0;
  EXPECT_THROW(passableCostCap(stopped, 0.5), std::invalid_argument);
}

// fullThrottleMeanSpeed is what the solver's integrator makes of a full-throttle rollout.
TEST(PassableCostCap, FullThrottleMeanSpeedIsTheModelsRollout) {
  MppiConfig c;
  c.vehicle.v_max = c.vehicle.v_des_max = 3.0;
  for (double k_v : {0.5, 1.0, 3.0}) {
    c.vehicle.k_v = k_v;
    const BicycleModel model(c.vehicle);
    VehicleState s;
    for (int t = 0; t < c.horizon; ++t) s = model.step(s, Control{3.0, 0.0}, c.dt);
    EXPECT_NEAR(s.x / (c.horizon * c.dt), fullThrottleMeanSpeed(c), 1e-6 * 3.0) << k_v;
  }
}

TEST(PassableCostCap, FusionConfigOffByDefaultAndChecked) {
  FusionConfig cfg;
  EXPECT_EQ(cfg.passable_cost_cap, 0.0);
  EXPECT_FALSE(cfg.boundsPassableCost());
  for (double off : {0.0, -1.0, std::nan("")}) {
    cfg.passable_cost_cap = off;
    EXPECT_FALSE(cfg.boundsPassableCost()) << off;
    EXPECT_NO_THROW(cfg.validate()) << off;
  }
  cfg.passable_cost_cap = std::numeric_limits<double>::infinity();
  EXPECT_THROW(cfg.validate(), std::invalid_argument);
  cfg.passable_cost_cap = 1.2;
  EXPECT_TRUE(cfg.boundsPassableCost());
  EXPECT_NO_THROW(cfg.validate());
}

GridGeometry squareGeometry() {
  GridGeometry g;
  g.resolution = 0.5;
  g.rows = 14;
  g.cols = 12;
  g.center = {1.0, -0.5};
  return g;
}

// A random learned map with speed layers and the fallback, NaN holes, costs from 0 to 2 (x10 in the
// fused map: up to 20 per step), a lethal layer with lethal, free and unknown cells, and an external
// grid over part of it.
struct RandomInputs {
  Grid learned{squareGeometry()};
  Grid::Layer lethal;
  OccupancyGrid external;
};

RandomInputs randomInputs(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<float> cost(0.0f, 2.0f), u(0.0f, 1.0f);
  RandomInputs in;
  const GridGeometry g = squareGeometry();
  for (const char* name : {"cost_v1.0", "cost_v3.0", "cost"}) {
    Grid::Layer& l = in.learned.add(name, 0.0f);
    for (int i = 0; i < l.size(); ++i) l.data()[i] = u(rng) < 0.15f ? kNan : cost(rng);
  }
  in.lethal = Grid::Layer::Zero(g.rows, g.cols);
  for (int i = 0; i < in.lethal.size(); ++i) {
    const float p = u(rng);
    in.lethal.data()[i] = p < 0.1f ? 1.0f : (p < 0.2f ? kNan : 0.0f);
  }
  in.external.resolution = 0.5;
  in.external.width = 8;
  in.external.height = 8;
  in.external.origin_x = -2.0;
  in.external.origin_y = -3.0;
  in.external.data.resize(64);
  for (int8_t& v : in.external.data) v = static_cast<int8_t>(std::uniform_int_distribution<int>(-1, 100)(rng));
  return in;
}

FusionConfig experimentFusion(UnknownModel model) {
  FusionConfig cfg;
  cfg.learned_weight = 10.0;
  cfg.scale_unknown = true;
  cfg.unknown_model = model;
  return cfg;
}

void expectSameBits(const Grid& a, const Grid& b, const std::string& what) {
  ASSERT_EQ(a.layers(), b.layers()) << what;
  for (const std::string& name : a.layers())
    EXPECT_EQ(std::memcmp(a.at(name).data(), b.at(name).data(), sizeof(float) * a.at(name).size()), 0)
        << what << " layer " << name;
}

// Off (0, negative, NaN) is the paper's fusion bit for bit, for every unknown model, in learned and
// baseline mode, with and without the external grid.
TEST(PassableCostFusion, OffIsBitIdentical) {
  for (uint32_t seed = 1; seed <= 20; ++seed) {
    const RandomInputs in = randomInputs(seed);
    for (UnknownModel model : kModels)
      for (bool use_learned : {true, false})
        for (double off : {-1.0, std::nan("")}) {
          FusionConfig paper = experimentFusion(model);
          paper.use_learned = use_learned;
          FusionConfig with_off = paper;
          with_off.passable_cost_cap = off;
          OutsideCosts outside_a, outside_b;
          const Grid* learned = use_learned ? &in.learned : nullptr;
          const Grid a = fuseCostmaps(squareGeometry(), learned, &in.lethal, &in.external, paper, &outside_a);
          const Grid b = fuseCostmaps(squareGeometry(), learned, &in.lethal, &in.external, with_off, &outside_b);
          expectSameBits(a, b, "seed " + std::to_string(seed) + " " + toString(model));
          EXPECT_EQ(outside_a, outside_b);
          EXPECT_EQ(paper.effectiveUnknownCost(), with_off.effectiveUnknownCost());
        }
  }
}

// On: every cell that is not lethal is the paper's fused cost through boundPassableCost, bit for bit;
// lethal cells (the lethal layer's, and external occupancy at the threshold) stay lethal and keep
// lethal_cost on top; the costs beyond the map and the unknown cost are bounded the same way; and
// every cost the planner can read off the volume outside lethal cells is below the cap.
TEST(PassableCostFusion, OnBoundsEveryNonLethalCostAndKeepsLethalCellsLethal) {
  const float cap = 1.2f;
  int lethal_cells = 0, bounded_cells = 0;
  for (uint32_t seed = 1; seed <= 20; ++seed) {
    const RandomInputs in = randomInputs(seed);
    for (UnknownModel model : kModels)
      for (bool use_learned : {true, false}) {
        FusionConfig paper = experimentFusion(model);
        paper.use_learned = use_learned;
        FusionConfig bounded = paper;
        bounded.passable_cost_cap = cap;
        OutsideCosts outside_a, outside_b;
        const Grid* learned = use_learned ? &in.learned : nullptr;
        const Grid a = fuseCostmaps(squareGeometry(), learned, &in.lethal, &in.external, paper, &outside_a);
        const Grid b = fuseCostmaps(squareGeometry(), learned, &in.lethal, &in.external, bounded, &outside_b);
        ASSERT_EQ(a.layers(), b.layers());
        const Grid::Layer& lethal = b.at("lethal");
        EXPECT_EQ(std::memcmp(lethal.data(), a.at("lethal").data(), sizeof(float) * lethal.size()), 0);
        for (const std::string& name : b.layers()) {
          if (name.rfind("fused", 0) != 0) continue;
          for (int i = 0; i < lethal.size(); ++i) {
            const float off = a.at(name).data()[i], on = b.at(name).data()[i];
            if (lethal.data()[i] >= 0.5f) {
              ++lethal_cells;
              ASSERT_GE(on, static_cast<float>(bounded.lethal_cost)) << name << " " << i;
            } else {
              bounded_cells += off > 0.5f * cap;
              ASSERT_EQ(on, boundPassableCost(off, cap)) << name << " " << i << " seed " << seed;
              ASSERT_LE(on, cap);
            }
          }
        }
        ASSERT_EQ(outside_a.size(), outside_b.size());
        for (const auto& [name, cost] : outside_a) EXPECT_EQ(outside_b.at(name), boundPassableCost(cost, cap)) << name;
        EXPECT_EQ(static_cast<float>(bounded.effectiveUnknownCost()),
                  boundPassableCost(static_cast<float>(paper.effectiveUnknownCost()), cap));
        // The planner's volume: beyond the map (where it does not hold the edge cell's cost, which is
        // a lethal cell's where the edge is lethal) and on every non-lethal cell centre.
        const auto volume = CostVolume::fromFused(b, static_cast<float>(bounded.effectiveUnknownCost()),
                                                  bounded.holdsMapEdge(), &outside_b);
        if (!bounded.holdsMapEdge()) {
          for (double v : {0.0, 2.0, 5.0}) EXPECT_LE(volume->costAt(100.0, 100.0, v), cap);
        }
        for (int c = 0; c < b.cols(); ++c)
          for (int r = 0; r < b.rows(); ++r) {
            if (lethal(r, c) >= 0.5f) continue;
            const Eigen::Vector2d p = b.position(r, c);
            EXPECT_LE(volume->costAt(p.x(), p.y(), 2.0), cap) << r << ", " << c;
          }
      }
  }
  EXPECT_GT(lethal_cells, 1000);
  EXPECT_GT(bounded_cells, 1000);  // the maps do reach well above the knee
}

// The guarantee on the rollout kernel. The vehicle stands on ground of 0.4 per step, with random
// non-lethal ground from 0 to 100 per step from 1 m ahead, bounded with the cap passableCostCap sets;
// the goal 100 m straight ahead; from a standstill:
//   per distance: a straight rollout at any constant setpoint costs less than standing still, by at
//     least (1 - ratio) K_g x the distance it covers;
//   per step: the full-throttle rollout costs less than standing still, by at least
//     (1 - ratio) K_g x the distance it covers (and a slower one once its mean speed exceeds
//     ratio x full throttle's).
// Without the bound both objectives make standing still the cheapest on such ground.
double rolloutCost(const CostVolume& volume, const MppiConfig& cfg, double v_des, double* distance) {
  const BicycleStepper<float> stepper(cfg.vehicle, cfg.dt);
  std::vector<float> controls(static_cast<size_t>(cfg.horizon) * 2, 0.f);
  for (int t = 0; t < cfg.horizon; ++t) controls[2 * t] = static_cast<float>(v_des);
  RolloutTerms terms;
  terms.goal_x = 100.f;
  terms.goal_weight = static_cast<float>(cfg.goal_weight);
  terms.map_weight = static_cast<float>(cfg.map_weight);
  terms.per_distance = cfg.map_cost == MapCost::kPerDistance;
  terms.distance_scale = terms.per_distance ? static_cast<float>(1.0 / cfg.map_cost_reference_speed) : 1.f;
  RolloutResult out;
  rolloutCosts(volume, volume.frameAt(0.0, 0.0), stepper, VehicleState{}, controls.data(), 1, cfg.horizon, terms, &out);
  EXPECT_FALSE(out.blocked);
  const BicycleModel model(cfg.vehicle);
  VehicleState s;
  for (int t = 0; t < cfg.horizon; ++t) s = model.step(s, Control{v_des, 0.0}, cfg.dt);
  *distance = s.x;
  return out.cost;
}

TEST(PassableCostGuarantee, DrivingTowardsTheGoalBeatsStandingStillOnAnyNonLethalGround) {
  GridGeometry g;
  g.resolution = 0.2;
  g.rows = 150;
  g.cols = 40;
  g.center = {13.0, 0.0};
  std::mt19937 rng(11);
  std::uniform_real_distribution<float> cost(0.0f, 100.0f);
  for (int trial = 0; trial < 10; ++trial) {
    Grid learned(g);
    Grid::Layer& l = learned.add("cost", 0.0f);
    for (int c = 0; c < g.cols; ++c)
      for (int r = 0; r < g.rows; ++r) l(r, c) = learned.position(r, c).x() < 1.0 ? 0.4f : cost(rng);
    for (MapCost objective : {MapCost::kPerStep, MapCost::kPerDistance}) {
      MppiConfig cfg;
      cfg.vehicle.v_max = cfg.vehicle.v_des_max = 3.5;
      cfg.map_cost = objective;
      cfg.map_cost_reference_speed = 3.5;
      cfg.map_weight = trial % 2 ? 1.0 : 1.7;
      for (double ratio : {0.3, 0.7, 0.95}) {
        FusionConfig fc;
        fc.hold_map_edge = true;
        fc.passable_cost_cap = passableCostCap(cfg, ratio);
        const Grid fused = fuseCostmaps(g, &learned, nullptr, nullptr, fc);
        const auto volume = CostVolume::fromFused(fused, static_cast<float>(fc.effectiveUnknownCost()), true);
        double d0 = 0.0;
        const double stand = rolloutCost(*volume, cfg, 0.0, &d0);
        const double top = cfg.vehicle.v_des_max;
        const std::vector<double> setpoints =
            objective == MapCost::kPerDistance ? std::vector<double>{0.2, 1.0, 2.0, top} : std::vector<double>{top};
        for (double v : setpoints) {
          double d = 0.0;
          const double go = rolloutCost(*volume, cfg, v, &d);
          EXPECT_LT(go - stand, -(1.0 - ratio) * cfg.goal_weight * d * 0.999)
              << toString(objective) << " ratio " << ratio << " v " << v << " trial " << trial;
        }
      }
      // The paper's fusion of the same ground: standing still is cheaper than full throttle.
      const Grid paper = fuseCostmaps(g, &learned, nullptr, nullptr, FusionConfig());
      const auto volume = CostVolume::fromFused(paper, 0.5f, true);
      double d = 0.0;
      EXPECT_GT(rolloutCost(*volume, cfg, cfg.vehicle.v_des_max, &d), rolloutCost(*volume, cfg, 0.0, &d))
          << toString(objective);
    }
  }
}

}  // namespace
}  // namespace hdif
