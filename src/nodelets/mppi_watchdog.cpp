#include <algorithm>
#include <cmath>
#include <cstdio>
#include <hdif/ros/mppi_glue.hpp>
#include <hdif/ros/mppi_watchdog.hpp>

namespace hdif {
namespace glue {

using diagnostic_msgs::DiagnosticStatus;

std::string staleInputs(bool costmap_received, double costmap_stamp, bool have_odom, double odom_stamp, double now,
                        double costmap_timeout, double odom_timeout) {
  std::string why = staleReason("costmap", costmap_received, costmap_stamp, now, costmap_timeout);
  if (why.empty() && have_odom) why = staleReason("odometry", true, odom_stamp, now, odom_timeout);
  return why;
}

std::optional<Verdict> stepVerdict(const StepInputs& in, double now, double costmap_timeout, double odom_timeout) {
  const auto error = [](const std::string& key, const std::string& message) {
    return Verdict{DiagnosticStatus::ERROR, key, message};
  };
  if (!in.have_solver) return error("solver", in.solver_problem);
  if (!in.costmap_problem.empty()) return error("costmap_rejected", in.costmap_problem);
  std::string why = staleReason("costmap", in.costmap_received, in.costmap_stamp, now, costmap_timeout);
  if (!why.empty()) return error("costmap_stale", "stopped: " + why);
  if (!in.odom_problem.empty()) return error("odom_invalid", "stopped: " + in.odom_problem);
  why =
      staleReason("odometry", in.odom_received && in.have_odom, in.have_odom ? in.odom_stamp : 0.0, now, odom_timeout);
  if (!why.empty()) return error("odom_stale", "stopped: " + why);
  if (!in.goal_problem.empty()) return error("goal_invalid", "stopped: " + in.goal_problem);
  if (in.goal_reached) return Verdict{DiagnosticStatus::OK, "goal_reached", "goal reached"};
  if (!in.have_goal) return Verdict{DiagnosticStatus::OK, "no_goal", "idle: no goal"};
  return std::nullopt;
}

Verdict solveStopVerdict(MppiStatus status) {
  if (status == MppiStatus::kGoalReached) return {DiagnosticStatus::OK, "goal_reached", "goal reached"};
  const int8_t level = status == MppiStatus::kAllBlocked ? DiagnosticStatus::WARN : DiagnosticStatus::ERROR;
  return {level, toString(status), std::string("stopped: ") + toString(status)};
}

Verdict drivingVerdict(bool have_lethal_layer) {
  if (have_lethal_layer) return {DiagnosticStatus::OK, "driving", "driving"};
  return {DiagnosticStatus::WARN, "driving_no_lethal", "driving without a lethal-height layer"};
}

StepOutcome stepOutcome(const std::string& verdict_key) {
  if (verdict_key == "goal_reached") return StepOutcome::kReached;
  if (verdict_key == "goal_invalid") return StepOutcome::kGoalRefused;
  if (verdict_key == "goal_tf") return StepOutcome::kNoTransform;
  if (verdict_key == toString(MppiStatus::kAllBlocked)) return StepOutcome::kBlocked;
  if (verdict_key == "driving" || verdict_key == "driving_no_lethal") return StepOutcome::kDriving;
  return StepOutcome::kOther;
}

WatchdogTick watchdogTick(bool inputs_seen, const std::string& stale, bool moving, bool solving, bool stopping) {
  WatchdogTick tick;
  tick.stopping = stopping;
  if (!inputs_seen) return tick;  // nothing ever drove: the control thread idles
  if (stale.empty()) {
    tick.stopping = false;
    return tick;
  }
  // Moving, or busy in a solve (the control thread then sends nothing): zero now, every tick.
  if (!moving && !solving) return tick;
  tick.publish_stop = true;
  tick.count_stop = moving;
  // The control thread's diagnostics wait for its solve: say why now, once an episode.
  tick.announce = !stopping;
  tick.stopping = true;
  return tick;
}

SamplesStep adaptSamples(int current, int configured, double solve_ms, double deadline_ms) {
  SamplesStep step;
  step.samples = current;
  const double fit = current * 0.8 * deadline_ms / std::max(solve_ms, 1e-3);  // K for 80 % of the deadline
  if (solve_ms > deadline_ms && current > kMinSamples)
    step.samples = std::max(kMinSamples, static_cast<int>(fit));
  else if (current < configured && solve_ms < 0.5 * deadline_ms)
    step.samples = std::min({configured, 2 * current, static_cast<int>(fit)});
  if (step.samples == current) return step;
  step.cap = step.samples < configured ? step.samples : 0;
  if (step.cap > 0) {
    char buf[200];
    std::snprintf(buf, sizeof(buf), "samples %d of %d: a solve of %d took %.0f ms, deadline %.0f ms", step.samples,
                  configured, current, solve_ms, deadline_ms);
    step.note = buf;
  }
  return step;
}

}  // namespace glue
}  // namespace hdif
