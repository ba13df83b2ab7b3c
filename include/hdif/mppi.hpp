// MPPI (model predictive path integral control) over the kinematic bicycle model with
// first-order actuator lag, on the fused, speed-aware costmap (docs/design.md, paper Eq. 2):
//
//   J(tau_k) = map_weight * sum_{t=1..T} w_t J_map(s_t, v_t) + K_g ||p(s_T) - g||   (see RolloutTerms)
//              + control_cost_weight * sum_t u_t^T Sigma^-1 eps_t  (+ blocked_cost if lethal)
// with w_t = 1 (the paper: cost per time step) or, with MapCost::kPerDistance, w_t = the arc the
// step covers over the arc a step at the reference speed covers (cost per metre, so crossing the
// same ground slower is not cheaper and standing still pays no map cost).
//
// Per solve:
//  1. warm start: the previous (smoothed) control sequence, shifted by the measured elapsed time
//     in steps (fractional: linear interpolation), the tail held at its last value. Its leading
//     part that is now in the past becomes the control history for the smoother;
//  2. K samples: sample 0 is the nominal sequence itself, the others add Gaussian noise on
//     (v_des, delta_des) (AR(1) in time, stationary std sigma), then clamp to the setpoint
//     limits. The clamped controls are what is rolled out, what the control cost sees and what
//     is averaged;
//  3. each rollout starts at the measured state and reads the cost at its own speed; entering a
//     lethal cell marks it blocked (cost += blocked_cost, the rollout stops there);
//  4. weights exp(-(J_k - J_min) / lambda) (min-cost baseline, so no overflow at any cost scale),
//     weighted average of the clamped samples -> new sequence;
//  5. Savitzky-Golay smoothing over [history, sequence], clamp, command = first control.
// If every rollout is blocked, the state is not finite, no goal/costmap is set or the last
// waypoint is reached, it returns a stop command (v_des = 0) with a status saying why and drops
// the warm start.
//
// Threads: rollouts are split over `threads` workers (persistent std::threads). Sample k's noise
// comes from its own RNG seeded by (seed, solve index, k), and every reduction runs in a fixed
// order, so results are bit-identical for any thread count. The solve path allocates nothing.
#pragma once

#include <Eigen/Core>
#include <condition_variable>
#include <cstdint>
#include <memory>
#include <mutex>
#include <string>
#include <thread>
#include <vector>

#include "hdif/bicycle.hpp"
#include "hdif/cost_volume.hpp"
#include "hdif/savitzky_golay.hpp"

namespace hdif {

// How the map cost of a rollout is summed.
enum class MapCost {
  kPerStep,      // the paper: sum_t J_map(s_t), one term per time step whatever ground it covers
  kPerDistance,  // sum_t J_map(s_t) * |v_bar_t| / reference_speed: cost per metre travelled
};
const char* toString(MapCost mode);
// "per_step" | "per_distance"; throws std::invalid_argument otherwise.
MapCost parseMapCost(const std::string& name);

struct MppiConfig {
  int samples = 2048;                  // K
  int horizon = 50;                    // T steps
  double dt = 0.1;                     // [s] model step
  double temperature = 0.3;            // lambda (nav2's default; costs are O(1) per step)
  double control_cost_weight = 0.015;  // gamma, separate from lambda (nav2's default gamma)
  double sigma_v = 0.5;                // [m/s] noise std on v_des
  double sigma_delta = 0.3;            // [rad] noise std on delta_des
  double noise_correlation = 0.8;      // AR(1) coefficient of the noise between steps (0 = white)
  double map_weight = 1.0;             // weight of sum_t J_map
  MapCost map_cost = MapCost::kPerStep;
  // [m/s] kPerDistance: the speed at which a step's map cost equals the per-step cost, so the
  // weights keep their meaning at that speed (the nodelet uses its target speed).
  double map_cost_reference_speed = 3.5;
  double goal_weight = 5.0;  // K_g [cost per metre to go]
  // > 0: each solve raises K_g to (1 + this) x the map cost per metre of progress that no path within
  // the horizon's reach can avoid, where that is larger (hdif/unavoidable_cost.hpp); 0 = off, the paper.
  double unavoidable_cost_margin = 0.0;
  double goal_weight_max_factor = 4.0;  // the raised K_g is at most this x goal_weight (>= 1)
  double blocked_cost = 1e6;            // added to a rollout that enters a lethal cell
  int threads = 1;
  uint64_t seed = 1;
  int smoothing_half_window = 4;  // Savitzky–Golay window = 2*half+1 (0 disables)
  int smoothing_order = 3;
  double waypoint_radius = 2.0;  // [m] advance to the next waypoint within this distance
  // [m] from the reference point (rear axle) to the vehicle's front. 0: lethal cells are checked at
  // the reference point only (the inflation radius then has to cover the vehicle). > 0: also at
  // ceil(front / 1.25 m) points spaced evenly up to the front (at most 3), so a vehicle whose
  // front reaches past the inflation circle does not plan its bumper into a tree.
  double footprint_front = 0.0;
  BicycleParams vehicle;

  // Throws std::invalid_argument naming the first bad parameter.
  void validate() const;
};

// The mean speed over the horizon of a straight rollout from standstill whose speed setpoint is held
// at the top (min(v_des_max, v_max)) through the velocity lag: v_top (1 - (1 - e^-x) / x), x = K_v T dt
// (0.8 v_top at the defaults' K_v = 1 /s and 5 s).
double fullThrottleMeanSpeed(const MppiConfig& config);

// The passable-cost bound (FusionConfig::passable_cost_cap, a cost per step) that keeps every
// non-lethal cell below what the goal term pays for the ground a rollout covers, by the factor
// `ratio`:  ratio x goal_weight x v x dt / map_weight, with v =
//   per distance: map_cost_reference_speed. A step covering ds metres costs at most
//     ratio x goal_weight x ds, standing still nothing: every rollout whose progress towards the goal
//     exceeds ratio x the distance it covers (a straight one towards it: any) is cheaper than
//     standing still, at any speed, from any state;
//   per step: fullThrottleMeanSpeed. A step costs at most the cap whatever it covers, and standing
//     still pays at least 0 per step: from standstill the full-throttle rollout towards the goal
//     covers v x horizon x dt and pays at most ratio x goal_weight x that, so it is cheaper than
//     standing still (docs/control.md).
// Throws std::invalid_argument unless 0 < ratio < 1 and goal_weight, map_weight, dt and that speed
// are finite and > 0.
double passableCostCap(const MppiConfig& config, double ratio);

enum class MppiStatus {
  kOk,
  kAllBlocked,    // every rollout entered a lethal cell: stop
  kInvalidState,  // non-finite state (e.g. NaN odometry): stop
  kNoGoal,        // no goal or waypoints set: stop
  kNoCostmap,     // no cost volume set: stop
  kGoalReached,   // within waypoint_radius of the last waypoint: stop
};

const char* toString(MppiStatus status);

struct MppiResult {
  Control command;  // v_des, delta_des to send now
  MppiStatus status = MppiStatus::kOk;
  bool stop = false;               // true for every status but kOk
  double min_cost = 0.0;           // best rollout cost
  int blocked_samples = 0;         // rollouts that entered a lethal cell
  double effective_samples = 0.0;  // 1 / sum w^2: how many rollouts the average really used
  int waypoint_index = 0;          // current goal within the waypoint list
  // The goal weight this solve used (goal_weight unless unavoidable_cost_margin raised it) and the
  // unavoidable map cost per metre it was raised from (0 when the option is off).
  double goal_weight = 0.0;
  double unavoidable_cost_per_m = 0.0;
};

// What a rollout's cost is made of, in the local frame of the rollout (origin at the start).
// Goal term with waypoint switching inside the rollout: a rollout that comes within
// switch_radius of the current waypoint g is thereafter scored against the next one n, so the
// vehicle does not slow down for an intermediate waypoint:
//   reached g:  goal_weight * ||p(s_T) - n||
//   otherwise:  goal_weight * (||p(s_T) - g|| + ||g - n||)
// With no next waypoint (or a single goal) this is the paper's K_g ||p(s_T) - g||.
struct RolloutTerms {
  float goal_x = 0.f, goal_y = 0.f;
  bool has_next = false;
  float next_x = 0.f, next_y = 0.f;
  float switch_radius = 1.f;
  float map_weight = 1.f, goal_weight = 1.f, blocked_cost = 1e6f;
  // Map cost per step times |mean speed of the step| * distance_scale (1 / reference speed) when
  // per_distance; per_step leaves the step's cost as it is.
  bool per_distance = false;
  float distance_scale = 1.f;
  // Extra lethal checks at these distances ahead of the reference point along the heading.
  static constexpr int kMaxChecks = 3;
  int checks = 0;
  float check_offset[kMaxChecks] = {0.f, 0.f, 0.f};
};

// The extra lethal-check offsets for a vehicle front `front` metres ahead of the reference point
// (MppiConfig::footprint_front): none for 0.
void footprintChecks(double front, RolloutTerms* terms);

struct RolloutResult {
  double cost = 0.0;
  bool blocked = false;
};

// Costs of `count` rollouts from `s0` whose clamped controls follow one another (count x T pairs
// of v_des, delta_des). The MPPI hot loop; exposed for the benchmark and tests. A rollout's
// result does not depend on `count`, on its position in the batch, or on the lane count.
void rolloutCosts(const CostVolume& volume, const CostVolume::Frame& frame, const BicycleStepper<float>& stepper,
                  const VehicleState& s0, const float* controls, int count, int horizon, const RolloutTerms& terms,
                  RolloutResult* out);
// How many rollouts rolloutCosts advances at once on this CPU: 8 where it has AVX2 (x86-64 with
// GCC, detected at run time), else 4 (SSE2, NEON or plain vector code).
int rolloutLanes();
// rolloutCosts at `lanes` rollouts at once: 4, or 8 where rolloutLanes() is 8 (else throws
// std::invalid_argument). For the tests and the benchmark that compare the widths.
void rolloutCostsWithLanes(int lanes, const CostVolume& volume, const CostVolume::Frame& frame,
                           const BicycleStepper<float>& stepper, const VehicleState& s0, const float* controls,
                           int count, int horizon, const RolloutTerms& terms, RolloutResult* out);
// The kernel rolloutCosts replaced (each step's lookups read right after the step, gathers lane by
// lane), kept as the reference it is tested and benchmarked against: same arguments, same results.
void rolloutCostsReference(const CostVolume& volume, const CostVolume::Frame& frame,
                           const BicycleStepper<float>& stepper, const VehicleState& s0, const float* controls,
                           int count, int horizon, const RolloutTerms& terms, RolloutResult* out);

// Warm-start shift of n (v_des, delta_des) pairs at dt spacing by `shift` steps (fractional:
// linear interpolation): out[j] = in(j + shift), held at the first / last pair beyond the ends.
void shiftSequence(const float* in, float* out, int n, double shift);

class Mppi {
 public:
  explicit Mppi(const MppiConfig& config);  // validates; starts threads - 1 workers
  ~Mppi();
  Mppi(const Mppi&) = delete;
  Mppi& operator=(const Mppi&) = delete;

  const MppiConfig& config() const { return config_; }

  // Live tuning without losing the warm start: takes `config`'s weights, temperature, noise,
  // waypoint radius and footprint (validated first; throws std::invalid_argument) and returns true,
  // or changes nothing and returns false when a setting the solver is built around differs
  // (samples, horizon, dt, threads, seed, smoothing, vehicle): build a new Mppi for those.
  // Not concurrent with solve().
  bool retune(const MppiConfig& config);

  // Thread-safe with respect to solve(): the solve in progress keeps the volume it started with.
  void setCostVolume(std::shared_ptr<const CostVolume> volume);
  // Throws std::invalid_argument for a non-finite goal or waypoint, or an empty list.
  void setGoal(const Eigen::Vector2d& goal);
  void setWaypoints(const std::vector<Eigen::Vector2d>& waypoints);
  void clearGoal();

  // One MPPI iteration at time `stamp` [s] (any monotonic clock; the warm start is shifted by the
  // difference to the previous call's stamp). A non-finite stamp or a gap of more than the
  // horizon drops the warm start.
  MppiResult solve(const VehicleState& state, double stamp);

  // Drops the warm start (the next solve starts from the measured v and delta).
  void reset();

  // The current control sequence (T controls) and its rollout from `state` (T + 1 states).
  std::vector<Control> controls() const;
  std::vector<VehicleState> plan(const VehicleState& state) const;
  // Rollout of sample k of the last solve (T + 1 states), for visualisation.
  std::vector<VehicleState> sampleRollout(int k, const VehicleState& state) const;

 private:
  void warmStart(const VehicleState& state, double stamp);
  void setRolloutTerms(const VehicleState& state);  // the goal and weights the rollouts read, from `state`
  void sampleAndRollout(int worker);                // one worker's share of the samples
  void average(int worker);                         // one worker's share of the time steps
  void runParallel(void (Mppi::*job)(int));
  void workerLoop(int worker);
  MppiResult stopResult(MppiStatus status, double delta);

  MppiConfig config_;
  BicycleStepper<float> stepper_;
  BicycleModel model_;
  SavitzkyGolay smoother_;
  int history_ = 0;  // smoothing_half_window

  // [history | sequence] at dt spacing, (history_ + T) x 2 floats; sequence starts at history_.
  std::vector<float> sequence_, scratch_;
  std::vector<float> samples_;  // K x T x 2, clamped
  std::vector<double> costs_, weights_;
  std::vector<uint8_t> blocked_;
  std::vector<float> control_costs_;
  std::vector<RolloutResult> rollouts_;
  bool warm_ = false;
  double last_stamp_ = 0.0;
  uint64_t solve_index_ = 0;

  std::vector<Eigen::Vector2d> waypoints_;
  size_t waypoint_ = 0;

  mutable std::mutex volume_mutex_;
  std::shared_ptr<const CostVolume> volume_;

  // Per-solve inputs read by the workers.
  const CostVolume* active_volume_ = nullptr;
  CostVolume::Frame frame_;
  VehicleState start_;
  double goal_weight_ = 0.0, unavoidable_per_m_ = 0.0;  // this solve's (setRolloutTerms)
  RolloutTerms terms_;

  // Worker pool.
  std::vector<std::thread> workers_;
  std::mutex pool_mutex_;
  std::condition_variable pool_start_, pool_done_;
  void (Mppi::*job_)(int) = nullptr;
  uint64_t generation_ = 0;
  int pending_ = 0;
  bool quit_ = false;
};

}  // namespace hdif
