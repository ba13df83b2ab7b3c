// The unavoidable map cost per metre (hdif/unavoidable_cost.hpp) on hand-made cost volumes whose
// answer is known, and the goal weight raised from it.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>
#include <memory>
#include <vector>

#include "hdif/cost_volume.hpp"
#include "hdif/mppi.hpp"
#include "hdif/unavoidable_cost.hpp"

namespace hdif {
namespace {

// 60 x 30 m at 0.1 m around (20, 0); the vehicle at the origin, the goal far along +x.
GridGeometry geometry() {
  GridGeometry g;
  g.resolution = 0.1;
  g.rows = 600;
  g.cols = 300;
  g.center = {20.0, 0.0};
  g.frame_id = "odom";
  return g;
}

struct Volume {
  std::vector<Grid::Layer> layers;
  Grid::Layer lethal;
  std::shared_ptr<const CostVolume> volume;
};

// One layer per speed in `speeds`, cost(x, y, v) at each cell; lethal where lethal(x, y).
Volume makeVolume(const std::vector<double>& speeds, const std::function<float(double, double, double)>& cost,
                  const std::function<bool(double, double)>& lethal = nullptr) {
  Grid grid(geometry());
  Volume out;
  out.lethal = Grid::Layer::Zero(grid.rows(), grid.cols());
  for (double v : speeds) {
    Grid::Layer l(grid.rows(), grid.cols());
    for (int c = 0; c < grid.cols(); ++c)
      for (int r = 0; r < grid.rows(); ++r) {
        const Eigen::Vector2d p = grid.position(r, c);
        l(r, c) = cost(p.x(), p.y(), v);
        if (lethal && lethal(p.x(), p.y())) out.lethal(r, c) = 1.f;
      }
    out.layers.push_back(l);
  }
  std::vector<const Grid::Layer*> ptrs;
  for (const Grid::Layer& l : out.layers) ptrs.push_back(&l);
  out.volume = std::make_shared<CostVolume>(grid.geometry(), speeds, ptrs, &out.lethal, 0.5f);
  return out;
}

MppiConfig config(MapCost objective) {
  MppiConfig c;
  c.horizon = 50;
  c.dt = 0.1;
  c.vehicle.v_max = c.vehicle.v_des_max = 3.0;  // reach 15 m
  c.map_cost = objective;
  c.map_cost_reference_speed = 3.0;
  c.goal_weight = 5.0;
  c.unavoidable_cost_margin = 0.25;
  return c;
}

double bound(const Volume& v, const MppiConfig& c, const Eigen::Vector2d& goal = {40.0, 0.0}) {
  const VehicleState s;
  return unavoidableCostPerMetre(*v.volume, v.volume->frameAt(0.0, 0.0), c, s, goal);
}

// Full throttle's mean speed from standstill over the horizon: the per-step bound's speed.
double full() { return fullThrottleMeanSpeed(config(MapCost::kPerStep)); }  // 2.40 m/s

// Uniform ground: every way costs the same, so the bound is that ground's cost per metre: per step at
// full throttle's mean speed (the cheapest per metre when the cost does not grow with speed), per
// distance at the reference speed.
TEST(UnavoidableCost, UniformGroundCostsItsOwnCostPerMetre) {
  const Volume v = makeVolume({1.0, 3.0, 5.0}, [](double, double, double) { return 3.0f; });
  EXPECT_NEAR(bound(v, config(MapCost::kPerStep)), 3.0 / (full() * 0.1), 1e-4);
  EXPECT_NEAR(bound(v, config(MapCost::kPerDistance)), 3.0 / (3.0 * 0.1), 1e-4);
  MppiConfig heavy = config(MapCost::kPerDistance);
  heavy.map_weight = 2.0;
  EXPECT_NEAR(bound(v, heavy), 2.0 * 10.0, 1e-3);
}

// Cost growing with speed: per step the cheapest crossing per metre is at the speed where c(v) / v is
// least (here c = 0.5 + v: the fastest, full throttle's mean speed); per distance the slowest
// speed's cost (1.5 / 0.3), the knots below the top speed being candidates.
TEST(UnavoidableCost, TheCheapestSpeedIsTaken) {
  const Volume v = makeVolume({1.0, 3.0, 5.0}, [](double, double, double s) { return static_cast<float>(0.5 + s); });
  EXPECT_NEAR(bound(v, config(MapCost::kPerStep)), (0.5 + full()) / (full() * 0.1), 1e-3);
  EXPECT_NEAR(bound(v, config(MapCost::kPerDistance)), 1.5 / 0.3, 1e-3);
}

// A cheap lane 1 m to the side, as deep as the reach: a way around costly ground exists, so the
// bound is the lane's cost, not the costly ground's. 2.5 m to the side the strips near the end of the
// 15 m reach do not get to it (a path there would be longer than the reach), so those count the
// costly ground: one strip of 60 (0.25 m) at 14.875 m, where the reach disk is 1.93 m wide.
TEST(UnavoidableCost, ACheapWayAroundSetsTheBound) {
  const Volume v = makeVolume({3.0}, [](double, double y, double) { return (y > 0.5 && y < 1.5) ? 0.4f : 3.0f; });
  EXPECT_NEAR(bound(v, config(MapCost::kPerDistance)), 0.4 / 0.3, 1e-3);
  const Volume far = makeVolume({3.0}, [](double, double y, double) { return (y > 2.0 && y < 3.0) ? 0.4f : 3.0f; });
  EXPECT_NEAR(bound(far, config(MapCost::kPerDistance)), (59.0 * 0.4 + 3.0) / 60.0 / 0.3, 1e-3);
}

// A band across the whole width from 8 to 20 m, cheap ground before it (per distance: 0.4 / 0.3 and
// 3 / 0.3 per metre). The dearest stretch from the vehicle is the whole reach: 8 cheap metres, 7 of
// the band (strips of 0.25 m). From inside the band (x = 12) it is the band's 8 remaining metres.
TEST(UnavoidableCost, TheDearestStretchAheadSetsTheBound) {
  const Volume v = makeVolume({3.0}, [](double x, double, double) { return (x > 8.0 && x < 20.0) ? 3.0f : 0.4f; });
  const MppiConfig c = config(MapCost::kPerDistance);
  EXPECT_NEAR(bound(v, c), (8.0 * 0.4 + 7.0 * 3.0) / 15.0 / 0.3, 0.02);
  VehicleState in_band;
  in_band.x = 12.0;
  EXPECT_NEAR(unavoidableCostPerMetre(*v.volume, v.volume->frameAt(12.0, 0.0), c, in_band, {40.0, 0.0}), 10.0, 1e-3);
  // Goal at 10 m: the strips reach the goal only.
  EXPECT_NEAR(bound(v, c, {10.0, 0.0}), (8.0 * 0.4 + 2.0 * 3.0) / 10.0 / 0.3, 0.02);
  // The same band towards a goal along +y: it lies beside the way, not across it.
  EXPECT_NEAR(bound(v, c, {0.0, 14.0}), 0.4 / 0.3, 1e-3);
}

// A lethal wall across the way: no way forward to price; nothing is raised, the lethal layer decides.
TEST(UnavoidableCost, ALethalWallAcrossGivesNoBound) {
  const Volume v = makeVolume(
      {3.0}, [](double, double, double) { return 3.0f; }, [](double x, double) { return x > 5.0 && x < 6.0; });
  EXPECT_EQ(bound(v, config(MapCost::kPerStep)), 0.0);
  // Goal reached: nothing ahead.
  const Volume u = makeVolume({3.0}, [](double, double, double) { return 3.0f; });
  EXPECT_EQ(bound(u, config(MapCost::kPerStep), {0.0, 0.0}), 0.0);
}

TEST(UnavoidableCost, RaisedGoalWeight) {
  MppiConfig c = config(MapCost::kPerStep);
  EXPECT_EQ(raisedGoalWeight(c, 1.0), 5.0);            // (1.25 x 1) < K_g: K_g
  EXPECT_DOUBLE_EQ(raisedGoalWeight(c, 8.0), 10.0);    // 1.25 x 8
  EXPECT_DOUBLE_EQ(raisedGoalWeight(c, 100.0), 20.0);  // capped at 4 x K_g
  EXPECT_EQ(raisedGoalWeight(c, std::nan("")), 5.0);
  c.unavoidable_cost_margin = 0.0;  // off: the paper's K_g whatever the ground
  EXPECT_EQ(raisedGoalWeight(c, 100.0), 5.0);
  c.unavoidable_cost_margin = -1.0;
  EXPECT_THROW(c.validate(), std::invalid_argument);
  c.unavoidable_cost_margin = 0.25;
  c.goal_weight_max_factor = 0.5;
  EXPECT_THROW(c.validate(), std::invalid_argument);
}

// Where the ground ahead is cheaper per metre than K_g / (1 + margin), nothing is raised, and the
// solver's every output is the paper's, bit for bit (the option changes nothing where no stall can be).
TEST(UnavoidableCost, OnCheapGroundTheSolverIsThePapersBitForBit) {
  const Volume v = makeVolume({1.0, 3.0, 5.0}, [](double x, double y, double s) {
    return static_cast<float>(0.05 * s + ((std::hypot(x - 6.0, y) < 1.0) ? 2.0 : 0.1));  // a costly spot ahead
  });
  MppiConfig off = config(MapCost::kPerStep);
  off.samples = 256;
  off.unavoidable_cost_margin = 0.0;
  MppiConfig on = off;
  on.unavoidable_cost_margin = 0.25;
  Mppi a(off), b(on);
  for (Mppi* m : {&a, &b}) {
    m->setCostVolume(v.volume);
    m->setGoal({30.0, 2.0});
  }
  VehicleState s;
  s.v = 1.0;
  for (int i = 0; i < 5; ++i) {
    const MppiResult ra = a.solve(s, 0.1 * i), rb = b.solve(s, 0.1 * i);
    EXPECT_EQ(ra.command.v_des, rb.command.v_des);
    EXPECT_EQ(ra.command.delta_des, rb.command.delta_des);
    EXPECT_EQ(ra.min_cost, rb.min_cost);
    EXPECT_EQ(rb.goal_weight, 5.0);
    EXPECT_GT(rb.unavoidable_cost_per_m, 0.0);
    EXPECT_EQ(ra.unavoidable_cost_per_m, 0.0);
    s.x += 0.1;
  }
}

}  // namespace
}  // namespace hdif
