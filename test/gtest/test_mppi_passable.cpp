// MPPI in front of costly but passable ground, in closed loop with the bicycle model: a corridor
// of cheap ground with a full-width band of costly, non-lethal ground across it and the goal far
// beyond, at the experiments' learned weight 10. With the paper's objective the vehicle stops in
// front of the band (the stall the large-scale Blue runs showed before its cobbles); with the
// passable-cost bound (FusionConfig::passable_cost_cap from passableCostCap) it crosses, also from a
// standstill in front of it, and still takes a cheap gap beside the way through the band; so it does
// with the goal weight raised over the unavoidable cost (MppiConfig::unavoidable_cost_margin), which
// leaves the map's costs as they are.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <memory>
#include <string>

#include "hdif/cost_volume.hpp"
#include "hdif/fusion.hpp"
#include "hdif/lethal.hpp"
#include "hdif/mppi.hpp"

namespace hdif {
namespace {

// The corridor: x from -5 to 75 m, |y| < 6 m, at 0.1 m; the vehicle starts at the origin facing +x.
GridGeometry corridorGeometry() {
  GridGeometry g;
  g.resolution = 0.1;
  g.rows = 800;
  g.cols = 120;
  g.center = {35.0, 0.0};
  g.frame_id = "odom";
  return g;
}

// Layer `name` of `grid` set to fn(x, y) at every cell.
void fillLayer(Grid& grid, const std::string& name, const std::function<float(double, double)>& fn) {
  Grid::Layer& l = grid.add(name, 0.0f);
  for (int c = 0; c < grid.cols(); ++c)
    for (int r = 0; r < grid.rows(); ++r) {
      const Eigen::Vector2d p = grid.position(r, c);
      l(r, c) = fn(p.x(), p.y());
    }
}

// The ground the model rates, on its 0..1 scale (x 10 in the fused map, learned_weight 10).
constexpr float kCheapGround = 0.04f;   // 0.4 per step: the fine gravel
constexpr float kCostlyGround = 0.30f;  // 3 per step: the cobbles
constexpr double kBandStart = 8.0, kBandEnd = 20.0;
constexpr double kGoalX = 60.0;

bool inBand(double x) { return x > kBandStart && x < kBandEnd; }

// The fused volume: the learned cost `learned(x, y)`, walls 1 m high beyond |y| = 5.5 m (the trail's
// edges; lethal, inflated 0.6 m), fused as the experiments fuse (learned_weight 10, scale_unknown,
// the ray unknown model; every cell known here) with the passable-cost bound `cap` (0: off).
std::shared_ptr<const CostVolume> corridorVolume(const std::function<float(double, double)>& learned_cost,
                                                 double cap = 0.0) {
  Grid learned(corridorGeometry());
  fillLayer(learned, "cost", learned_cost);
  Grid local(corridorGeometry());
  local.add("height_min", 0.0f);
  fillLayer(local, "height_max", [](double, double y) { return std::abs(y) > 5.5 ? 1.0f : 0.0f; });
  LethalConfig lc;
  lc.inflation_radius = 0.6;
  const Grid::Layer lethal = lethalLayer(local, lc);
  FusionConfig fc;
  fc.learned_weight = 10.0;
  fc.scale_unknown = true;
  fc.unknown_model = UnknownModel::kRay;
  fc.passable_cost_cap = cap;
  OutsideCosts outside;
  const Eigen::Vector2d start(0.0, 0.0);
  const Grid fused = fuseCostmaps(learned.geometry(), &learned, &lethal, nullptr, fc, &outside, &start);
  return CostVolume::fromFused(fused, static_cast<float>(fc.effectiveUnknownCost()), fc.holdsMapEdge(), &outside);
}

// The gtests' solver (K = 512, T = 50, v <= 3 m/s), K_g = 5 as in the experiments; `objective`:
// the map cost per step (the paper) or per distance (reference speed: the 3 m/s target).
MppiConfig corridorConfig(uint64_t seed, MapCost objective) {
  MppiConfig c;
  c.samples = 512;
  c.horizon = 50;
  c.dt = 0.1;
  c.vehicle.v_max = c.vehicle.v_des_max = 3.0;
  c.waypoint_radius = 1.0;
  c.goal_weight = 5.0;
  c.map_cost = objective;
  c.map_cost_reference_speed = 3.0;
  c.seed = seed;
  return c;
}

struct CorridorRun {
  std::vector<VehicleState> states;
  MppiStatus final_status = MppiStatus::kOk;
  double longest_stop = 0.0;  // [s] of simulated time at < 0.2 m/s, the longest unbroken stretch
  double max_x = -1e9;
};

// Closed loop at 10 Hz from (x0, 0) at v0 (by default x = 0 at 2.5 m/s: the vehicle arrives at speed,
// as on the trail): solve, then step the bicycle model with the command for one control period, for
// up to `steps`.
CorridorRun driveCorridor(const std::shared_ptr<const CostVolume>& volume, const MppiConfig& config, int steps,
                          double x0 = 0.0, double v0 = 2.5) {
  Mppi mppi(config);
  mppi.setCostVolume(volume);
  mppi.setGoal({kGoalX, 0.0});
  const BicycleModel model(config.vehicle);
  VehicleState s;
  s.x = x0;
  s.v = v0;
  CorridorRun run;
  run.states.push_back(s);
  double stopped = 0.0;
  for (int i = 0; i < steps; ++i) {
    const MppiResult r = mppi.solve(s, 0.1 * i);
    run.final_status = r.status;
    if (std::getenv("HDIF_TEST_TRACE"))
      std::printf("%3d x=%6.2f y=%6.2f v=%4.2f -> v=%4.2f d=%5.2f min=%.1f K_g=%.2f (%.2f /m) %s\n", i, s.x, s.y, s.v,
                  r.command.v_des, r.command.delta_des, r.min_cost, r.goal_weight, r.unavoidable_cost_per_m,
                  toString(r.status));
    if (r.stop) break;
    s = model.step(s, r.command, 0.1);
    run.states.push_back(s);
    run.max_x = std::max(run.max_x, s.x);
    stopped = s.v < 0.2 ? stopped + 0.1 : 0.0;
    run.longest_stop = std::max(run.longest_stop, stopped);
  }
  return run;
}

// {mean speed, count} of the states with x0 < x < x1 (mean 0 with none).
std::pair<double, int> speedWhere(const CorridorRun& run, double x0, double x1) {
  double sum = 0.0;
  int n = 0;
  for (const VehicleState& s : run.states)
    if (s.x > x0 && s.x < x1) sum += s.v, ++n;
  return {n ? sum / n : 0.0, n};
}

class PassableBand : public ::testing::TestWithParam<uint64_t> {};
INSTANTIATE_TEST_SUITE_P(Seeds, PassableBand, ::testing::Values(1u, 2u, 3u));

float cheapThenBand(double x, double) { return inBand(x) ? kCostlyGround : kCheapGround; }

// The pin of the paper's behaviour: 3 per step is 10 per metre at 3 m/s, above K_g = 5 per metre of
// progress, so every rollout that enters the 12 m band costs more than one that waits in front of
// it; the vehicle stops before the band and stays there (the safety driver's 15 s "stuck"): per
// step at its edge, per distance (a stopped rollout pays nothing, a metre of the band 10) creeping
// into it at a few cm/s.
TEST_P(PassableBand, ThePapersObjectiveStopsInFrontOfACostlyPassableBand) {
  const auto volume = corridorVolume(cheapThenBand);
  for (MapCost objective : {MapCost::kPerStep, MapCost::kPerDistance}) {
    const CorridorRun run = driveCorridor(volume, corridorConfig(GetParam(), objective), 300);
    EXPECT_LT(run.max_x, kBandStart + 1.0) << toString(objective) << ": drove into the band";
    EXPECT_GT(run.longest_stop, 15.0) << toString(objective) << ": stopped for " << run.longest_stop << " s only";
    EXPECT_NE(run.final_status, MppiStatus::kGoalReached) << toString(objective);
  }
}

// The bound's ratio in these tests: the map may take back at most half of what the goal term pays
// for the ground a rollout covers. The cap the nodelet would set (passableCostCap):
//   per distance: 0.5 x 5 x 3 m/s (reference) x 0.1 s = 0.75 per step; the band's 3 becomes 0.70
//     (2.3 per metre), the cheap ground's 0.4 stays 0.40 (0.398; the knee is 0.375);
//   per step: 0.5 x 5 x 2.40 m/s (full throttle's mean speed from standstill over 5 s with K_v 1 /s)
//     x 0.1 s = 0.60 per step; the band becomes 0.57, the cheap ground 0.38.
constexpr double kRatio = 0.5;

// The bound on: the vehicle drives over the band to the goal without stopping, per step and per
// distance, at close to its top speed (3 m/s).
TEST_P(PassableBand, WithThePassableCostBoundTheVehicleCrossesTheBandToTheGoal) {
  for (MapCost objective : {MapCost::kPerStep, MapCost::kPerDistance}) {
    const MppiConfig config = corridorConfig(GetParam(), objective);
    const CorridorRun run = driveCorridor(corridorVolume(cheapThenBand, passableCostCap(config, kRatio)), config, 500);
    EXPECT_EQ(run.final_status, MppiStatus::kGoalReached) << toString(objective) << ": got to x = " << run.max_x;
    EXPECT_LT(run.longest_stop, 2.0) << toString(objective) << ": stopped for " << run.longest_stop << " s";
    const auto [speed, n] = speedWhere(run, kBandStart + 1.0, kBandEnd - 1.0);
    EXPECT_GT(n, 0) << toString(objective);
    EXPECT_GT(speed, 2.0) << toString(objective) << ": crossed the band at " << speed << " m/s";
  }
}

// From a standstill 1 m in front of the band (the paper's objective waits there: every slow rollout
// pays per step), the bound on: the vehicle sets off and crosses. Per distance at any ratio below 1
// (0.95 here: any rollout towards the goal beats standing still); per step up to 0.8 (the guarantee
// is about the full-throttle rollout, and near a ratio of 1 the sampler, starting from the stopped
// nominal, does not reach one cheap enough: at 0.95 it stalled on most seeds while developing).
TEST_P(PassableBand, WithThePassableCostBoundTheVehicleSetsOffFromAStandstillBeforeTheBand) {
  const std::pair<MapCost, double> cases[] = {
      {MapCost::kPerStep, 0.5}, {MapCost::kPerStep, 0.8}, {MapCost::kPerDistance, 0.5}, {MapCost::kPerDistance, 0.95}};
  for (const auto& [objective, ratio] : cases) {
    const MppiConfig config = corridorConfig(GetParam(), objective);
    const CorridorRun run = driveCorridor(corridorVolume(cheapThenBand, passableCostCap(config, ratio)), config, 500,
                                          kBandStart - 1.0, 0.0);
    EXPECT_EQ(run.final_status, MppiStatus::kGoalReached)
        << toString(objective) << " at " << ratio << ": got to x = " << run.max_x;
    EXPECT_LT(run.longest_stop, 2.0) << toString(objective) << " at " << ratio << ": stopped for " << run.longest_stop
                                     << " s";
  }
}

// The gapped band: costly across the band except for a cheap gap 3 m to the side (2 < y < 4).
float gappedBand(double x, double y) { return inBand(x) && !(y > 2.0 && y < 4.0) ? kCostlyGround : kCheapGround; }

// The run got to the goal through the gap: fewer than a tenth of its states in the band on costly ground.
void expectTheGapTaken(const CorridorRun& run, MapCost objective) {
  EXPECT_EQ(run.final_status, MppiStatus::kGoalReached) << toString(objective) << ": got to x = " << run.max_x;
  int in_band = 0, on_costly = 0;
  for (const VehicleState& s : run.states)
    if (inBand(s.x)) {
      ++in_band;
      on_costly += gappedBand(s.x, s.y) == kCostlyGround;
    }
  EXPECT_GT(in_band, 10) << toString(objective);
  EXPECT_LT(on_costly, in_band / 10) << toString(objective) << ": " << on_costly << " of " << in_band
                                     << " states in the band on the costly ground";
}

// A cheap gap 3 m to the side of the way (2 < y < 4, the band's full depth) is still the way taken
// with the bound on: the band stays dearer than the gap at every step (0.70 vs 0.40 per distance,
// 0.57 vs 0.38 per step), which over the band's 12 m is worth more than the detour's extra metres.
TEST_P(PassableBand, WithThePassableCostBoundACheapGapToTheSideIsStillTaken) {
  for (MapCost objective : {MapCost::kPerStep, MapCost::kPerDistance}) {
    const MppiConfig config = corridorConfig(GetParam(), objective);
    const CorridorRun run = driveCorridor(corridorVolume(gappedBand, passableCostCap(config, kRatio)), config, 500);
    expectTheGapTaken(run, objective);
  }
}

// The goal weight raised over the unavoidable cost (margin 0.25), the map as the paper fuses it, per
// distance. In front of the band every way forward pays the band's 3 per step, 10 per metre at the
// 3 m/s reference speed, so K_g rises towards 12.5 as the band fills the reach, and from inside it
// stays there: each metre on earns 2.5 more than it costs, where the paper's K_g = 5 made waiting
// (which costs nothing per distance) the cheapest plan.
constexpr double kMargin = 0.25;

MppiConfig raisedConfig(uint64_t seed, MapCost objective) {
  MppiConfig c = corridorConfig(seed, objective);
  c.unavoidable_cost_margin = kMargin;
  return c;
}

TEST_P(PassableBand, WithTheRaisedGoalWeightTheVehicleCrossesTheBandToTheGoalPerDistance) {
  const CorridorRun run =
      driveCorridor(corridorVolume(cheapThenBand), raisedConfig(GetParam(), MapCost::kPerDistance), 500);
  EXPECT_EQ(run.final_status, MppiStatus::kGoalReached) << "got to x = " << run.max_x;
  EXPECT_LT(run.longest_stop, 2.0) << "stopped for " << run.longest_stop << " s";
  const auto [speed, n] = speedWhere(run, kBandStart + 1.0, kBandEnd - 1.0);
  EXPECT_GT(n, 0);
  EXPECT_GT(speed, 2.0) << "crossed the band at " << speed << " m/s";
}

TEST_P(PassableBand, WithTheRaisedGoalWeightTheVehicleSetsOffFromAStandstillBeforeTheBandPerDistance) {
  const CorridorRun run = driveCorridor(corridorVolume(cheapThenBand), raisedConfig(GetParam(), MapCost::kPerDistance),
                                        500, kBandStart - 1.0, 0.0);
  EXPECT_EQ(run.final_status, MppiStatus::kGoalReached) << "got to x = " << run.max_x;
  EXPECT_LT(run.longest_stop, 2.0) << "stopped for " << run.longest_stop << " s";
}

// What the raised goal weight does not do: free the per-step objective. There a rollout pays the
// band's 3 every step it spends on it, so a metre of it costs 3 / (v dt): 12.5 at full throttle's
// mean speed, but 60 at 0.5 m/s. From a standstill the sampler's rollouts are slow ones around the
// stopped nominal (sigma_v 0.5 m/s), and each of them is dearer than waiting, although the
// full-throttle rollout (K_g 15.6) is cheaper: the vehicle still waits in front of the band, for
// over 10 s on every seed (for good on most). Per step the passable-cost bound is what removes the
// stall: it shrinks the band's extra cost per step itself.
TEST_P(PassableBand, WithTheRaisedGoalWeightPerStepStillWaitsFromAStandstill) {
  const CorridorRun run = driveCorridor(corridorVolume(cheapThenBand), raisedConfig(GetParam(), MapCost::kPerStep), 500,
                                        kBandStart - 1.0, 0.0);
  EXPECT_GT(run.longest_stop, 10.0) << "stopped for " << run.longest_stop << " s only";
}

// The gap beside the way: the strips across the band find it (0.4 per step), so nothing is raised
// there, and the band keeps its full contrast (3 against 0.4, not the bound's 0.70 against 0.40).
TEST_P(PassableBand, WithTheRaisedGoalWeightACheapGapToTheSideIsStillTaken) {
  const auto volume = corridorVolume(gappedBand);
  for (MapCost objective : {MapCost::kPerStep, MapCost::kPerDistance}) {
    const CorridorRun run = driveCorridor(volume, raisedConfig(GetParam(), objective), 500);
    expectTheGapTaken(run, objective);
  }
}

}  // namespace
}  // namespace hdif
