#include <algorithm>
#include <cmath>
#include <hdif/ros/mppi_params.hpp>
#include <sstream>
#include <stdexcept>

namespace hdif {
namespace glue {

namespace {

// `value` when `ok`, else the default and a line saying so (numbers as a stream prints them).
template <typename T>
void keepOrDefault(T& value, bool ok, T fallback, const std::string& rule, std::vector<std::string>* problems) {
  if (ok) return;
  std::ostringstream s;
  s << "~" << rule << ", got " << value << "; using " << fallback;
  problems->push_back(s.str());
  value = fallback;
}

}  // namespace

std::vector<std::string> checkStartup(StartupParams& p) {
  std::vector<std::string> problems;
  keepOrDefault(p.control_rate, p.control_rate > 0.0 && std::isfinite(p.control_rate), 20.0, "control_rate must be > 0",
                &problems);
  p.threads = std::max(1, p.threads);
  p.seed = std::max(0, p.seed);
  p.lockstep_odom_wait = std::max(0.0, p.lockstep_odom_wait);
  p.rollouts_shown = std::max(0, p.rollouts_shown);
  p.base_frame = normalizeFrameId(p.base_frame);
  keepOrDefault(p.solve_deadline, p.solve_deadline >= 0.0 && std::isfinite(p.solve_deadline), 1.0,
                "solve_deadline must be >= 0", &problems);
  try {
    p.lethal_source = parseLethalSource(p.lethal_source_name);
  } catch (const std::invalid_argument& e) {
    problems.push_back(std::string(e.what()) + "; using auto");
    p.lethal_source = LethalSource::kAuto;
  }
  keepOrDefault(p.action_stuck_timeout, p.action_stuck_timeout >= 0.0 && std::isfinite(p.action_stuck_timeout), 3.0,
                "action_stuck_timeout must be >= 0", &problems);
  return problems;
}

MppiConfig solverConfig(const hdif::MppiControllerConfig& p, const SolverContext& context) {
  MppiConfig c;
  const int cap = context.samples_cap;
  c.samples = cap > 0 ? std::min(p.samples, cap) : p.samples;
  c.horizon = p.horizon;
  c.dt = p.dt;
  c.temperature = p.temperature;
  c.control_cost_weight = p.control_cost_weight;
  c.sigma_v = p.sigma_v;
  c.sigma_delta = p.sigma_delta;
  c.noise_correlation = p.noise_correlation;
  c.map_weight = p.map_weight;
  c.goal_weight = p.goal_weight;
  c.unavoidable_cost_margin = p.unavoidable_cost_margin;
  c.goal_weight_max_factor = p.goal_weight_max_factor;
  c.threads = context.threads;
  c.seed = context.seed;
  c.smoothing_half_window = p.smoothing_half_window;
  c.smoothing_order = p.smoothing_order;
  c.waypoint_radius = p.waypoint_radius;
  c.footprint_front = p.footprint_front;
  c.vehicle = context.vehicle;
  c.vehicle.v_des_max = std::min(std::max(p.target_speed, 0.0), context.vehicle.v_max);
  c.map_cost = parseMapCost(p.map_cost);  // a bad name throws: reported like any bad parameter
  // 0 = the speed the vehicle is asked to drive at, so the weights keep their meaning there.
  c.map_cost_reference_speed = p.map_cost_reference_speed > 0.0 ? p.map_cost_reference_speed : c.vehicle.v_des_max;
  return c;
}

CostmapPipelineConfig pipelineConfig(const hdif::MppiControllerConfig& p, LethalSource lethal_source,
                                     const SolverContext& context) {
  CostmapPipelineConfig c;
  c.fusion.use_learned = p.use_learned_cost;
  c.fusion.use_speed_layers = p.speed_aware;
  c.fusion.learned_weight = p.learned_weight;
  c.fusion.unknown_cost = p.unknown_cost;
  c.fusion.scale_unknown = p.scale_unknown;
  c.fusion.hold_map_edge = p.hold_map_edge;
  c.fusion.unknown_model = parseUnknownModel(p.unknown_model);  // throws for a bad name: costmap rejected
  c.fusion.unknown_radius = p.unknown_radius;
  c.fusion.unknown_margin = p.unknown_margin;
  c.fusion.learned_floor = parseLearnedFloor(p.learned_floor);  // throws for a bad name: costmap rejected
  c.fusion.learned_floor_quantile = p.learned_floor_quantile;
  c.min_confidence = p.min_confidence;
  c.fusion.uncertainty_unknown_above = p.uncertainty_unknown_above;
  // The bound is a fraction of what the solver's goal term pays per metre, so it follows the solver's
  // settings: a goal_weight or target_speed change re-bounds the next costmap. Throws for a bound the
  // objective cannot give (goal_weight 0, ...): the costmap is rejected, a reconfigure refused.
  c.fusion.passable_cost_cap =
      p.passable_cost_ratio > 0.0 ? passableCostCap(solverConfig(p, context), p.passable_cost_ratio) : 0.0;
  c.fusion.external_weight = p.external_weight;
  c.fusion.external_lethal_threshold = p.external_lethal_threshold;
  c.lethal.height_threshold = p.lethal_height;
  c.lethal.inflation_radius = p.lethal_inflation_radius;
  c.lethal.ground_window = p.ground_window;
  c.lethal_source = lethal_source;
  return c;
}

std::string reconfigureProblem(const hdif::MppiControllerConfig& p, const SolverContext& context,
                               LethalSource lethal_source) {
  try {
    MppiConfig c = solverConfig(p, context);
    c.samples = p.samples;
    c.validate();
    pipelineConfig(p, lethal_source, context).validate();
  } catch (const std::invalid_argument& e) {
    return e.what();
  }
  return "";
}

}  // namespace glue
}  // namespace hdif
