// The MPPI nodelet's settings: the parameters read once at start (checked, with the fallback a
// bad value gets) and the solver and costmap-pipeline configs built from the dynamic_reconfigure
// set (cfg/MppiController.cfg). ROS-free apart from the generated config struct, so gtests pin the
// mapping from every parameter to the core's configs without a ROS master.
#pragma once

#include <hdif/MppiControllerConfig.h>

#include <cstdint>
#include <hdif/bicycle.hpp>
#include <hdif/mppi.hpp>
#include <hdif/ros/mppi_glue.hpp>
#include <string>
#include <vector>

namespace hdif {
namespace glue {

// Parameters read once in onInit (docs/nodelet.md); the values here are their defaults.
struct StartupParams {
  double control_rate = 20.0;       // Hz, > 0
  int threads = 1;                  // >= 1
  int seed = 1;                     // >= 0
  double lockstep_odom_wait = 0.0;  // wall s a tick waits for odometry stamped at it; 0 = off
  double rollouts_rate = 2.0;
  int rollouts_shown = 16;  // >= 0
  double steering_min_speed = 0.5;
  std::string base_frame = "base_link";
  bool publish_speed_layers = false;
  double solve_deadline = 1.0;  // control periods a solve may take before K shrinks; 0 = never
  std::string lethal_source_name = "auto";
  LethalSource lethal_source = LethalSource::kAuto;          // parsed from lethal_source_name by checkStartup
  std::string simple_goal_topic = "/move_base_simple/goal";  // "" = not subscribed
  double action_stuck_timeout = 3.0;                         // s, >= 0
};

// Brings every value into its range the way the nodelet always has: a clamp where a clamp is the
// obvious meaning (threads, seed, rollouts_shown, lockstep_odom_wait), the default with an error
// otherwise. Parses the lethal source and strips leading slashes from base_frame. Returns one line
// per refused value ("~control_rate must be > 0, got 0; using 20").
std::vector<std::string> checkStartup(StartupParams& params);

// What the solver config takes besides the reconfigurable parameters.
struct SolverContext {
  int threads = 1;
  uint64_t seed = 1;
  BicycleParams vehicle;  // from the robot profile
  int samples_cap = 0;    // > 0: the solve deadline's limit on K (adaptSamples); 0 = none
};

// The solver's config from the reconfigurable parameters: the target speed bounds the commanded
// speed (within the vehicle's limit), map_cost_reference_speed 0 means that target speed, K is
// capped by the solve deadline. Throws std::invalid_argument for a bad map_cost name.
MppiConfig solverConfig(const hdif::MppiControllerConfig& p, const SolverContext& context);
// The costmap pipeline's config; passable_cost_ratio > 0 becomes the fusion's passable_cost_cap from
// the solver config `context` gives (passableCostCap). Throws std::invalid_argument for a bad
// unknown_model or learned_floor name, and for a ratio the solver's objective cannot bound by.
CostmapPipelineConfig pipelineConfig(const hdif::MppiControllerConfig& p, LethalSource lethal_source,
                                     const SolverContext& context);
// Why a dynamic_reconfigure change cannot be taken ("" when it can): every value both configs
// check, at the configured K (the deadline's cap does not make a bad K acceptable).
std::string reconfigureProblem(const hdif::MppiControllerConfig& p, const SolverContext& context,
                               LethalSource lethal_source);

}  // namespace glue
}  // namespace hdif
