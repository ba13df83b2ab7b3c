#include "hdif/mppi.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "hdif/gaussian.hpp"
#include "hdif/unavoidable_cost.hpp"
#include "rollout_kernel.hpp"

namespace hdif {

namespace {

void require(bool ok, const char* message) {
  if (!ok) throw std::invalid_argument(std::string("MppiConfig: ") + message);
}

}  // namespace

void MppiConfig::validate() const {
  require(samples >= 1 && samples <= (1 << 20), "samples must be in [1, 1048576]");
  require(horizon >= 1 && horizon <= 10000, "horizon must be in [1, 10000]");
  require(std::isfinite(dt) && dt > 0.0, "dt must be finite and > 0");
  require(std::isfinite(temperature) && temperature > 0.0, "temperature must be finite and > 0");
  require(std::isfinite(control_cost_weight) && control_cost_weight >= 0.0,
          "control_cost_weight must be finite and >= 0");
  require(std::isfinite(sigma_v) && sigma_v > 0.0, "sigma_v must be finite and > 0");
  require(std::isfinite(sigma_delta) && sigma_delta > 0.0, "sigma_delta must be finite and > 0");
  require(noise_correlation >= 0.0 && noise_correlation < 1.0, "noise_correlation must be in [0, 1)");
  require(std::isfinite(map_weight) && map_weight >= 0.0, "map_weight must be finite and >= 0");
  require(std::isfinite(goal_weight) && goal_weight >= 0.0, "goal_weight must be finite and >= 0");
  require(std::isfinite(unavoidable_cost_margin) && unavoidable_cost_margin >= 0.0,
          "unavoidable_cost_margin must be finite and >= 0");
  require(std::isfinite(goal_weight_max_factor) && goal_weight_max_factor >= 1.0,
          "goal_weight_max_factor must be finite and >= 1");
  require(map_cost == MapCost::kPerStep || map_cost == MapCost::kPerDistance, "map_cost is not a MapCost");
  require(
      map_cost != MapCost::kPerDistance || (std::isfinite(map_cost_reference_speed) && map_cost_reference_speed > 0.0),
      "map_cost_reference_speed must be finite and > 0 for map_cost per_distance");
  require(std::isfinite(blocked_cost) && blocked_cost > 0.0, "blocked_cost must be finite and > 0");
  require(threads >= 1 && threads <= 256, "threads must be in [1, 256]");
  require(smoothing_half_window >= 0, "smoothing_half_window must be >= 0");
  require(smoothing_half_window < horizon, "smoothing_half_window must be < horizon");
  require(smoothing_half_window == 0 || (smoothing_order >= 0 && smoothing_order < 2 * smoothing_half_window + 1),
          "smoothing_order must be in [0, 2 * smoothing_half_window]");
  require(std::isfinite(waypoint_radius) && waypoint_radius > 0.0, "waypoint_radius must be finite and > 0");
  require(std::isfinite(footprint_front) && footprint_front >= 0.0 && footprint_front <= 20.0,
          "footprint_front must be in [0, 20] m");
  try {
    vehicle.validate();
  } catch (const std::invalid_argument& e) {
    throw std::invalid_argument(std::string("MppiConfig: vehicle: ") + e.what());
  }
}

double fullThrottleMeanSpeed(const MppiConfig& c) {
  const double top = std::min(c.vehicle.v_des_max, c.vehicle.v_max);
  const double x = c.vehicle.k_v * c.horizon * c.dt;
  // v(t) = top (1 - e^(-K_v t)) exactly (the integrator's lag is exact), integrated over T dt.
  return top * (1.0 - (1.0 - std::exp(-x)) / x);
}

double passableCostCap(const MppiConfig& c, double ratio) {
  if (!(ratio > 0.0 && ratio < 1.0)) throw std::invalid_argument("passableCostCap: ratio must be in (0, 1)");
  const double speed = c.map_cost == MapCost::kPerDistance ? c.map_cost_reference_speed : fullThrottleMeanSpeed(c);
  const auto positive = [](double v) { return std::isfinite(v) && v > 0.0; };
  if (!(positive(c.goal_weight) && positive(c.map_weight) && positive(c.dt) && positive(speed)))
    throw std::invalid_argument(
        std::string("passableCostCap: the bound needs goal_weight, map_weight, dt and ") +
        (c.map_cost == MapCost::kPerDistance ? "map_cost_reference_speed" : "the top speed setpoint") + " > 0");
  return ratio * c.goal_weight * speed * c.dt / c.map_weight;
}

const char* toString(MapCost mode) {
  switch (mode) {
    case MapCost::kPerStep:
      return "per_step";
    case MapCost::kPerDistance:
      return "per_distance";
  }
  return "unknown";
}

MapCost parseMapCost(const std::string& name) {
  if (name == "per_step") return MapCost::kPerStep;
  if (name == "per_distance") return MapCost::kPerDistance;
  throw std::invalid_argument("map_cost must be per_step or per_distance; got '" + name + "'");
}

const char* toString(MppiStatus status) {
  switch (status) {
    case MppiStatus::kOk:
      return "ok";
    case MppiStatus::kAllBlocked:
      return "every rollout is blocked by a lethal cell";
    case MppiStatus::kInvalidState:
      return "vehicle state is not finite";
    case MppiStatus::kNoGoal:
      return "no goal";
    case MppiStatus::kNoCostmap:
      return "no costmap";
    case MppiStatus::kGoalReached:
      return "goal reached";
  }
  return "unknown";
}

int rolloutLanes() {
#if HDIF_ROLLOUT_AVX2
  static const int lanes = __builtin_cpu_supports("avx2") ? 8 : 4;
  return lanes;
#else
  return 4;
#endif
}

void rolloutCostsWithLanes(int lanes, const CostVolume& volume, const CostVolume::Frame& frame,
                           const BicycleStepper<float>& stepper, const VehicleState& s0, const float* controls,
                           int count, int horizon, const RolloutTerms& terms, RolloutResult* out) {
  if (lanes == 4) return rolloutCostsLanes<4>(volume.raw(), frame, stepper, s0, controls, count, horizon, terms, out);
#if HDIF_ROLLOUT_AVX2
  if (lanes == 8 && rolloutLanes() == 8)
    return rolloutCostsAvx2(volume.raw(), frame, stepper, s0, controls, count, horizon, terms, out);
#endif
  throw std::invalid_argument("rolloutCostsWithLanes: " + std::to_string(lanes) + " lanes not available (this CPU: 4" +
                              (rolloutLanes() == 8 ? " or 8)" : ")"));
}

void rolloutCosts(const CostVolume& volume, const CostVolume::Frame& frame, const BicycleStepper<float>& stepper,
                  const VehicleState& s0, const float* controls, int count, int horizon, const RolloutTerms& terms,
                  RolloutResult* out) {
  rolloutCostsWithLanes(rolloutLanes(), volume, frame, stepper, s0, controls, count, horizon, terms, out);
}

void footprintChecks(double front, RolloutTerms* terms) {
  terms->checks = 0;
  if (!(front > 0.0)) return;
  const int max_checks = RolloutTerms::kMaxChecks;
  const int n = std::min(max_checks, static_cast<int>(std::ceil(front / 1.25)));
  for (int q = 0; q < n; ++q) terms->check_offset[q] = static_cast<float>(front * (q + 1) / n);
  terms->checks = n;
}

void shiftSequence(const float* in, float* out, int n, double shift) {
  for (int j = 0; j < n; ++j) {
    const double src = std::min(std::max(j + shift, 0.0), static_cast<double>(n - 1));
    const int i = static_cast<int>(src);
    const int i1 = std::min(i + 1, n - 1);
    const float f = static_cast<float>(src - i);
    for (int ch = 0; ch < 2; ++ch) out[2 * j + ch] = in[2 * i + ch] + f * (in[2 * i1 + ch] - in[2 * i + ch]);
  }
}

Mppi::Mppi(const MppiConfig& config)
    : config_((config.validate(), config)),
      stepper_(config.vehicle, config.dt),
      model_(config.vehicle),
      smoother_(config.smoothing_half_window, config.smoothing_order),
      history_(config.smoothing_half_window) {
  const size_t K = config_.samples, T = config_.horizon;
  sequence_.assign((history_ + T) * 2, 0.f);
  scratch_.assign((history_ + T) * 2, 0.f);
  samples_.assign(K * T * 2, 0.f);
  costs_.assign(K, 0.0);
  weights_.assign(K, 0.0);
  blocked_.assign(K, 0);
  control_costs_.assign(K, 0.f);
  rollouts_.assign(K, RolloutResult());
  for (int w = 1; w < config_.threads; ++w) workers_.emplace_back(&Mppi::workerLoop, this, w);
}

bool Mppi::retune(const MppiConfig& c) {
  c.validate();
  const MppiConfig& o = config_;
  const BicycleParams &a = c.vehicle, &b = o.vehicle;
  const bool same_vehicle = a.wheelbase == b.wheelbase && a.k_v == b.k_v && a.k_delta == b.k_delta &&
                            a.v_min == b.v_min && a.v_max == b.v_max && a.delta_max == b.delta_max &&
                            a.v_des_min == b.v_des_min && a.v_des_max == b.v_des_max &&
                            a.delta_des_max == b.delta_des_max;
  if (!same_vehicle || c.samples != o.samples || c.horizon != o.horizon || c.dt != o.dt || c.threads != o.threads ||
      c.seed != o.seed || c.smoothing_half_window != o.smoothing_half_window || c.smoothing_order != o.smoothing_order)
    return false;
  config_ = c;  // everything else is read from config_ at each solve
  return true;
}

Mppi::~Mppi() {
  {
    std::lock_guard<std::mutex> lock(pool_mutex_);
    quit_ = true;
  }
  pool_start_.notify_all();
  for (std::thread& t : workers_) t.join();
}

void Mppi::setCostVolume(std::shared_ptr<const CostVolume> volume) {
  std::lock_guard<std::mutex> lock(volume_mutex_);
  volume_ = std::move(volume);
}

void Mppi::setGoal(const Eigen::Vector2d& goal) { setWaypoints({goal}); }

void Mppi::setWaypoints(const std::vector<Eigen::Vector2d>& waypoints) {
  if (waypoints.empty()) throw std::invalid_argument("Mppi::setWaypoints: empty waypoint list");
  for (size_t i = 0; i < waypoints.size(); ++i)
    if (!waypoints[i].allFinite())
      throw std::invalid_argument("Mppi::setWaypoints: waypoint " + std::to_string(i) + " is not finite");
  waypoints_ = waypoints;
  waypoint_ = 0;
}

void Mppi::clearGoal() {
  waypoints_.clear();
  waypoint_ = 0;
}

void Mppi::reset() { warm_ = false; }

void Mppi::workerLoop(int worker) {
  uint64_t seen = 0;
  while (true) {
    void (Mppi::*job)(int);
    {
      std::unique_lock<std::mutex> lock(pool_mutex_);
      pool_start_.wait(lock, [&] { return quit_ || generation_ != seen; });
      if (quit_) return;
      seen = generation_;
      job = job_;
    }
    (this->*job)(worker);
    {
      std::lock_guard<std::mutex> lock(pool_mutex_);
      if (--pending_ == 0) pool_done_.notify_one();
    }
  }
}

void Mppi::runParallel(void (Mppi::*job)(int)) {
  if (workers_.empty()) {
    (this->*job)(0);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(pool_mutex_);
    job_ = job;
    pending_ = static_cast<int>(workers_.size());
    ++generation_;
  }
  pool_start_.notify_all();
  (this->*job)(0);
  std::unique_lock<std::mutex> lock(pool_mutex_);
  pool_done_.wait(lock, [&] { return pending_ == 0; });
}

void Mppi::warmStart(const VehicleState& state, double stamp) {
  const int n = history_ + config_.horizon;
  const double elapsed = stamp - last_stamp_;
  if (!warm_ || !std::isfinite(elapsed) || elapsed < 0.0 || elapsed > config_.horizon * config_.dt) {
    float v = static_cast<float>(state.v), d = static_cast<float>(state.delta);
    stepper_.clampControl(v, d);
    for (int j = 0; j < n; ++j) {
      sequence_[2 * j] = v;
      sequence_[2 * j + 1] = d;
    }
    return;
  }
  shiftSequence(sequence_.data(), scratch_.data(), n, elapsed / config_.dt);
  sequence_.swap(scratch_);
}

void Mppi::sampleAndRollout(int worker) {
  const int K = config_.samples, T = config_.horizon, N = static_cast<int>(workers_.size()) + 1;
  const int k_begin = static_cast<int>(static_cast<long>(K) * worker / N);
  const int k_end = static_cast<int>(static_cast<long>(K) * (worker + 1) / N);
  const float sv = static_cast<float>(config_.sigma_v), sd = static_cast<float>(config_.sigma_delta);
  const float inv_var_v = 1.f / (sv * sv), inv_var_d = 1.f / (sd * sd);
  const float corr = static_cast<float>(config_.noise_correlation);
  const float innovation = std::sqrt(1.f - corr * corr);
  const ZigguratNormal& normal = ZigguratNormal::instance();
  const float* nominal = sequence_.data() + 2 * history_;
  const uint64_t solve_seed = mix64(config_.seed ^ mix64(solve_index_ + 0x632BE59BD9B4E019ull));
  for (int k = k_begin; k < k_end; ++k) {
    float* u = samples_.data() + static_cast<size_t>(k) * T * 2;
    float control = 0.f;
    if (k == 0) {  // the nominal sequence itself, so the current plan is always a candidate
      std::copy(nominal, nominal + 2 * T, u);
    } else {
      SplitMix64 rng{mix64(solve_seed ^ mix64(static_cast<uint64_t>(k)))};
      // AR(1) noise e_t = a e_{t-1} + sqrt(1 - a^2) z_t: stationary with the configured sigma but
      // correlated in time, so a sample commits to a manoeuvre (a sustained turn around an
      // obstacle) instead of jittering around the nominal, which a lagged steering filters out.
      float e0 = normal.sample(rng), e1 = normal.sample(rng);
      for (int t = 0; t < T; ++t) {
        if (t > 0) {
          e0 = corr * e0 + innovation * normal.sample(rng);
          e1 = corr * e1 + innovation * normal.sample(rng);
        }
        float v = nominal[2 * t] + sv * e0, d = nominal[2 * t + 1] + sd * e1;
        stepper_.clampControl(v, d);
        u[2 * t] = v;
        u[2 * t + 1] = d;
        control += nominal[2 * t] * (v - nominal[2 * t]) * inv_var_v +
                   nominal[2 * t + 1] * (d - nominal[2 * t + 1]) * inv_var_d;
      }
    }
    control_costs_[k] = control;
  }
  if (k_end > k_begin)
    rolloutCosts(*active_volume_, frame_, stepper_, start_, samples_.data() + static_cast<size_t>(k_begin) * T * 2,
                 k_end - k_begin, T, terms_, rollouts_.data() + k_begin);
  for (int k = k_begin; k < k_end; ++k) {
    const double cost = rollouts_[k].cost + config_.control_cost_weight * control_costs_[k];
    blocked_[k] = rollouts_[k].blocked || !std::isfinite(cost);
    costs_[k] = std::isfinite(cost) ? cost : std::numeric_limits<double>::infinity();
  }
}

void Mppi::average(int worker) {
  const int K = config_.samples, T = config_.horizon, N = static_cast<int>(workers_.size()) + 1;
  const int t_begin = static_cast<int>(static_cast<long>(T) * worker / N);
  const int t_end = static_cast<int>(static_cast<long>(T) * (worker + 1) / N);
  float* out = sequence_.data() + 2 * history_;
  for (int t = t_begin; t < t_end; ++t) {
    double v = 0.0, d = 0.0;
    for (int k = 0; k < K; ++k) {
      const double w = weights_[k];
      if (w == 0.0) continue;
      const float* u = samples_.data() + (static_cast<size_t>(k) * T + t) * 2;
      v += w * u[0];
      d += w * u[1];
    }
    out[2 * t] = static_cast<float>(v);
    out[2 * t + 1] = static_cast<float>(d);
  }
}

MppiResult Mppi::stopResult(MppiStatus status, double delta) {
  MppiResult r;
  r.status = status;
  r.stop = true;
  r.command.v_des = 0.0;
  const double dmax = config_.vehicle.delta_des_max;
  r.command.delta_des = std::isfinite(delta) ? std::min(std::max(delta, -dmax), dmax) : 0.0;
  r.waypoint_index = static_cast<int>(waypoint_);
  warm_ = false;  // the next plan starts from what the vehicle then does
  return r;
}

void Mppi::setRolloutTerms(const VehicleState& state) {
  terms_.goal_x = static_cast<float>(waypoints_[waypoint_].x() - state.x);
  terms_.goal_y = static_cast<float>(waypoints_[waypoint_].y() - state.y);
  terms_.has_next = waypoint_ + 1 < waypoints_.size();
  if (terms_.has_next) {
    terms_.next_x = static_cast<float>(waypoints_[waypoint_ + 1].x() - state.x);
    terms_.next_y = static_cast<float>(waypoints_[waypoint_ + 1].y() - state.y);
  }
  terms_.switch_radius = static_cast<float>(config_.waypoint_radius);
  terms_.map_weight = static_cast<float>(config_.map_weight);
  unavoidable_per_m_ = config_.unavoidable_cost_margin > 0.0
                           ? unavoidableCostPerMetre(*active_volume_, frame_, config_, state, waypoints_[waypoint_])
                           : 0.0;
  goal_weight_ = raisedGoalWeight(config_, unavoidable_per_m_);
  terms_.goal_weight = static_cast<float>(goal_weight_);
  terms_.blocked_cost = static_cast<float>(config_.blocked_cost);
  terms_.per_distance = config_.map_cost == MapCost::kPerDistance;
  terms_.distance_scale = terms_.per_distance ? static_cast<float>(1.0 / config_.map_cost_reference_speed) : 1.f;
  footprintChecks(config_.footprint_front, &terms_);
}

MppiResult Mppi::solve(const VehicleState& state, double stamp) {
  if (!state.finite()) return stopResult(MppiStatus::kInvalidState, 0.0);
  std::shared_ptr<const CostVolume> volume;
  {
    std::lock_guard<std::mutex> lock(volume_mutex_);
    volume = volume_;
  }
  if (!volume) return stopResult(MppiStatus::kNoCostmap, state.delta);
  if (waypoints_.empty()) return stopResult(MppiStatus::kNoGoal, state.delta);
  const Eigen::Vector2d p(state.x, state.y);
  while ((waypoints_[waypoint_] - p).norm() < config_.waypoint_radius) {
    if (waypoint_ + 1 == waypoints_.size()) return stopResult(MppiStatus::kGoalReached, state.delta);
    ++waypoint_;
  }

  warmStart(state, stamp);
  active_volume_ = volume.get();
  frame_ = volume->frameAt(state.x, state.y);
  start_ = state;
  setRolloutTerms(state);

  runParallel(&Mppi::sampleAndRollout);

  const int K = config_.samples;
  int blocked = 0;
  double best = std::numeric_limits<double>::infinity();
  for (int k = 0; k < K; ++k) {
    blocked += blocked_[k];
    if (!blocked_[k]) best = std::min(best, costs_[k]);
  }
  ++solve_index_;
  if (blocked == K) {
    MppiResult r = stopResult(MppiStatus::kAllBlocked, state.delta);
    r.blocked_samples = blocked;
    r.goal_weight = goal_weight_;
    r.unavoidable_cost_per_m = unavoidable_per_m_;
    return r;
  }
  // Softmax with the min-cost baseline; blocked rollouts get no weight at all.
  double sum = 0.0;
  const double inv_lambda = 1.0 / config_.temperature;
  for (int k = 0; k < K; ++k) {
    weights_[k] = blocked_[k] ? 0.0 : std::exp(-(costs_[k] - best) * inv_lambda);
    sum += weights_[k];
  }
  double sum_sq = 0.0;
  for (int k = 0; k < K; ++k) {
    weights_[k] /= sum;
    sum_sq += weights_[k] * weights_[k];
  }
  runParallel(&Mppi::average);

  // Smooth the new sequence together with the history in front of it, then clamp (the smoother's
  // negative side lobes could step past a limit).
  const int n = history_ + config_.horizon;
  if (history_ > 0) {
    for (int ch = 0; ch < 2; ++ch) smoother_.apply(sequence_.data() + ch, scratch_.data() + ch, n, history_, 2);
    std::copy(scratch_.begin() + 2 * history_, scratch_.end(), sequence_.begin() + 2 * history_);
  }
  for (int j = history_; j < n; ++j) stepper_.clampControl(sequence_[2 * j], sequence_[2 * j + 1]);

  warm_ = true;
  last_stamp_ = stamp;
  MppiResult r;
  r.status = MppiStatus::kOk;
  r.command.v_des = sequence_[2 * history_];
  r.command.delta_des = sequence_[2 * history_ + 1];
  r.min_cost = best;
  r.blocked_samples = blocked;
  r.effective_samples = 1.0 / sum_sq;
  r.waypoint_index = static_cast<int>(waypoint_);
  r.goal_weight = goal_weight_;
  r.unavoidable_cost_per_m = unavoidable_per_m_;
  return r;
}

std::vector<Control> Mppi::controls() const {
  std::vector<Control> out(config_.horizon);
  for (int t = 0; t < config_.horizon; ++t) {
    out[t].v_des = sequence_[2 * (history_ + t)];
    out[t].delta_des = sequence_[2 * (history_ + t) + 1];
  }
  return out;
}

std::vector<VehicleState> Mppi::plan(const VehicleState& state) const {
  std::vector<VehicleState> out{state};
  for (const Control& u : controls()) out.push_back(model_.step(out.back(), u, config_.dt));
  return out;
}

std::vector<VehicleState> Mppi::sampleRollout(int k, const VehicleState& state) const {
  if (k < 0 || k >= config_.samples)
    throw std::out_of_range("Mppi::sampleRollout: sample " + std::to_string(k) + " out of range");
  std::vector<VehicleState> out{state};
  const float* u = samples_.data() + static_cast<size_t>(k) * config_.horizon * 2;
  for (int t = 0; t < config_.horizon; ++t)
    out.push_back(model_.step(out.back(), Control{u[2 * t], u[2 * t + 1]}, config_.dt));
  return out;
}

}  // namespace hdif
