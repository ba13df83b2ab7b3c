// The MPPI nodelet's reasons to stop (include/hdif/ros/mppi_watchdog.hpp): the step's input
// checks in their order, the watchdog thread's tick, the solve verdicts and the solve deadline.
#include <gtest/gtest.h>

#include <hdif/ros/mppi_watchdog.hpp>
#include <string>

namespace {

namespace glue = hdif::glue;
using diagnostic_msgs::DiagnosticStatus;

// Inputs a step can plan on at t = 100 s (costmap and odometry 0.1 s old, a goal ahead).
glue::StepInputs fresh() {
  glue::StepInputs in;
  in.have_solver = true;
  in.costmap_received = true;
  in.costmap_stamp = 99.9;
  in.odom_received = true;
  in.have_odom = true;
  in.odom_stamp = 99.9;
  in.have_goal = true;
  return in;
}

std::string keyOf(const glue::StepInputs& in) {
  const auto v = glue::stepVerdict(in, 100.0, 0.3, 0.2);
  return v ? v->key : "plan";
}

TEST(MppiWatchdog, StepVerdictsInTheirOrder) {
  EXPECT_EQ(keyOf(fresh()), "plan");
  // Each reason on its own, and the more fundamental one winning over every later one.
  glue::StepInputs in = fresh();
  in.have_goal = false;
  EXPECT_EQ(keyOf(in), "no_goal");
  in.goal_reached = true;
  EXPECT_EQ(keyOf(in), "goal_reached");
  in.goal_problem = "goal position is not finite";
  EXPECT_EQ(keyOf(in), "goal_invalid");
  in.odom_stamp = 99.0;
  EXPECT_EQ(keyOf(in), "odom_stale");
  in.odom_problem = "odometry twist is not finite";
  EXPECT_EQ(keyOf(in), "odom_invalid");
  in.costmap_stamp = 50.0;
  EXPECT_EQ(keyOf(in), "costmap_stale");
  in.costmap_problem = "costmap rejected: no learned cost layer";
  EXPECT_EQ(keyOf(in), "costmap_rejected");
  in.have_solver = false;
  in.solver_problem = "MPPI solver not built yet (no parameters)";
  EXPECT_EQ(keyOf(in), "solver");

  const auto solver = glue::stepVerdict(in, 100.0, 0.3, 0.2);
  EXPECT_EQ(solver->level, DiagnosticStatus::ERROR);
  EXPECT_EQ(solver->message, "MPPI solver not built yet (no parameters)");
  in = fresh();
  in.costmap_stamp = 99.0;
  EXPECT_EQ(glue::stepVerdict(in, 100.0, 0.3, 0.2)->message, "stopped: costmap is 1.00 s old (timeout 0.30 s)");
  in = fresh();
  in.have_odom = false;  // received, but every message was rejected
  EXPECT_EQ(glue::stepVerdict(in, 100.0, 0.3, 0.2)->message, "stopped: no odometry received yet");
  in = fresh();
  in.costmap_received = false;
  EXPECT_EQ(glue::stepVerdict(in, 100.0, 0.3, 0.2)->message, "stopped: no costmap received yet");
  in = fresh();
  in.goal_reached = true;
  EXPECT_EQ(glue::stepVerdict(in, 100.0, 0.3, 0.2)->level, DiagnosticStatus::OK);
  in.goal_reached = false;
  in.have_goal = false;
  EXPECT_EQ(glue::stepVerdict(in, 100.0, 0.3, 0.2)->message, "idle: no goal");
}

TEST(MppiWatchdog, StaleInputs) {
  EXPECT_EQ(glue::staleInputs(true, 99.9, true, 99.9, 100.0, 0.3, 0.2), "");
  EXPECT_EQ(glue::staleInputs(true, 99.0, true, 99.0, 100.0, 0.3, 0.2), "costmap is 1.00 s old (timeout 0.30 s)");
  EXPECT_EQ(glue::staleInputs(true, 99.9, true, 99.0, 100.0, 0.3, 0.2), "odometry is 1.00 s old (timeout 0.20 s)");
  EXPECT_EQ(glue::staleInputs(true, 99.9, false, 0.0, 100.0, 0.3, 0.2), "");  // no odometry held: not checked
  EXPECT_EQ(glue::staleInputs(false, 0.0, true, 99.9, 100.0, 0.3, 0.2), "no costmap received yet");
  EXPECT_EQ(glue::staleInputs(true, 101.0, true, 99.9, 100.0, 0.3, 0.2), "costmap is stamped 1.00 s in the future");
}

TEST(MppiWatchdog, TickStopsOnlyWhatMovesOrSolves) {
  // Before both inputs came there is nothing to stop, and the episode state is kept.
  glue::WatchdogTick t = glue::watchdogTick(false, "costmap is 1.00 s old", true, true, true);
  EXPECT_FALSE(t.publish_stop || t.count_stop || t.announce);
  EXPECT_TRUE(t.stopping);
  // Fresh inputs end an episode.
  t = glue::watchdogTick(true, "", true, true, true);
  EXPECT_FALSE(t.publish_stop || t.count_stop || t.announce || t.stopping);
  // Stale while standing and not solving: nothing to do (the control thread stops on its own).
  t = glue::watchdogTick(true, "stale", false, false, false);
  EXPECT_FALSE(t.publish_stop || t.count_stop || t.announce || t.stopping);
  // Stale while moving: stop, count, announce once.
  t = glue::watchdogTick(true, "stale", true, false, false);
  EXPECT_TRUE(t.publish_stop && t.count_stop && t.announce && t.stopping);
  t = glue::watchdogTick(true, "stale", true, false, t.stopping);
  EXPECT_TRUE(t.publish_stop && t.count_stop && t.stopping);
  EXPECT_FALSE(t.announce);
  // Stale while standing inside a solve: the zero command every tick, not counted as a stop.
  t = glue::watchdogTick(true, "stale", false, true, false);
  EXPECT_TRUE(t.publish_stop && t.announce && t.stopping);
  EXPECT_FALSE(t.count_stop);
}

TEST(MppiWatchdog, SolveVerdicts) {
  glue::Verdict v = glue::solveStopVerdict(hdif::MppiStatus::kGoalReached);
  EXPECT_EQ(v.level, DiagnosticStatus::OK);
  EXPECT_EQ(v.key, "goal_reached");
  EXPECT_EQ(v.message, "goal reached");
  v = glue::solveStopVerdict(hdif::MppiStatus::kAllBlocked);
  EXPECT_EQ(v.level, DiagnosticStatus::WARN);
  EXPECT_EQ(v.key, hdif::toString(hdif::MppiStatus::kAllBlocked));
  EXPECT_EQ(v.message, std::string("stopped: ") + hdif::toString(hdif::MppiStatus::kAllBlocked));
  v = glue::solveStopVerdict(hdif::MppiStatus::kInvalidState);
  EXPECT_EQ(v.level, DiagnosticStatus::ERROR);
  EXPECT_EQ(glue::drivingVerdict(true).key, "driving");
  EXPECT_EQ(glue::drivingVerdict(true).level, DiagnosticStatus::OK);
  EXPECT_EQ(glue::drivingVerdict(false).key, "driving_no_lethal");
  EXPECT_EQ(glue::drivingVerdict(false).level, DiagnosticStatus::WARN);
}

TEST(MppiWatchdog, StepOutcomesForTheAction) {
  using glue::StepOutcome;
  EXPECT_EQ(glue::stepOutcome("goal_reached"), StepOutcome::kReached);
  EXPECT_EQ(glue::stepOutcome("goal_invalid"), StepOutcome::kGoalRefused);
  EXPECT_EQ(glue::stepOutcome("goal_tf"), StepOutcome::kNoTransform);
  EXPECT_EQ(glue::stepOutcome(hdif::toString(hdif::MppiStatus::kAllBlocked)), StepOutcome::kBlocked);
  EXPECT_EQ(glue::stepOutcome("driving"), StepOutcome::kDriving);
  EXPECT_EQ(glue::stepOutcome("driving_no_lethal"), StepOutcome::kDriving);
  EXPECT_EQ(glue::stepOutcome("odom_stale"), StepOutcome::kOther);
  // Every verdict key the step functions make maps as the action expects.
  EXPECT_EQ(glue::stepOutcome(glue::solveStopVerdict(hdif::MppiStatus::kGoalReached).key), StepOutcome::kReached);
  EXPECT_EQ(glue::stepOutcome(glue::drivingVerdict(false).key), StepOutcome::kDriving);
}

TEST(MppiWatchdog, SolveDeadlineShrinksAndGrowsTheSamples) {
  // 2048 samples took 100 ms against a 50 ms deadline: K to fit 80 % of it.
  glue::SamplesStep s = glue::adaptSamples(2048, 2048, 100.0, 50.0);
  EXPECT_EQ(s.samples, 819);
  EXPECT_EQ(s.cap, 819);
  EXPECT_EQ(s.note, "samples 819 of 2048: a solve of 2048 took 100 ms, deadline 50 ms");
  // Never below kMinSamples, and no change once there.
  s = glue::adaptSamples(100, 2048, 1e6, 50.0);
  EXPECT_EQ(s.samples, glue::kMinSamples);
  EXPECT_EQ(glue::adaptSamples(glue::kMinSamples, 2048, 1e6, 50.0).samples, glue::kMinSamples);
  // Fast solves grow K back, at most 2x a step and never past the configured K (the cap ends).
  s = glue::adaptSamples(819, 2048, 1.0, 50.0);
  EXPECT_EQ(s.samples, 1638);
  EXPECT_EQ(s.cap, 1638);
  s = glue::adaptSamples(1638, 2048, 1.0, 50.0);
  EXPECT_EQ(s.samples, 2048);
  EXPECT_EQ(s.cap, 0);
  EXPECT_EQ(s.note, "");
  // Between half the deadline and the deadline: settled.
  EXPECT_EQ(glue::adaptSamples(819, 2048, 40.0, 50.0).samples, 819);
  EXPECT_EQ(glue::adaptSamples(2048, 2048, 10.0, 50.0).samples, 2048);
}

}  // namespace
