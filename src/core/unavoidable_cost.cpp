#include "hdif/unavoidable_cost.hpp"

#include <algorithm>
#include <cmath>
#include <limits>

#include "hdif/mppi.hpp"

namespace hdif {

namespace {

// Sampling step along and across the strips: the map's cell, but no finer than 0.25 m. A way
// narrower than that is narrower than any vehicle, and the bound is taken every solve.
constexpr double kMinStep = 0.25;
// The shortest progress the bound is taken over: one strip just ahead says little about the way.
constexpr double kMinProgress = 1.0;

// The cheapest per-metre map cost of the point `p` (local to `frame`) over the speeds the vehicle
// may cross it at: the cost volume's knots below `top`, and `top` itself (above 0: standing still
// covers no ground); +inf on a lethal cell. A step covers v dt metres and costs map_weight x c(v)
// (per step), or map_weight x c(v) x v / v_ref (per distance: `reference` > 0). Allocates nothing:
// it runs for every sampled point of every solve.
double cheapestPerMetre(const CostVolume& volume, const CostVolume::Frame& frame, const Eigen::Vector2d& p, double top,
                        double reference, double map_weight, double dt) {
  double cheapest = std::numeric_limits<double>::infinity();
  const auto at = [&](double v) {
    bool lethal = false;
    const float c =
        volume.lookup(frame, static_cast<float>(p.x()), static_cast<float>(p.y()), static_cast<float>(v), lethal);
    if (lethal) return false;  // the same cell at every speed
    const double factor = map_weight / ((reference > 0.0 ? reference : v) * dt);
    cheapest = std::min(cheapest, std::max(0.0, static_cast<double>(c)) * factor);
    return true;
  };
  for (double v : volume.speeds())
    if (v > 0.0 && v < top && !at(static_cast<float>(v))) return cheapest;
  at(static_cast<float>(top));
  return cheapest;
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
  const double fastest = per_distance ? top : fullThrottleMeanSpeed(config);
  const double reference = per_distance ? config.map_cost_reference_speed : 0.0;

  const double h = std::max(volume.geometry().resolution, kMinStep);
  const int strips = std::max(1, static_cast<int>(std::ceil(distance / h)));
  const double ds = distance / strips;
  const int first = std::min(strips, std::max(1, static_cast<int>(std::ceil(kMinProgress / ds))));
  double sum = 0.0, worst = 0.0;
  for (int i = 0; i < strips; ++i) {
    const double s = (i + 0.5) * ds;
    const int half = static_cast<int>(std::sqrt(std::max(0.0, reach * reach - s * s)) / h);
    double cheapest = std::numeric_limits<double>::infinity();
    for (int j = -half; j <= half; ++j)
      cheapest = std::min(cheapest, cheapestPerMetre(volume, frame, s * along + (j * h) * across, fastest, reference,
                                                     config.map_weight, config.dt));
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
