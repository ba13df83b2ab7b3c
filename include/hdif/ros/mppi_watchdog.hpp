// The MPPI nodelet's reasons to stop, without ROS: the input checks in front of every control
// step, the watchdog thread's stale-input stop, the verdict of a finished solve and the solve
// deadline's sample count. The nodelet keeps the threads, locks and publishers; the rules live here
// so gtests pin each of them.
#pragma once

#include <diagnostic_msgs/DiagnosticStatus.h>

#include <cstdint>
#include <hdif/mppi.hpp>
#include <hdif/ros/goal_action.hpp>
#include <optional>
#include <string>

namespace hdif {
namespace glue {

// Why the controller is doing what it does; `key` (no numbers in it) decides when a change is
// worth an immediate /diagnostics message.
struct Verdict {
  int8_t level = diagnostic_msgs::DiagnosticStatus::OK;
  std::string key;
  std::string message;
};

// Why the inputs are too old to drive on now ("" when they are fresh): the costmap first, then the
// odometry (only when one is held: `have_odom`). Same staleReason rule as the step's own checks.
std::string staleInputs(bool costmap_received, double costmap_stamp, bool have_odom, double odom_stamp, double now,
                        double costmap_timeout, double odom_timeout);

// What a control step knows before it plans, copied out of the nodelet's locks.
struct StepInputs {
  bool have_solver = false;
  std::string solver_problem;
  std::string costmap_problem;  // the last costmap's rejection ("" when it was used)
  bool costmap_received = false;
  double costmap_stamp = 0.0;
  std::string odom_problem;  // the last odometry message's rejection
  bool odom_received = false;
  bool have_odom = false;  // a valid odometry message is held
  double odom_stamp = 0.0;
  std::string goal_problem;
  bool goal_reached = false;
  bool have_goal = false;  // waypoints remain to be driven to
};

// Every reason not to plan this step, most fundamental first: no solver, a rejected or stale
// costmap, invalid or stale odometry, a refused goal, the goal reached, no goal. nullopt: plan.
std::optional<Verdict> stepVerdict(const StepInputs& in, double now, double costmap_timeout, double odom_timeout);

// The verdict of a solve that asks to stop (MppiResult::stop): goal reached (OK), every rollout
// blocked (WARN), anything else (ERROR).
Verdict solveStopVerdict(MppiStatus status);
// The verdict of a step that sent a command: "driving", WARN when no lethal-height layer was made.
Verdict drivingVerdict(bool have_lethal_layer);

// The action's reading of a step's verdict key.
StepOutcome stepOutcome(const std::string& verdict_key);

// One tick of the watchdog thread. `stale`: staleInputs ("" when fresh); `inputs_seen`: a costmap
// and an odometry message have both been received (before that the control thread idles and the
// watchdog has nothing to stop); `moving`: the last command's speed is not 0; `solving`: the
// control thread is inside a solve (and so sends nothing); `stopping`: this stale episode has
// been announced already.
struct WatchdogTick {
  bool publish_stop = false;  // publish the zero-speed command now
  bool count_stop = false;    // a moving vehicle was stopped: count it and warn
  bool announce = false;      // publish the ERROR diagnostic (first tick of a stale episode)
  bool stopping = false;      // the episode state for the next tick
};
WatchdogTick watchdogTick(bool inputs_seen, const std::string& stale, bool moving, bool solving, bool stopping);

// The solve deadline: a solve longer than `deadline_ms` shrinks K to fit 80 % of it (at least
// kMinSamples); once solves take under half of it, K grows back toward `configured` (to fit 80 %,
// at most 2x per step, so it settles instead of oscillating).
constexpr int kMinSamples = 16;
struct SamplesStep {
  int samples = 0;   // K for the next solves (== the current K: no change)
  int cap = 0;       // the cap solverConfig applies (0: none, K back at `configured`)
  std::string note;  // the diagnostic while capped ("" when not)
};
SamplesStep adaptSamples(int current, int configured, double solve_ms, double deadline_ms);

}  // namespace glue
}  // namespace hdif
