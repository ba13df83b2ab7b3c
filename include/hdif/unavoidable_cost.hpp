// The map cost no way forward can avoid, and the goal weight raised to it (MppiConfig's
// unavoidable_cost_margin; 0 = off, the paper's fixed K_g).
//
// Why: MPPI's goal term is a terminal cost, K_g per metre still to go, and it is all the planner
// knows of the ground beyond its horizon. Where the ground ahead costs more per metre than K_g
// (Blue's cobbles at learned_weight 10: ~8.6 per metre against K_g = 5) every rollout that goes on
// is dearer than one that waits, although waiting avoids nothing: the ground has to be crossed
// later all the same. What can be avoided, and what the map costs are there to choose, is ground
// *dearer than it has to be*. So the terminal cost should value a metre of progress at least at
// what a metre of progress unavoidably costs: a lower bound of the cost-to-go.
//
// The bound: a path that makes progress P towards the goal crosses every line perpendicular to the
// goal direction at distances s in (0, P), so between s and s + ds it pays at least the cheapest
// per-metre map cost on that line, wherever it crosses it: m(s). So going on by P costs at least
// the integral of m over (0, P), and waiting in front of it pays off exactly when that is more than
// K_g P. The bound taken is the largest mean of m over (0, P), for P from 1 m to the horizon's reach
// (top speed x horizon x dt) or the goal: the dearest stretch ahead, per metre, that every way
// forward has to pay. Lines are sampled inside the reach disk (lateral offset up to
// sqrt(R^2 - s^2)); lethal points are skipped (a line of only lethal points: no way forward, the
// bound is then 0, nothing is raised, and the lethal layer decides). The per-metre cost of a point
// is the cheapest over the speeds the vehicle may cross it at (map_weight x cost over the distance
// a step covers: per step c(v) / (v dt) for v up to full throttle's mean speed from standstill,
// per distance c(v) / (v_ref dt) for v up to the top speed).
//
// Map costs are unchanged, so every contrast the model draws (a stone against the dirt beside it,
// a gap through a band) is priced as before; only when the whole width ahead is costly does the
// goal term grow, to (1 + margin) x the bound, at most goal_weight_max_factor x K_g.
#pragma once

#include <Eigen/Core>

#include "hdif/bicycle.hpp"
#include "hdif/cost_volume.hpp"

namespace hdif {

struct MppiConfig;

// The map cost per metre of progress towards `goal` that no path from `state` within the
// horizon's reach (top speed x horizon x dt) can go below over the dearest stretch ahead, as above; `frame` is
// `volume`'s frame at the state's position. 0 when the goal is reached, the reach is 0, or a strip is lethal across.
double unavoidableCostPerMetre(const CostVolume& volume, const CostVolume::Frame& frame, const MppiConfig& config,
                               const VehicleState& state, const Eigen::Vector2d& goal);

// goal_weight, or (1 + unavoidable_cost_margin) x `per_metre` where that is larger, capped at
// goal_weight_max_factor x goal_weight. goal_weight itself when the margin is 0 (off).
double raisedGoalWeight(const MppiConfig& config, double per_metre);

}  // namespace hdif
