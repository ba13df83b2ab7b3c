// The MPPI nodelet's settings (include/hdif/ros/mppi_params.hpp): start-up parameter checks and the
// solver / pipeline configs built from the dynamic_reconfigure set, without a ROS master.
#include <gtest/gtest.h>

#include <cmath>
#include <hdif/ros/mppi_params.hpp>
#include <limits>
#include <string>
#include <vector>

namespace {

namespace glue = hdif::glue;

TEST(MppiParams, StartupDefaultsPassUnchanged) {
  glue::StartupParams p;
  EXPECT_TRUE(glue::checkStartup(p).empty());
  EXPECT_DOUBLE_EQ(p.control_rate, 20.0);
  EXPECT_EQ(p.threads, 1);
  EXPECT_EQ(p.seed, 1);
  EXPECT_EQ(p.rollouts_shown, 16);
  EXPECT_EQ(p.base_frame, "base_link");
  EXPECT_EQ(p.lethal_source, glue::LethalSource::kAuto);
  EXPECT_EQ(p.simple_goal_topic, "/move_base_simple/goal");
  EXPECT_DOUBLE_EQ(p.solve_deadline, 1.0);
  EXPECT_DOUBLE_EQ(p.action_stuck_timeout, 3.0);
}

TEST(MppiParams, BadStartupValuesFallBackWithOneLineEach) {
  glue::StartupParams p;
  p.control_rate = 0.0;
  p.solve_deadline = std::numeric_limits<double>::quiet_NaN();
  p.lethal_source_name = "lidar";
  p.action_stuck_timeout = -1.0;
  const std::vector<std::string> problems = glue::checkStartup(p);
  ASSERT_EQ(problems.size(), 4u);
  EXPECT_EQ(problems[0], "~control_rate must be > 0, got 0; using 20");
  EXPECT_EQ(problems[1], "~solve_deadline must be >= 0, got nan; using 1");
  EXPECT_EQ(problems[2], "lethal_source must be one of auto, costmap, local_map, none; got 'lidar'; using auto");
  EXPECT_EQ(problems[3], "~action_stuck_timeout must be >= 0, got -1; using 3");
  EXPECT_DOUBLE_EQ(p.control_rate, 20.0);
  EXPECT_DOUBLE_EQ(p.solve_deadline, 1.0);
  EXPECT_EQ(p.lethal_source, glue::LethalSource::kAuto);
  EXPECT_DOUBLE_EQ(p.action_stuck_timeout, 3.0);

  // Clamps where a clamp is the meaning; no message for them.
  glue::StartupParams q;
  q.threads = 0;
  q.seed = -4;
  q.rollouts_shown = -1;
  q.lockstep_odom_wait = -0.5;
  q.base_frame = "//base";
  q.lethal_source_name = "local_map";
  q.control_rate = std::numeric_limits<double>::infinity();
  ASSERT_EQ(glue::checkStartup(q).size(), 1u);  // the infinite rate only
  EXPECT_EQ(q.threads, 1);
  EXPECT_EQ(q.seed, 0);
  EXPECT_EQ(q.rollouts_shown, 0);
  EXPECT_DOUBLE_EQ(q.lockstep_odom_wait, 0.0);
  EXPECT_EQ(q.base_frame, "base");
  EXPECT_EQ(q.lethal_source, glue::LethalSource::kLocalMap);
}

hdif::MppiControllerConfig defaults() { return hdif::MppiControllerConfig::__getDefault__(); }

TEST(MppiParams, SolverConfigFromTheReconfigurableSet) {
  hdif::MppiControllerConfig p = defaults();
  p.samples = 300;
  p.horizon = 40;
  p.temperature = 0.7;
  p.sigma_v = 0.3;
  p.waypoint_radius = 1.5;
  p.target_speed = 50.0;  // beyond the vehicle: capped at its v_max
  p.map_cost = "per_distance";
  p.map_cost_reference_speed = 0.0;
  glue::SolverContext ctx;
  ctx.threads = 3;
  ctx.seed = 9;
  ctx.vehicle.v_max = 4.0;
  hdif::MppiConfig c = glue::solverConfig(p, ctx);
  EXPECT_EQ(c.samples, 300);
  EXPECT_EQ(c.horizon, 40);
  EXPECT_DOUBLE_EQ(c.temperature, 0.7);
  EXPECT_DOUBLE_EQ(c.sigma_v, 0.3);
  EXPECT_DOUBLE_EQ(c.waypoint_radius, 1.5);
  EXPECT_EQ(c.threads, 3);
  EXPECT_EQ(c.seed, 9u);
  EXPECT_DOUBLE_EQ(c.vehicle.v_des_max, 4.0);
  EXPECT_EQ(c.map_cost, hdif::MapCost::kPerDistance);
  EXPECT_DOUBLE_EQ(c.map_cost_reference_speed, 4.0);  // 0 = the target speed in force
  EXPECT_NO_THROW(c.validate());

  // The deadline's cap bounds K; a negative target speed is a standstill.
  ctx.samples_cap = 64;
  p.target_speed = -1.0;
  p.map_cost_reference_speed = 2.5;
  c = glue::solverConfig(p, ctx);
  EXPECT_EQ(c.samples, 64);
  EXPECT_DOUBLE_EQ(c.vehicle.v_des_max, 0.0);
  EXPECT_DOUBLE_EQ(c.map_cost_reference_speed, 2.5);
  ctx.samples_cap = 1000;  // a cap above K changes nothing
  EXPECT_EQ(glue::solverConfig(p, ctx).samples, 300);

  p.map_cost = "per_lap";
  EXPECT_THROW(glue::solverConfig(p, ctx), std::invalid_argument);
}

// The raised goal weight: off by default (the paper's fixed K_g), both parameters reach the solver,
// and a factor below 1 is a refused reconfigure, not a solver that throws later.
TEST(MppiParams, UnavoidableCostMarginReachesTheSolver) {
  hdif::MppiControllerConfig p = defaults();
  glue::SolverContext ctx;
  EXPECT_EQ(glue::solverConfig(p, ctx).unavoidable_cost_margin, 0.0);
  EXPECT_DOUBLE_EQ(glue::solverConfig(p, ctx).goal_weight_max_factor, 4.0);
  p.unavoidable_cost_margin = 0.25;
  p.goal_weight_max_factor = 3.0;
  const hdif::MppiConfig c = glue::solverConfig(p, ctx);
  EXPECT_DOUBLE_EQ(c.unavoidable_cost_margin, 0.25);
  EXPECT_DOUBLE_EQ(c.goal_weight_max_factor, 3.0);
  EXPECT_EQ(glue::reconfigureProblem(p, ctx, glue::LethalSource::kAuto), "");
  p.goal_weight_max_factor = 0.5;
  EXPECT_NE(glue::reconfigureProblem(p, ctx, glue::LethalSource::kAuto).find("goal_weight_max_factor"),
            std::string::npos);
}

TEST(MppiParams, PipelineConfigFromTheReconfigurableSet) {
  hdif::MppiControllerConfig p = defaults();
  p.use_learned_cost = false;
  p.speed_aware = true;
  p.learned_weight = 2.0;
  p.unknown_cost = 0.7;
  p.unknown_model = "expected";
  p.min_confidence = 0.4;
  p.uncertainty_unknown_above = 0.006;
  p.external_lethal_threshold = 80;
  p.lethal_height = 0.3;
  p.lethal_inflation_radius = 0.9;
  p.ground_window = 1.5;
  const glue::CostmapPipelineConfig c = glue::pipelineConfig(p, glue::LethalSource::kNone, glue::SolverContext());
  EXPECT_FALSE(c.fusion.use_learned);
  EXPECT_TRUE(c.fusion.use_speed_layers);
  EXPECT_DOUBLE_EQ(c.fusion.learned_weight, 2.0);
  EXPECT_DOUBLE_EQ(c.fusion.unknown_cost, 0.7);
  EXPECT_EQ(c.fusion.unknown_model, hdif::UnknownModel::kExpected);
  EXPECT_DOUBLE_EQ(c.min_confidence, 0.4);
  EXPECT_DOUBLE_EQ(c.fusion.uncertainty_unknown_above, 0.006);
  EXPECT_EQ(c.fusion.uncertainty_layer, "uncertainty");
  EXPECT_EQ(c.fusion.external_lethal_threshold, 80);
  EXPECT_DOUBLE_EQ(c.lethal.height_threshold, 0.3);
  EXPECT_DOUBLE_EQ(c.lethal.inflation_radius, 0.9);
  EXPECT_DOUBLE_EQ(c.lethal.ground_window, 1.5);
  EXPECT_EQ(c.lethal_source, glue::LethalSource::kNone);
  EXPECT_EQ(c.fusion.passable_cost_cap, 0.0);  // passable_cost_ratio 0: the paper's fusion
  p.unknown_model = "guess";
  EXPECT_THROW(glue::pipelineConfig(p, glue::LethalSource::kAuto, glue::SolverContext()), std::invalid_argument);
}

// passable_cost_ratio becomes the fusion's cap from the solver the same parameters build: a fraction
// of what the goal term pays per metre, at the reference speed per distance (0 = the target speed in
// force, capped by the vehicle), at full throttle's mean speed from standstill per step. A ratio the
// objective cannot bound by (no goal term) is refused like any bad parameter.
TEST(MppiParams, PassableCostRatioBecomesTheFusionsCapFromTheSolversObjective) {
  hdif::MppiControllerConfig p = defaults();
  EXPECT_EQ(p.passable_cost_ratio, 0.0);
  glue::SolverContext ctx;
  ctx.vehicle.v_max = 3.0;
  p.passable_cost_ratio = 0.7;
  p.goal_weight = 5.0;
  p.target_speed = 3.5;  // above the vehicle's 3 m/s: the solver drives at 3
  p.map_cost = "per_distance";
  p.map_cost_reference_speed = 0.0;
  EXPECT_NEAR(glue::pipelineConfig(p, glue::LethalSource::kAuto, ctx).fusion.passable_cost_cap, 0.7 * 5.0 * 3.0 * 0.1,
              1e-12);
  p.map_cost_reference_speed = 2.0;
  EXPECT_NEAR(glue::pipelineConfig(p, glue::LethalSource::kAuto, ctx).fusion.passable_cost_cap, 0.7 * 5.0 * 2.0 * 0.1,
              1e-12);
  p.map_cost = "per_step";
  const hdif::MppiConfig solver = glue::solverConfig(p, ctx);
  EXPECT_DOUBLE_EQ(glue::pipelineConfig(p, glue::LethalSource::kAuto, ctx).fusion.passable_cost_cap,
                   hdif::passableCostCap(solver, 0.7));
  EXPECT_NEAR(hdif::fullThrottleMeanSpeed(solver), 3.0 * (1.0 - (1.0 - std::exp(-5.0)) / 5.0), 1e-12);
  EXPECT_EQ(glue::reconfigureProblem(p, ctx, glue::LethalSource::kAuto), "");
  p.goal_weight = 0.0;
  EXPECT_THROW(glue::pipelineConfig(p, glue::LethalSource::kAuto, ctx), std::invalid_argument);
  EXPECT_NE(glue::reconfigureProblem(p, ctx, glue::LethalSource::kAuto).find("passableCostCap"), std::string::npos);
  p.passable_cost_ratio = 0.0;  // off: no goal term is no concern of the fusion's
  EXPECT_EQ(glue::pipelineConfig(p, glue::LethalSource::kAuto, ctx).fusion.passable_cost_cap, 0.0);
}

TEST(MppiParams, ReconfigureProblemChecksBothConfigsAtTheConfiguredK) {
  const glue::SolverContext ctx;
  hdif::MppiControllerConfig p = defaults();
  EXPECT_EQ(glue::reconfigureProblem(p, ctx, glue::LethalSource::kAuto), "");
  p.map_cost = "per_lap";
  EXPECT_NE(glue::reconfigureProblem(p, ctx, glue::LethalSource::kAuto).find("map_cost"), std::string::npos);
  p = defaults();
  p.min_confidence = 2.0;
  EXPECT_EQ(glue::reconfigureProblem(p, ctx, glue::LethalSource::kAuto), "min_confidence must be in [0, 1]");
  // A cap does not make a bad K acceptable.
  p = defaults();
  p.samples = 0;
  glue::SolverContext capped;
  capped.samples_cap = 16;
  EXPECT_NE(glue::reconfigureProblem(p, capped, glue::LethalSource::kAuto), "");
}

}  // namespace
