// MPPI in front of costly but passable ground, in closed loop with the bicycle model: a corridor
// of cheap ground with a full-width band of costly, non-lethal ground across it and the goal far
// beyond, at the experiments' learned weight 10. With the paper's objective the vehicle stops in
// front of the band (the stall the large-scale Blue runs showed before its cobbles).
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

// The fused volume: the learned cost `learned(x, y)`, walls 1 m high beyond |y| = 4.5 m (the trail's
// edges; lethal, inflated 0.6 m), fused as the experiments fuse (learned_weight 10, scale_unknown,
// the ray unknown model; every cell known here).
std::shared_ptr<const CostVolume> corridorVolume(const std::function<float(double, double)>& learned_cost) {
  Grid learned(corridorGeometry());
  fillLayer(learned, "cost", learned_cost);
  Grid local(corridorGeometry());
  local.add("height_min", 0.0f);
  fillLayer(local, "height_max", [](double, double y) { return std::abs(y) > 4.5 ? 1.0f : 0.0f; });
  LethalConfig lc;
  lc.inflation_radius = 0.6;
  const Grid::Layer lethal = lethalLayer(local, lc);
  FusionConfig fc;
  fc.learned_weight = 10.0;
  fc.scale_unknown = true;
  fc.unknown_model = UnknownModel::kRay;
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

// Closed loop at 10 Hz from x = 0 at 2.5 m/s (the vehicle arrives at speed, as on the trail): solve,
// then step the bicycle model with the command for one control period, for up to `steps`.
CorridorRun driveCorridor(const std::shared_ptr<const CostVolume>& volume, const MppiConfig& config, int steps) {
  Mppi mppi(config);
  mppi.setCostVolume(volume);
  mppi.setGoal({kGoalX, 0.0});
  const BicycleModel model(config.vehicle);
  VehicleState s;
  s.v = 2.5;
  CorridorRun run;
  run.states.push_back(s);
  double stopped = 0.0;
  for (int i = 0; i < steps; ++i) {
    const MppiResult r = mppi.solve(s, 0.1 * i);
    run.final_status = r.status;
    if (std::getenv("HDIF_TEST_TRACE"))
      std::printf("%3d x=%6.2f y=%6.2f v=%4.2f -> v=%4.2f d=%5.2f min=%.1f %s\n", i, s.x, s.y, s.v, r.command.v_des,
                  r.command.delta_des, r.min_cost, toString(r.status));
    if (r.stop) break;
    s = model.step(s, r.command, 0.1);
    run.states.push_back(s);
    run.max_x = std::max(run.max_x, s.x);
    stopped = s.v < 0.2 ? stopped + 0.1 : 0.0;
    run.longest_stop = std::max(run.longest_stop, stopped);
  }
  return run;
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

}  // namespace
}  // namespace hdif
