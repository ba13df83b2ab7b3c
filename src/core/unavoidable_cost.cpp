#include "hdif/unavoidable_cost.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <vector>

#include "hdif/mppi.hpp"

namespace hdif {

namespace {

// Sampling step along and across the strips: the map's cell, but no finer than 0.25 m. A way
// narrower than that is narrower than any vehicle, and the bound is taken every solve.
constexpr double kMinStep = 0.25;
// The shortest progress the bound is taken over: one strip just ahead says little about the way.
constexpr double kMinProgress = 1.0;

// The speeds a point's per-metre cost is taken at: the cost volume's knots up to `top`, and `top`
// itself (above 0: standing still covers no ground).
std::vector<float> candidateSpeeds(const CostVolume& volume, double top) {
  std::vector<float> v;
  for (double s : volume.speeds())
    if (s > 0.0 && s < top) v.push_back(static_cast<float>(s));
  v.push_back(static_cast<float>(top));
  return v;
}

}  // namespace

double unavoidableCostPerMetre(const CostVolume& volume, const CostVolume::Frame& frame, const MppiConfig& config,
                               const VehicleState& state, const Eigen::Vector2d& goal) {
  const double top = std::min(config.vehicle.v_des_max, config.vehicle.v_max);
  const double reach = top * config.horizon * config.dt;
  const Eigen::Vector2d to_goal(goal.x() - state.x, goal.y() - state.y);
  const double distance = std::min(reach, to_goal.norm());
  if (!(top > 0.0) || !(distance > 0.0) || !std::isfinite(distance) || !(config.map_weight > 0.0)) return 0.0;
  const Eigen::Vector2d along = to_goal.normalized(), across(-along.y(), along.x());
  const bool per_distance = config.map_cost == MapCost::kPerDistance;
  // Per step a metre costs less the faster it is crossed; the fastest a rollout from standstill
  // crosses ground on average is full throttle's mean speed (the passable-cost bound's speed too).
  const std::vector<float> speeds = candidateSpeeds(volume, per_distance ? top : fullThrottleMeanSpeed(config));
  std::vector<double> per_metre_factor;  // map_weight / (the metres a step covers at that speed)
  for (float v : speeds)
    per_metre_factor.push_back(config.map_weight / ((per_distance ? config.map_cost_reference_speed : v) * config.dt));

  const double h = std::max(volume.geometry().resolution, kMinStep);
  const int strips = std::max(1, static_cast<int>(std::ceil(distance / h)));
  const double ds = distance / strips;
  const int first = std::min(strips, std::max(1, static_cast<int>(std::ceil(kMinProgress / ds))));
  double sum = 0.0, worst = 0.0;
  for (int i = 0; i < strips; ++i) {
    const double s = (i + 0.5) * ds;
    const int half = static_cast<int>(std::sqrt(std::max(0.0, reach * reach - s * s)) / h);
    double cheapest = std::numeric_limits<double>::infinity();
    for (int j = -half; j <= half; ++j) {
      const Eigen::Vector2d p = s * along + (j * h) * across;
      for (size_t k = 0; k < speeds.size(); ++k) {
        bool lethal = false;
        const float c = volume.lookup(frame, static_cast<float>(p.x()), static_cast<float>(p.y()), speeds[k], lethal);
        if (lethal) break;  // the same cell at every speed
        cheapest = std::min(cheapest, std::max(0.0, static_cast<double>(c)) * per_metre_factor[k]);
      }
    }
    if (!std::isfinite(cheapest)) return 0.0;  // lethal across: no way forward to price
    sum += cheapest;
    if (i + 1 >= first) worst = std::max(worst, sum / (i + 1));
  }
  return worst;
}

double raisedGoalWeight(const MppiConfig& config, double per_metre) {
  if (!(config.unavoidable_cost_margin > 0.0) || !std::isfinite(per_metre)) return config.goal_weight;
  const double raised = (1.0 + config.unavoidable_cost_margin) * per_metre;
  return std::min(std::max(config.goal_weight, raised), config.goal_weight_max_factor * config.goal_weight);
}

}  // namespace hdif
