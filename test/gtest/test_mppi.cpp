// MPPI behaviour in closed loop with the bicycle model: reaches a goal, avoids a lethal block,
// prefers a cheap corridor, slows where cost grows with speed, stops when every rollout is
// blocked, survives NaN state; config validation; thread-count independence; waypoints.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <functional>
#include <memory>
#include <random>
#include <string>

#include "hdif/cost_volume.hpp"
#include "hdif/fusion.hpp"
#include "hdif/lethal.hpp"
#include "hdif/mppi.hpp"

namespace hdif {
namespace {

// 30 x 30 m at 0.1 m, centred at (10, 0): the vehicle starts at the origin facing +x.
GridGeometry testGeometry() {
  GridGeometry g;
  g.resolution = 0.1;
  g.rows = 300;
  g.cols = 300;
  g.center = {10.0, 0.0};
  g.frame_id = "odom";
  return g;
}

// Learned costmap whose layer `name` is fn(x, y) at every cell.
void addLayer(Grid& grid, const std::string& name, const std::function<float(double, double)>& fn) {
  Grid::Layer& l = grid.add(name, 0.0f);
  for (int c = 0; c < grid.cols(); ++c)
    for (int r = 0; r < grid.rows(); ++r) {
      const Eigen::Vector2d p = grid.position(r, c);
      l(r, c) = fn(p.x(), p.y());
    }
}

// Fused volume from a learned grid and (optionally) a local map with obstacles of height_max;
// `outside`: beyond the map a cost per speed layer instead of the single unknown cost.
std::shared_ptr<const CostVolume> makeVolume(const Grid& learned, const Grid* local = nullptr, double inflation = 0.6,
                                             bool hold_edge = false, const OutsideCosts* outside = nullptr) {
  FusionConfig fc;
  Grid::Layer lethal;
  if (local) {
    LethalConfig lc;
    lc.inflation_radius = inflation;
    lethal = lethalLayer(*local, lc);
  }
  const Grid fused = fuseCostmaps(learned.geometry(), &learned, local ? &lethal : nullptr, nullptr, fc);
  return CostVolume::fromFused(fused, 0.5f, hold_edge, outside);
}

MppiConfig testConfig(uint64_t seed = 42) {
  MppiConfig c;
  c.samples = 512;
  c.horizon = 50;
  c.dt = 0.1;
  c.vehicle.v_max = c.vehicle.v_des_max = 3.0;
  c.waypoint_radius = 1.0;
  c.seed = seed;
  return c;
}

struct Trace {
  std::vector<VehicleState> states;
  std::vector<MppiResult> results;
  MppiStatus final_status = MppiStatus::kOk;
};

// Closed loop at 10 Hz: solve, then drive the model with the command for one control period.
Trace drive(Mppi& mppi, VehicleState s, int max_steps, const BicycleModel& model) {
  Trace trace;
  trace.states.push_back(s);
  for (int i = 0; i < max_steps; ++i) {
    const MppiResult r = mppi.solve(s, 0.1 * i);
    trace.results.push_back(r);
    trace.final_status = r.status;
    if (std::getenv("HDIF_TEST_TRACE"))
      std::printf("%3d x=%6.2f y=%6.2f th=%5.2f v=%4.2f d=%5.2f -> v=%4.2f d=%5.2f blocked=%d ess=%.0f %s\n", i, s.x,
                  s.y, s.theta, s.v, s.delta, r.command.v_des, r.command.delta_des, r.blocked_samples,
                  r.effective_samples, toString(r.status));
    if (r.stop) break;
    s = model.step(s, r.command, 0.1);
    trace.states.push_back(s);
  }
  return trace;
}

// Closed-loop behaviour, each under three noise seeds so no test rests on one lucky draw.
class MppiBehaviour : public ::testing::TestWithParam<uint64_t> {};
INSTANTIATE_TEST_SUITE_P(Seeds, MppiBehaviour, ::testing::Values(1u, 2u, 3u));

TEST_P(MppiBehaviour, ReachesGoalInEmptyMap) {
  Grid learned(testGeometry());
  learned.add("cost", 0.0f);
  Mppi mppi(testConfig(GetParam()));
  mppi.setCostVolume(makeVolume(learned));
  mppi.setGoal({15.0, 3.0});
  const BicycleModel model(testConfig().vehicle);
  const Trace t = drive(mppi, VehicleState{}, 200, model);
  ASSERT_EQ(t.final_status, MppiStatus::kGoalReached);
  const VehicleState& end = t.states.back();
  EXPECT_LT(std::hypot(end.x - 15.0, end.y - 3.0), 1.0);
  // 15.3 m at up to 3 m/s: a direct drive takes ~6-8 s, a wandering one much longer.
  EXPECT_LT(t.states.size(), 150u);
}

// Local map with a block of height 1 m where inside(x, y).
Grid blockMap(const std::function<bool(double, double)>& inside) {
  Grid local(testGeometry());
  local.add("height_min", 0.0f);
  addLayer(local, "height_max", [&](double x, double y) { return inside(x, y) ? 1.0f : 0.0f; });
  return local;
}

TEST_P(MppiBehaviour, AvoidsLethalBlock) {
  Grid learned(testGeometry());
  learned.add("cost", 0.1f);
  // A 2 m x 2 m rock on the straight line to the goal, inflated by 0.6 m.
  const Grid local = blockMap([](double x, double y) { return x > 7.0 && x < 9.0 && std::abs(y) < 1.0; });
  const auto volume = makeVolume(learned, &local, 0.6);
  Mppi mppi(testConfig(GetParam()));
  mppi.setCostVolume(volume);
  mppi.setGoal({16.0, 0.0});
  const BicycleModel model(testConfig().vehicle);
  const Trace t = drive(mppi, VehicleState{}, 250, model);
  ASSERT_EQ(t.final_status, MppiStatus::kGoalReached);
  double max_abs_y = 0.0;
  for (const VehicleState& s : t.states) {
    EXPECT_FALSE(volume->lethalAt(s.x, s.y)) << s.x << ", " << s.y;
    max_abs_y = std::max(max_abs_y, std::abs(s.y));
  }
  EXPECT_GT(max_abs_y, 1.6);  // went around, not through
}

TEST_P(MppiBehaviour, NeverEntersLethalCellsBeforeAWideWall) {
  Grid learned(testGeometry());
  learned.add("cost", 0.1f);
  // A 14 m wide wall across the way: with the goal right behind it there is no way round within
  // the horizon, so the controller must hold off (slow down, stop) rather than drive into it.
  const Grid local = blockMap([](double x, double y) { return x > 7.0 && x < 9.0 && std::abs(y) < 7.0; });
  const auto volume = makeVolume(learned, &local, 0.6);
  Mppi mppi(testConfig(GetParam()));
  mppi.setCostVolume(volume);
  mppi.setGoal({16.0, 0.0});
  const BicycleModel model(testConfig().vehicle);
  const Trace t = drive(mppi, VehicleState{}, 200, model);
  for (const VehicleState& s : t.states) EXPECT_FALSE(volume->lethalAt(s.x, s.y)) << s.x << ", " << s.y;
  EXPECT_NE(t.final_status, MppiStatus::kGoalReached);
  EXPECT_LT(t.states.back().v, 0.5);
}

TEST_P(MppiBehaviour, PrefersLowCostCorridorOverHighCostStraightLine) {
  Grid learned(testGeometry());
  // A rough patch (cost 1) on the straight line, smooth (0) around it.
  // The vehicle arrives at speed, as it would in practice (from standstill right in front of a
  // costly patch every slow rollout pays per step, and a time-summed cost can make waiting look
  // best: docs/control.md).
  auto rough = [](double x, double y) { return x > 6.0 && x < 15.0 && std::abs(y) < 1.5; };
  addLayer(learned, "cost", [&](double x, double y) { return rough(x, y) ? 1.0f : 0.0f; });
  Mppi mppi(testConfig(GetParam()));
  mppi.setCostVolume(makeVolume(learned));
  mppi.setGoal({18.0, 0.0});
  const BicycleModel model(testConfig().vehicle);
  VehicleState s0;
  s0.v = 2.5;
  const Trace t = drive(mppi, s0, 250, model);
  ASSERT_EQ(t.final_status, MppiStatus::kGoalReached);
  int in_rough = 0, in_span = 0;
  for (const VehicleState& s : t.states)
    if (s.x > 6.0 && s.x < 15.0) {
      ++in_span;
      in_rough += rough(s.x, s.y);
    }
  ASSERT_GT(in_span, 10);
  EXPECT_LT(in_rough, in_span / 5) << in_rough << " of " << in_span << " states on the rough patch";
}

// {mean speed, count} of the states with x0 < x < x1 (mean 0 with none).
std::pair<double, int> speedWhere(const Trace& t, double x0, double x1) {
  double sum = 0.0;
  int n = 0;
  for (const VehicleState& s : t.states)
    if (s.x > x0 && s.x < x1) sum += s.v, ++n;
  return {n ? sum / n : 0.0, n};
}

// Mean speed while 7 < x < 13 for a band whose cost at 3 m/s is `fast_cost` (0 at 1 m/s).
double meanSpeedInBand(float fast_cost, uint64_t seed) {
  Grid learned(testGeometry());
  auto band = [](double x) { return x > 6.0 && x < 14.0; };
  addLayer(learned, "cost_v1.0", [](double, double) { return 0.0f; });
  addLayer(learned, "cost_v3.0", [&](double x, double) { return band(x) ? fast_cost : 0.0f; });
  Mppi mppi(testConfig(seed));
  mppi.setCostVolume(makeVolume(learned));
  // The goal far beyond the band, so the approach slow-down at a goal plays no part.
  mppi.setGoal({60.0, 0.0});
  const BicycleModel model(testConfig().vehicle);
  VehicleState s0;
  s0.v = 2.5;
  const Trace t = drive(mppi, s0, 120, model);
  EXPECT_GT(t.states.back().x, 13.0);
  const auto [speed, n] = speedWhere(t, 7.0, 13.0);
  EXPECT_GT(n, 0);
  return speed;
}

TEST_P(MppiBehaviour, SlowsWhereLearnedCostRisesWithSpeed) {
  const double free_speed = meanSpeedInBand(0.0f, GetParam());   // no speed dependence: drives fast
  const double rough_speed = meanSpeedInBand(2.0f, GetParam());  // costly at speed: slows down
  EXPECT_GT(free_speed, 2.5);
  EXPECT_LT(rough_speed, free_speed - 0.7) << "free " << free_speed << " rough " << rough_speed;
}

// Mean speed while 7 < x < 13 on a trail whose learned cost rises with speed everywhere (0.2 at
// 1 m/s, 1.2 at 3 m/s: even smooth ground shakes more when driven faster), with a band
// 6 < x < 14 that costs `band_cost` at 3 m/s, fused with the learned floor `floor`.
double trailSpeed(LearnedFloor floor, float band_cost, uint64_t seed) {
  Grid learned(testGeometry());
  auto band = [](double x) { return x > 6.0 && x < 14.0; };
  addLayer(learned, "cost_v1.0", [](double, double) { return 0.2f; });
  addLayer(learned, "cost_v3.0", [&](double x, double) { return band(x) ? band_cost : 1.2f; });
  FusionConfig fc;
  fc.learned_floor = floor;
  const Grid fused = fuseCostmaps(learned.geometry(), &learned, nullptr, nullptr, fc);
  Mppi mppi(testConfig(seed));
  mppi.setCostVolume(CostVolume::fromFused(fused, 0.5f, false));
  mppi.setGoal({60.0, 0.0});
  const BicycleModel model(testConfig().vehicle);
  VehicleState s0;
  s0.v = 2.5;
  const Trace t = drive(mppi, s0, 150, model);
  EXPECT_GT(t.states.back().x, 13.0);
  const auto [speed, n] = speedWhere(t, 7.0, 13.0);
  EXPECT_GT(n, 0);
  return speed;
}

TEST_P(MppiBehaviour, LearnedFloorDrivesTheTrailAtSpeedAndStillSlowsOnRougherGround) {
  const double paper_trail = trailSpeed(LearnedFloor::kNone, 1.2f, GetParam());
  const double floored_trail = trailSpeed(LearnedFloor::kQuantile, 1.2f, GetParam());
  const double floored_band = trailSpeed(LearnedFloor::kQuantile, 3.2f, GetParam());
  // The paper's absolute cost: the trail itself is cheaper slower, so the vehicle holds back on it.
  EXPECT_LT(paper_trail, floored_trail - 0.3) << paper_trail << " vs " << floored_trail;
  // Measured from the smoothest ground in view, the trail is free at any speed ...
  EXPECT_GT(floored_trail, 2.5) << floored_trail;
  // ... and ground rougher than it still costs more the faster it is crossed.
  EXPECT_LT(floored_band, floored_trail - 0.7) << floored_band << " vs " << floored_trail;
}

// {how far the vehicle got in 15 s, its mean speed while 2 < x < 12} on a trail (|y| < 1.5,
// cost 0) through grass (cost 1) that the costmap knows only within 6 m of the start, with
// unknown model `model` (rays from the start) and the experiments' learned_weight 10.
std::pair<double, double> partlyKnownTrail(UnknownModel model, uint64_t seed) {
  Grid learned(testGeometry());
  addLayer(learned, "cost", [](double x, double y) {
    if (std::hypot(x, y) > 6.0) return std::numeric_limits<float>::quiet_NaN();
    return std::abs(y) < 1.5 ? 0.0f : 1.0f;
  });
  FusionConfig fc;
  fc.unknown_model = model;
  fc.learned_weight = 10.0;
  OutsideCosts outside;
  const Eigen::Vector2d start(0.0, 0.0);
  const Grid fused = fuseCostmaps(learned.geometry(), &learned, nullptr, nullptr, fc, &outside, &start);
  Mppi mppi(testConfig(seed));
  mppi.setCostVolume(CostVolume::fromFused(fused, 0.5f, fc.holdsMapEdge(), &outside));
  mppi.setGoal({60.0, 0.0});
  const BicycleModel bicycle(testConfig().vehicle);
  VehicleState s0;
  s0.v = 2.5;
  const Trace t = drive(mppi, s0, 150, bicycle);
  return {t.states.back().x, speedWhere(t, 2.0, 12.0).first};
}

TEST_P(MppiBehaviour, RayUnknownModelDrivesOnWhereTheExpectedModelStallsAtTheViewsEdge) {
  const auto expected = partlyKnownTrail(UnknownModel::kExpected, GetParam());
  const auto ray = partlyKnownTrail(UnknownModel::kRay, GetParam());
  // The view's mean prices the unseen trail like the grass around it (10 per step): every rollout
  // that leaves the known view is dear, and the vehicle stops where the view ends.
  EXPECT_LT(expected.first, 7.0) << "expected model got to x = " << expected.first;
  // The ray continues the trail past the view: driven at speed.
  EXPECT_GT(ray.first, 20.0) << "ray model got to x = " << ray.first;
  EXPECT_GT(ray.second, 2.7) << "ray model's speed " << ray.second;
}

TEST(Mppi, StopsWhenEveryRolloutIsBlocked) {
  const GridGeometry g = testGeometry();
  Grid learned(g);
  learned.add("cost", 0.0f);
  Grid local(g);
  local.add("height_min", 0.0f);
  // A ring wall of radius 1.5 m around the vehicle: at 3 m/s it cannot stop inside (3 m to stop).
  addLayer(local, "height_max", [](double x, double y) {
    const double r = std::hypot(x, y);
    return (r > 1.5 && r < 1.8) ? 1.0f : 0.0f;
  });
  Mppi mppi(testConfig());
  mppi.setCostVolume(makeVolume(learned, &local, 0.0));
  mppi.setGoal({15.0, 0.0});
  VehicleState s;
  s.v = 3.0;
  const MppiResult r = mppi.solve(s, 0.0);
  EXPECT_EQ(r.status, MppiStatus::kAllBlocked);
  EXPECT_TRUE(r.stop);
  EXPECT_EQ(r.blocked_samples, testConfig().samples);
  EXPECT_EQ(r.command.v_des, 0.0);
  EXPECT_TRUE(std::isfinite(r.command.delta_des));

  // Slow and the ring no longer blocks everything: some rollouts stop inside it.
  s.v = 0.0;
  const MppiResult ok = mppi.solve(s, 0.1);
  EXPECT_EQ(ok.status, MppiStatus::kOk);
  EXPECT_LT(ok.blocked_samples, testConfig().samples);
}

TEST(Mppi, NanStateGivesSafeStopAndRecovers) {
  Grid learned(testGeometry());
  learned.add("cost", 0.0f);
  Mppi mppi(testConfig());
  mppi.setCostVolume(makeVolume(learned));
  mppi.setGoal({15.0, 0.0});
  const double nan = std::numeric_limits<double>::quiet_NaN();
  for (int field = 0; field < 5; ++field) {
    VehicleState s;
    s.v = 1.0;
    double* f[] = {&s.x, &s.y, &s.theta, &s.v, &s.delta};
    *f[field] = field % 2 ? nan : std::numeric_limits<double>::infinity();
    const MppiResult r = mppi.solve(s, 0.1 * field);
    EXPECT_EQ(r.status, MppiStatus::kInvalidState);
    EXPECT_TRUE(r.stop);
    EXPECT_EQ(r.command.v_des, 0.0);
    EXPECT_EQ(r.command.delta_des, 0.0);
  }
  const MppiResult r = mppi.solve(VehicleState{}, 1.0);
  EXPECT_EQ(r.status, MppiStatus::kOk);
  EXPECT_TRUE(std::isfinite(r.command.v_des) && std::isfinite(r.command.delta_des));
}

TEST(Mppi, NanCostmapCellsAreUnknownNotNan) {
  Grid learned(testGeometry());
  learned.add("cost", std::numeric_limits<float>::quiet_NaN());  // nothing known
  Mppi mppi(testConfig());
  mppi.setCostVolume(makeVolume(learned));
  mppi.setGoal({15.0, 0.0});
  const MppiResult r = mppi.solve(VehicleState{}, 0.0);
  EXPECT_EQ(r.status, MppiStatus::kOk);
  EXPECT_TRUE(std::isfinite(r.min_cost));
  EXPECT_TRUE(std::isfinite(r.command.v_des));
}

TEST(Mppi, StopsWithoutCostmapOrGoal) {
  Mppi mppi(testConfig());
  EXPECT_EQ(mppi.solve(VehicleState{}, 0.0).status, MppiStatus::kNoCostmap);
  Grid learned(testGeometry());
  learned.add("cost", 0.0f);
  mppi.setCostVolume(makeVolume(learned));
  const MppiResult r = mppi.solve(VehicleState{}, 0.0);
  EXPECT_EQ(r.status, MppiStatus::kNoGoal);
  EXPECT_TRUE(r.stop);
  EXPECT_THROW(mppi.setGoal({std::nan(""), 0.0}), std::invalid_argument);
  EXPECT_THROW(mppi.setWaypoints({}), std::invalid_argument);
}

void checkResultsIndependentOfThreadCount(bool per_distance_and_outside_by_speed) {
  Grid learned(testGeometry());
  addLayer(learned, "cost_v1.0", [](double x, double y) { return float(0.3 + 0.2 * std::sin(x) * std::cos(y)); });
  addLayer(learned, "cost_v3.0", [](double x, double y) { return float(0.5 + 0.4 * std::sin(2 * x + y)); });
  const OutsideCosts outside{{"fused_v1.0", 0.2f}, {"fused_v3.0", 0.9f}};
  const auto volume = makeVolume(learned, nullptr, 0.6, false, per_distance_and_outside_by_speed ? &outside : nullptr);
  std::vector<std::vector<Control>> sequences;
  for (int threads : {1, 2, 3}) {
    MppiConfig c = testConfig();
    c.samples = 301;  // not a multiple of the thread count or of the rollout packs
    c.threads = threads;
    if (per_distance_and_outside_by_speed) {
      c.map_cost = MapCost::kPerDistance;
      c.map_cost_reference_speed = 2.0;
    }
    Mppi mppi(c);
    mppi.setCostVolume(volume);
    mppi.setGoal({15.0, 2.0});
    VehicleState s;
    s.v = 1.5;
    if (per_distance_and_outside_by_speed) {  // rollouts that leave the map (x up to 25 m)
      mppi.setGoal({40.0, 2.0});
      s.x = 20.0;
      s.v = 2.5;
    }
    for (int i = 0; i < 3; ++i) mppi.solve(s, 0.1 * i);
    sequences.push_back(mppi.controls());
  }
  for (size_t i = 1; i < sequences.size(); ++i)
    for (size_t t = 0; t < sequences[0].size(); ++t) {
      EXPECT_EQ(sequences[i][t].v_des, sequences[0][t].v_des);
      EXPECT_EQ(sequences[i][t].delta_des, sequences[0][t].delta_des);
    }
}

TEST(Mppi, ResultsIndependentOfThreadCount) { checkResultsIndependentOfThreadCount(false); }
TEST(Mppi, ResultsIndependentOfThreadCountPerDistanceWithAnOutsideCostPerSpeed) {
  checkResultsIndependentOfThreadCount(true);
}

TEST_P(MppiBehaviour, SwitchesWaypoints) {
  Grid learned(testGeometry());
  learned.add("cost", 0.0f);
  Mppi mppi(testConfig(GetParam()));
  mppi.setCostVolume(makeVolume(learned));
  mppi.setWaypoints({{6.0, 0.0}, {10.0, 4.0}, {14.0, 0.0}});
  const BicycleModel model(testConfig().vehicle);
  const Trace t = drive(mppi, VehicleState{}, 300, model);
  ASSERT_EQ(t.final_status, MppiStatus::kGoalReached);
  EXPECT_EQ(t.results.back().waypoint_index, 2);
  // Passed near each waypoint in order.
  const std::vector<Eigen::Vector2d> wps{{6.0, 0.0}, {10.0, 4.0}, {14.0, 0.0}};
  size_t next = 0;
  for (const VehicleState& s : t.states)
    if (next < wps.size() && (wps[next] - Eigen::Vector2d(s.x, s.y)).norm() < 1.3) ++next;
  EXPECT_EQ(next, wps.size());
  int previous = 0;
  for (const MppiResult& r : t.results) {
    EXPECT_GE(r.waypoint_index, previous);
    previous = r.waypoint_index;
  }
}

// A solver on a flat, free map with its goal 15 m ahead.
std::unique_ptr<Mppi> solverOnFlatMap() {
  Grid learned(testGeometry());
  learned.add("cost", 0.0f);
  auto mppi = std::make_unique<Mppi>(testConfig());
  mppi->setCostVolume(makeVolume(learned));
  mppi->setGoal({15.0, 0.0});
  return mppi;
}

TEST(Mppi, PlanAndSampleRolloutsStartAtState) {
  const std::unique_ptr<Mppi> solver = solverOnFlatMap();
  Mppi& mppi = *solver;
  VehicleState s;
  s.x = 1.0;
  s.v = 2.0;
  ASSERT_EQ(mppi.solve(s, 0.0).status, MppiStatus::kOk);
  const std::vector<VehicleState> plan = mppi.plan(s);
  ASSERT_EQ(plan.size(), size_t(testConfig().horizon + 1));
  EXPECT_EQ(plan.front().x, 1.0);
  EXPECT_GT(plan.back().x, 5.0);  // heads for the goal
  EXPECT_EQ(mppi.sampleRollout(7, s).size(), plan.size());
  EXPECT_THROW(mppi.sampleRollout(testConfig().samples, s), std::out_of_range);
}

// The vectorised 4-lane hot loop against a plain scalar rollout built from the public pieces
// (BicycleStepper<float>::step + CostVolume::lookup), including blocked rollouts, out-of-map
// excursions, waypoint switching, and a batch that is not a multiple of the lane count; beyond
// the map at the unknown cost, holding the edge's, or at a cost per speed layer; the map cost per
// step or per distance.
void checkRolloutCostsMatchScalarReference(bool hold_edge, bool per_distance = false, bool outside_by_speed = false) {
  Grid learned(testGeometry());
  addLayer(learned, "cost_v1.0", [](double x, double y) { return float(0.3 + 0.2 * std::sin(x) * std::cos(y)); });
  addLayer(learned, "cost_v2.0", [](double x, double y) { return float(0.6 + 0.3 * std::sin(2 * x + y)); });
  addLayer(learned, "cost_v4.0", [](double x, double) { return float(0.1 * x); });
  Grid local(testGeometry());
  local.add("height_min", 0.0f);
  addLayer(local, "height_max", [](double x, double y) { return std::hypot(x + 1.0, y - 0.5) < 1.5 ? 1.0f : 0.0f; });
  const OutsideCosts outside{{"fused_v1.0", 0.25f}, {"fused_v2.0", 0.75f}, {"fused_v4.0", 1.5f}};
  const auto volume = makeVolume(learned, &local, 0.3, hold_edge, outside_by_speed ? &outside : nullptr);
  ASSERT_EQ(volume->outsideBySpeed(), outside_by_speed);
  const MppiConfig cfg = testConfig();
  const BicycleStepper<float> stepper(cfg.vehicle, cfg.dt);
  const int K = 37, T = 60;
  std::mt19937 rng(9);
  std::uniform_real_distribution<float> uv(0.0f, 3.0f), ud(-0.5f, 0.5f);
  std::vector<float> controls(K * T * 2);
  for (int i = 0; i < K * T; ++i) {
    controls[2 * i] = uv(rng);
    controls[2 * i + 1] = ud(rng);
  }
  VehicleState s0;
  s0.x = -12.0;  // starts outside the map (x from -5 to 25), drives in
  s0.y = 0.5;
  s0.theta = 0.1;
  s0.v = 2.5;
  RolloutTerms terms;
  terms.goal_x = 16.0f;
  terms.goal_y = 1.0f;
  terms.has_next = true;
  terms.next_x = 20.0f;
  terms.next_y = -3.0f;
  terms.switch_radius = 6.0f;
  terms.goal_weight = 2.0f;
  terms.per_distance = per_distance;
  terms.distance_scale = per_distance ? 1.f / 2.5f : 1.f;
  const CostVolume::Frame frame = volume->frameAt(s0.x, s0.y);
  std::vector<RolloutResult> got(K);
  rolloutCosts(*volume, frame, stepper, s0, controls.data(), K, T, terms, got.data());
  int blocked = 0, reached = 0;
  for (int k = 0; k < K; ++k) {
    float x = 0, y = 0, th = float(s0.theta), c = std::cos(th), s = std::sin(th), v = float(s0.v), d = 0;
    float sum = 0;
    bool is_blocked = false, is_reached = false;
    for (int t = 0; t < T && !is_blocked; ++t) {
      const float v_des = controls[(k * T + t) * 2], d_des = controls[(k * T + t) * 2 + 1];
      const float v_bar = stepper.meanSpeed(v, v_des);
      stepper.step(x, y, th, c, s, v, d, v_des, d_des);
      bool lethal;
      const float j = volume->lookup(frame, x, y, v, lethal);
      if (lethal) {
        is_blocked = true;
        break;
      }
      sum += per_distance ? j * (std::abs(v_bar) * terms.distance_scale) : j;
      is_reached = is_reached || std::hypot(x - terms.goal_x, y - terms.goal_y) < terms.switch_radius;
    }
    const double to_go = is_reached ? std::hypot(x - terms.next_x, y - terms.next_y)
                                    : std::hypot(x - terms.goal_x, y - terms.goal_y) +
                                          std::hypot(terms.next_x - terms.goal_x, terms.next_y - terms.goal_y);
    const double want = sum + terms.goal_weight * to_go + (is_blocked ? terms.blocked_cost : 0.0);
    EXPECT_EQ(got[k].blocked, is_blocked) << k;
    EXPECT_NEAR(got[k].cost, want, 1e-3 * std::abs(want)) << k;
    blocked += is_blocked;
    reached += is_reached;
  }
  EXPECT_GT(blocked, 0);  // the cases were exercised
  EXPECT_LT(blocked, K);
  EXPECT_GT(reached, 0);
  // A rollout's cost does not depend on the batch it is computed in.
  std::vector<RolloutResult> one(1);
  rolloutCosts(*volume, frame, stepper, s0, controls.data() + 5 * T * 2, 1, T, terms, one.data());
  EXPECT_EQ(one[0].cost, got[5].cost);
}

TEST(RolloutCosts, MatchScalarReference) { checkRolloutCostsMatchScalarReference(false); }
TEST(RolloutCosts, MatchScalarReferenceHoldingTheMapEdge) { checkRolloutCostsMatchScalarReference(true); }
TEST(RolloutCosts, MatchScalarReferencePerDistance) { checkRolloutCostsMatchScalarReference(false, true); }
TEST(RolloutCosts, MatchScalarReferencePerDistanceHoldingTheMapEdge) {
  checkRolloutCostsMatchScalarReference(true, true);
}
TEST(RolloutCosts, MatchScalarReferenceWithAnOutsideCostPerSpeed) {
  checkRolloutCostsMatchScalarReference(false, false, true);
  checkRolloutCostsMatchScalarReference(false, true, true);
}

// The kernel (at every lane count this CPU runs) against the kernel it replaced
// (rolloutCostsReference), on random problems: 1-4 speed layers, random lethal rocks, beyond the
// map the unknown cost, the held edge or a cost per speed, per step or per distance, one goal or
// waypoint switching, 0-3 footprint checks, batches and horizons of any size (odd ones too), starts
// inside and outside the map, and vehicles that turn hard enough for the standard-function
// fallbacks of the inline tan and sin/cos. Every operation is the same IEEE one in both kernels,
// so on x86-64 (no FMA in the build) the costs are equal bit for bit; elsewhere the compiler may
// contract multiply-adds differently in the two, so there a relative 1e-6 is allowed.
// One random kernel problem of EqualTheReferenceKernelOnRandomProblems.
struct RandomKernelProblem {
  std::shared_ptr<const CostVolume> volume;
  MppiConfig cfg;
  std::vector<float> controls;
  VehicleState s0;
  RolloutTerms terms;
  int K = 0, T = 0;
};

// The cost volume: 1-4 speed layers of smooth random cost, random lethal rocks, and beyond the map
// the unknown cost, the held edge or a cost per speed.
std::shared_ptr<const CostVolume> randomKernelVolume(std::mt19937& rng) {
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const auto uniform = [&](double lo, double hi) { return lo + (hi - lo) * u01(rng); };
  Grid learned(testGeometry());
  const int nspeeds = 1 + static_cast<int>(rng() % 4);
  OutsideCosts outside;
  for (int i = 0; i < nspeeds; ++i) {
    const double a = uniform(0.1, 1.0), fx = uniform(0.1, 2.0), fy = uniform(0.1, 2.0), b = uniform(0.0, 0.5);
    char name[32];
    std::snprintf(name, sizeof(name), nspeeds == 1 ? "cost" : "cost_v%.1f", 0.5 + 1.5 * i);
    addLayer(learned, name, [=](double x, double y) { return float(b + a * (1.0 + std::sin(fx * x + fy * y))); });
    std::snprintf(name, sizeof(name), nspeeds == 1 ? "fused" : "fused_v%.1f", 0.5 + 1.5 * i);
    outside[name] = static_cast<float>(uniform(0.0, 2.0));
  }
  Grid local(testGeometry());
  local.add("height_min", 0.0f);
  std::vector<Eigen::Vector3d> rocks;
  for (int i = 0; i < 6; ++i) rocks.emplace_back(uniform(-4.0, 24.0), uniform(-10.0, 10.0), uniform(0.3, 1.5));
  addLayer(local, "height_max", [&](double x, double y) {
    for (const Eigen::Vector3d& r : rocks)
      if (std::hypot(x - r.x(), y - r.y()) < r.z()) return 1.0f;
    return 0.0f;
  });
  const int beyond = static_cast<int>(rng() % 3);  // unknown cost, held edge, cost per speed
  return makeVolume(learned, &local, 0.4, beyond == 1, beyond == 2 ? &outside : nullptr);
}

// The rest: a random vehicle and step, K x T random controls, a start inside or outside the map, one
// goal or waypoint switching, per step or per distance, 0-3 footprint checks.
RandomKernelProblem randomKernelProblem(uint32_t seed) {
  std::mt19937 rng(seed);
  std::uniform_real_distribution<double> u01(0.0, 1.0);
  const auto uniform = [&](double lo, double hi) { return lo + (hi - lo) * u01(rng); };
  RandomKernelProblem pr;
  pr.volume = randomKernelVolume(rng);
  MppiConfig& cfg = pr.cfg = testConfig();
  cfg.dt = uniform(0.05, 0.4);
  cfg.vehicle.wheelbase = uniform(0.5, 3.0);
  cfg.vehicle.delta_max = cfg.vehicle.delta_des_max = uniform(0.3, 1.4);
  cfg.vehicle.v_max = cfg.vehicle.v_des_max = uniform(1.0, 6.0);
  const BicycleStepper<float> stepper(cfg.vehicle, cfg.dt);
  pr.K = 1 + static_cast<int>(rng() % 41), pr.T = 1 + static_cast<int>(rng() % 64);
  pr.controls.resize(static_cast<size_t>(pr.K) * pr.T * 2);
  for (size_t i = 0; i < pr.controls.size(); i += 2) {
    float v = static_cast<float>(uniform(-0.5, 1.1) * cfg.vehicle.v_max);
    float d = static_cast<float>(uniform(-1.2, 1.2) * cfg.vehicle.delta_max);
    stepper.clampControl(v, d);
    pr.controls[i] = v;
    pr.controls[i + 1] = d;
  }
  pr.s0.x = uniform(-10.0, 20.0);  // the map spans x -5..25, y -15..15
  pr.s0.y = uniform(-8.0, 8.0);
  pr.s0.theta = uniform(-3.2, 3.2);
  pr.s0.v = uniform(0.0, cfg.vehicle.v_max);
  pr.s0.delta = uniform(-cfg.vehicle.delta_max, cfg.vehicle.delta_max);
  RolloutTerms& terms = pr.terms;
  terms.goal_x = static_cast<float>(uniform(-5.0, 25.0));
  terms.goal_y = static_cast<float>(uniform(-10.0, 10.0));
  terms.has_next = rng() % 2 == 0;
  terms.next_x = static_cast<float>(uniform(-5.0, 25.0));
  terms.next_y = static_cast<float>(uniform(-10.0, 10.0));
  terms.switch_radius = static_cast<float>(uniform(0.5, 8.0));
  terms.map_weight = static_cast<float>(uniform(0.1, 3.0));
  terms.goal_weight = static_cast<float>(uniform(0.0, 5.0));
  terms.per_distance = rng() % 2 == 0;
  terms.distance_scale = static_cast<float>(uniform(0.1, 1.0));
  footprintChecks(uniform(-1.0, 3.75), &terms);  // <= 0: none, else 1-3
  return pr;
}

// The kernel (at every lane count this CPU runs) against the kernel it replaced
// (rolloutCostsReference), on random problems (randomKernelProblem): batches and horizons of any
// size (odd ones too), and vehicles that turn hard enough for the standard-function fallbacks of the
// inline tan and sin/cos. Every operation is the same IEEE one in both kernels, so on x86-64 (no FMA
// in the build) the costs are equal bit for bit; elsewhere the compiler may contract multiply-adds
// differently in the two, so there a relative 1e-6 is allowed.
TEST(RolloutCosts, EqualTheReferenceKernelOnRandomProblems) {
  std::vector<int> widths{4};
  if (rolloutLanes() == 8) widths.push_back(8);
  int blocked = 0, fallbacks = 0, compared = 0;
  for (uint32_t seed = 1; seed <= 24; ++seed) {
    const RandomKernelProblem pr = randomKernelProblem(seed);
    const BicycleParams& veh = pr.cfg.vehicle;
    const BicycleStepper<float> stepper(veh, pr.cfg.dt);
    const CostVolume::Frame frame = pr.volume->frameAt(pr.s0.x, pr.s0.y);
    std::vector<RolloutResult> want(pr.K);
    rolloutCostsReference(*pr.volume, frame, stepper, pr.s0, pr.controls.data(), pr.K, pr.T, pr.terms, want.data());
    for (int lanes : widths) {
      std::vector<RolloutResult> got(pr.K);
      rolloutCostsWithLanes(lanes, *pr.volume, frame, stepper, pr.s0, pr.controls.data(), pr.K, pr.T, pr.terms,
                            got.data());
      for (int k = 0; k < pr.K; ++k) {
        EXPECT_EQ(got[k].blocked, want[k].blocked) << "seed " << seed << " lanes " << lanes << " k " << k;
#if defined(__x86_64__)
        EXPECT_EQ(got[k].cost, want[k].cost) << "seed " << seed << " lanes " << lanes << " k " << k;
#else
        EXPECT_NEAR(got[k].cost, want[k].cost, 1e-6 * std::abs(want[k].cost)) << "seed " << seed << " k " << k;
#endif
        ++compared;
      }
    }
    for (int k = 0; k < pr.K; ++k) blocked += want[k].blocked;
    // Did the hard turns reach the fallbacks? (|mean steering| > 1 rad or a half turn > 0.4 rad.)
    fallbacks += veh.delta_max > 1.0 || veh.v_max * std::tan(veh.delta_max) * pr.cfg.dt / (2.0 * veh.wheelbase) > 0.4;
  }
  EXPECT_GT(blocked, 0);  // the cases were exercised
  EXPECT_GT(fallbacks, 0);
  EXPECT_GT(compared, 200);
}

TEST(RolloutCosts, WithLanesRejectsAWidthThisCpuDoesNotRun) {
  Grid learned(testGeometry());
  learned.add("cost", 0.0f);
  const auto volume = makeVolume(learned);
  const BicycleStepper<float> stepper(testConfig().vehicle, 0.1);
  std::vector<float> controls(2, 0.f);
  RolloutResult out;
  const RolloutTerms terms;
  EXPECT_THROW(rolloutCostsWithLanes(3, *volume, volume->frameAt(0, 0), stepper, VehicleState{}, controls.data(), 1, 1,
                                     terms, &out),
               std::invalid_argument);
  if (rolloutLanes() == 4) {
    EXPECT_THROW(rolloutCostsWithLanes(8, *volume, volume->frameAt(0, 0), stepper, VehicleState{}, controls.data(), 1,
                                       1, terms, &out),
                 std::invalid_argument);
  }
  EXPECT_TRUE(rolloutLanes() == 4 || rolloutLanes() == 8);
}

// Cost of one straight rollout at constant speed v for n steps on `volume` (the vehicle already
// at v, so every step covers v dt), goal weight 0: the map term alone.
double straightMapCost(const CostVolume& volume, double v, int n, bool per_distance, float reference) {
  const MppiConfig cfg = testConfig();
  const BicycleStepper<float> stepper(cfg.vehicle, cfg.dt);
  std::vector<float> controls(static_cast<size_t>(n) * 2, 0.f);
  for (int t = 0; t < n; ++t) controls[2 * t] = static_cast<float>(v);
  VehicleState s0;
  s0.v = v;
  RolloutTerms terms;
  terms.goal_weight = 0.f;
  terms.per_distance = per_distance;
  terms.distance_scale = 1.f / reference;
  RolloutResult out;
  rolloutCosts(volume, volume.frameAt(0.0, 0.0), stepper, s0, controls.data(), 1, n, terms, &out);
  EXPECT_FALSE(out.blocked);
  return out.cost;
}

// Per distance: standing still pays no map cost (per step it pays every step); at the reference
// speed a step costs what it does per step; at half the speed the same stretch of ground costs the
// same (per step: twice as much, because it takes twice the steps).
TEST(RolloutCosts, PerDistanceChargesTheGroundNotTheTime) {
  Grid uniform(testGeometry());
  uniform.add("cost", 0.4f);
  const auto flat = makeVolume(uniform);
  EXPECT_EQ(straightMapCost(*flat, 0.0, 30, true, 2.f), 0.0);
  EXPECT_NEAR(straightMapCost(*flat, 0.0, 30, false, 2.f), 30 * 0.4, 1e-5);
  EXPECT_NEAR(straightMapCost(*flat, 2.0, 30, true, 2.f), straightMapCost(*flat, 2.0, 30, false, 2.f), 1e-5);
  const double fast = straightMapCost(*flat, 2.0, 20, true, 2.f);  // 4 m in 20 steps
  const double slow = straightMapCost(*flat, 1.0, 40, true, 2.f);  // the same 4 m in 40 steps
  EXPECT_NEAR(fast, 20 * 0.4, 1e-4);
  EXPECT_NEAR(slow, fast, 1e-4);
  EXPECT_NEAR(straightMapCost(*flat, 1.0, 40, false, 2.f), 2.0 * straightMapCost(*flat, 2.0, 20, false, 2.f), 1e-4);
  // On ground whose cost varies along the way the two sample it at different points: per metre
  // they agree to the Riemann sums' difference.
  Grid ramp(testGeometry());
  addLayer(ramp, "cost", [](double x, double) { return float(0.2 + 0.05 * x); });
  const auto sloped = makeVolume(ramp);
  const double fast_ramp = straightMapCost(*sloped, 2.0, 40, true, 2.f);  // 8 m
  const double slow_ramp = straightMapCost(*sloped, 1.0, 80, true, 2.f);
  EXPECT_NEAR(slow_ramp, fast_ramp, 0.02 * fast_ramp);
}

// The option is wired through the solver: the default is the paper's per-step sum, and
// explicitly per_step gives the same results bit for bit (the reference speed unused).
TEST(Mppi, MapCostPerStepIsThePaperBitForBit) {
  EXPECT_EQ(MppiConfig().map_cost, MapCost::kPerStep);
  EXPECT_EQ(parseMapCost("per_step"), MapCost::kPerStep);
  EXPECT_EQ(parseMapCost("per_distance"), MapCost::kPerDistance);
  EXPECT_STREQ(toString(MapCost::kPerDistance), "per_distance");
  EXPECT_THROW(parseMapCost("per_metre"), std::invalid_argument);
  Grid learned(testGeometry());
  addLayer(learned, "cost", [](double x, double y) { return float(0.3 + 0.2 * std::sin(x) * std::cos(y)); });
  const auto volume = makeVolume(learned);
  auto run = [&](const MppiConfig& c) {
    Mppi mppi(c);
    mppi.setCostVolume(volume);
    mppi.setGoal(Eigen::Vector2d(20.0, 3.0));
    return drive(mppi, VehicleState(), 20, BicycleModel(c.vehicle));
  };
  const MppiConfig paper = testConfig(5);
  MppiConfig explicit_step = paper;
  explicit_step.map_cost = MapCost::kPerStep;
  explicit_step.map_cost_reference_speed = 1.234;
  MppiConfig distance = paper;
  distance.map_cost = MapCost::kPerDistance;
  distance.map_cost_reference_speed = 3.0;
  const Trace a = run(paper), b = run(explicit_step), d = run(distance);
  ASSERT_EQ(a.results.size(), b.results.size());
  for (size_t i = 0; i < a.results.size(); ++i) {
    EXPECT_EQ(a.results[i].min_cost, b.results[i].min_cost) << i;
    EXPECT_EQ(a.results[i].command.v_des, b.results[i].command.v_des) << i;
    EXPECT_EQ(a.results[i].command.delta_des, b.results[i].command.delta_des) << i;
  }
  EXPECT_NE(a.results[0].min_cost, d.results[0].min_cost);  // and per_distance is not the same
}

// From a standstill just before a long patch of cost 1.2 per step across the whole map (the goal
// beyond it), the rollouts near the nominal (v_des 0) creep: per step each creeping step costs
// more than the metres it gains are worth, and the vehicle waits in front of ground it could cross
// at speed (the paper's known limit); per distance a metre of the patch costs
// 1.2 / (3 m/s x 0.1 s) = 4 < K_g = 5 at any speed, and the vehicle crosses.
TEST_P(MppiBehaviour, PerDistanceCrossesACostlyPatchThatPerStepWaitsBefore) {
  Grid learned(testGeometry());
  addLayer(learned, "cost", [](double x, double) { return x > 0.5 && x < 8.0 ? 1.2f : 0.0f; });
  const auto volume = makeVolume(learned);
  auto run = [&](const MppiConfig& c) {
    Mppi mppi(c);
    mppi.setCostVolume(volume);
    mppi.setGoal(Eigen::Vector2d(20.0, 0.0));
    return drive(mppi, VehicleState(), 80, BicycleModel(c.vehicle));
  };
  const MppiConfig paper = testConfig(GetParam());
  MppiConfig distance = paper;
  distance.map_cost = MapCost::kPerDistance;
  distance.map_cost_reference_speed = 3.0;
  const Trace per_step = run(paper), per_distance = run(distance);
  EXPECT_GT(per_distance.states.back().x, 9.0);  // crossed the patch
  EXPECT_LT(per_step.states.back().x, 1.0);      // waited in front of it
}

// Retuning weights keeps the warm start (the next solve continues the sequence); a structural
// change is refused and changes nothing; a bad value throws and changes nothing.
TEST(Mppi, RetuneKeepsTheWarmStartAndRefusesStructuralChanges) {
  const std::unique_ptr<Mppi> solver = solverOnFlatMap();
  Mppi& mppi = *solver;
  VehicleState s;
  s.v = 2.0;
  for (int i = 0; i < 5; ++i) ASSERT_EQ(mppi.solve(s, 0.1 * i).status, MppiStatus::kOk);
  const std::vector<Control> before = mppi.controls();
  MppiConfig c = testConfig();
  c.goal_weight = 7.0;
  c.temperature = 0.5;
  c.footprint_front = 2.5;
  EXPECT_TRUE(mppi.retune(c));
  EXPECT_EQ(mppi.config().goal_weight, 7.0);
  EXPECT_EQ(mppi.config().footprint_front, 2.5);
  EXPECT_EQ(mppi.controls()[3].v_des, before[3].v_des);  // the warm start is still there
  MppiConfig bigger = c;
  bigger.samples = 1024;
  EXPECT_FALSE(mppi.retune(bigger));
  EXPECT_EQ(mppi.config().samples, testConfig().samples);
  MppiConfig bad = c;
  bad.temperature = -1.0;
  EXPECT_THROW(mppi.retune(bad), std::invalid_argument);
  EXPECT_EQ(mppi.config().temperature, 0.5);
  EXPECT_EQ(mppi.solve(s, 0.6).status, MppiStatus::kOk);
}

TEST(FootprintChecks, EvenlySpacedUpToTheFront) {
  RolloutTerms t;
  footprintChecks(0.0, &t);
  EXPECT_EQ(t.checks, 0);
  footprintChecks(2.5, &t);  // the ATV: rear axle to front
  ASSERT_EQ(t.checks, 2);
  EXPECT_FLOAT_EQ(t.check_offset[0], 1.25f);
  EXPECT_FLOAT_EQ(t.check_offset[1], 2.5f);
  footprintChecks(9.0, &t);  // at most kMaxChecks, still ending at the front
  ASSERT_EQ(t.checks, RolloutTerms::kMaxChecks);
  EXPECT_FLOAT_EQ(t.check_offset[RolloutTerms::kMaxChecks - 1], 9.0f);
  MppiConfig c = testConfig();
  c.footprint_front = -1.0;
  EXPECT_THROW(c.validate(), std::invalid_argument);
}

// A straight rollout whose rear axle stops 2 m short of a wall: the point check passes it, the
// footprint check (front 2.5 m ahead) blocks it, and a sideways offset of the wall frees it again.
TEST(RolloutCosts, FootprintCheckBlocksTheFrontNotJustTheRearAxle) {
  Grid learned(testGeometry());
  learned.add("cost", 0.1f);
  Grid local(testGeometry());
  local.add("height_min", 0.0f);
  addLayer(local, "height_max",
           [](double x, double y) { return x > 12.0 && x < 13.0 && std::abs(y) < 3.0 ? 1.0f : 0.0f; });
  const auto volume = makeVolume(learned, &local, 0.5);  // lethal from x = 11.5
  const MppiConfig cfg = testConfig();
  const BicycleStepper<float> stepper(cfg.vehicle, cfg.dt);
  const int T = 31;  // at 3 m/s: about 9.3 m
  std::vector<float> controls(T * 2);
  for (int t = 0; t < T; ++t) controls[2 * t] = 3.0f;
  VehicleState s0;
  s0.v = 3.0;
  const CostVolume::Frame frame = volume->frameAt(s0.x, s0.y);
  RolloutTerms terms;
  terms.goal_x = 20.0f;
  RolloutResult point, footprint, beside;
  rolloutCosts(*volume, frame, stepper, s0, controls.data(), 1, T, terms, &point);
  footprintChecks(2.5, &terms);
  rolloutCosts(*volume, frame, stepper, s0, controls.data(), 1, T, terms, &footprint);
  EXPECT_FALSE(point.blocked);
  EXPECT_TRUE(footprint.blocked);
  VehicleState side = s0;
  side.y = 4.0;  // the wall ends at |y| = 3 (+0.5 inflation): nothing ahead of this one
  rolloutCosts(*volume, volume->frameAt(side.x, side.y), stepper, side, controls.data(), 1, T, terms, &beside);
  EXPECT_FALSE(beside.blocked);
}

TEST(ShiftSequence, ShiftsByFractionalStepsAndHoldsTheEnd) {
  // v channel 0, 1, 2, 3, 4; delta channel 10 * that.
  std::vector<float> in, out(10);
  for (int j = 0; j < 5; ++j) {
    in.push_back(float(j));
    in.push_back(10.f * j);
  }
  shiftSequence(in.data(), out.data(), 5, 1.5);
  const float expect_v[] = {1.5f, 2.5f, 3.5f, 4.f, 4.f};
  for (int j = 0; j < 5; ++j) {
    EXPECT_FLOAT_EQ(out[2 * j], expect_v[j]);
    EXPECT_FLOAT_EQ(out[2 * j + 1], 10.f * expect_v[j]);
  }
  shiftSequence(in.data(), out.data(), 5, 0.0);
  for (int j = 0; j < 10; ++j) EXPECT_EQ(out[j], in[j]);
}

TEST(MppiConfig, DefaultsAreValid) {
  MppiConfig c;
  EXPECT_NO_THROW(c.validate());
  EXPECT_GE(c.samples, 1024);
  EXPECT_EQ(c.horizon, 50);
  EXPECT_DOUBLE_EQ(c.dt, 0.1);
}

// Every bad parameter throws std::invalid_argument whose message names it.
TEST(MppiConfig, RejectsBadParametersByName) {
  const double nan = std::numeric_limits<double>::quiet_NaN();
  struct Case {
    std::string name;
    std::function<void(MppiConfig&)> spoil;
  };
  const std::vector<Case> cases = {
      {"samples", [](MppiConfig& c) { c.samples = 0; }},
      {"horizon", [](MppiConfig& c) { c.horizon = 0; }},
      {"dt", [&](MppiConfig& c) { c.dt = nan; }},
      {"dt", [](MppiConfig& c) { c.dt = -0.1; }},
      {"temperature", [](MppiConfig& c) { c.temperature = 0.0; }},
      {"control_cost_weight", [](MppiConfig& c) { c.control_cost_weight = -1.0; }},
      {"sigma_v", [](MppiConfig& c) { c.sigma_v = 0.0; }},
      {"sigma_delta", [&](MppiConfig& c) { c.sigma_delta = nan; }},
      {"noise_correlation", [](MppiConfig& c) { c.noise_correlation = 1.0; }},
      {"map_weight", [](MppiConfig& c) { c.map_weight = -1.0; }},
      {"goal_weight", [&](MppiConfig& c) { c.goal_weight = nan; }},
      {"map_cost_reference_speed",
       [](MppiConfig& c) {
         c.map_cost = MapCost::kPerDistance;
         c.map_cost_reference_speed = 0.0;
       }},
      {"map_cost", [](MppiConfig& c) { c.map_cost = static_cast<MapCost>(7); }},
      {"blocked_cost", [](MppiConfig& c) { c.blocked_cost = 0.0; }},
      {"threads", [](MppiConfig& c) { c.threads = 0; }},
      {"smoothing_half_window", [](MppiConfig& c) { c.smoothing_half_window = -1; }},
      {"smoothing_half_window", [](MppiConfig& c) { c.smoothing_half_window = c.horizon; }},
      {"smoothing_order", [](MppiConfig& c) { c.smoothing_order = 2 * c.smoothing_half_window + 1; }},
      {"waypoint_radius", [](MppiConfig& c) { c.waypoint_radius = 0.0; }},
      {"wheelbase", [](MppiConfig& c) { c.vehicle.wheelbase = 0.0; }},
      {"k_v", [](MppiConfig& c) { c.vehicle.k_v = -1.0; }},
      {"delta_max", [](MppiConfig& c) { c.vehicle.delta_max = 1.6; }},
      {"v_max", [](MppiConfig& c) { c.vehicle.v_max = -1.0; }},
  };
  for (const Case& k : cases) {
    MppiConfig c;
    k.spoil(c);
    try {
      c.validate();
      ADD_FAILURE() << "no exception for bad " << k.name;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(k.name), std::string::npos) << e.what();
    }
    EXPECT_THROW(Mppi m(c), std::invalid_argument) << k.name;
  }
}

}  // namespace
}  // namespace hdif
