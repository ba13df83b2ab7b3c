#include "hdif/mppi.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>

#include "hdif/gaussian.hpp"

namespace hdif {

namespace {

void require(bool ok, const char* message) {
  if (!ok) throw std::invalid_argument(std::string("MppiConfig: ") + message);
}

// Four rollouts stepped at once with GCC/Clang vector extensions: SSE2 on any x86-64, NEON on
// ARM, no -march flags. The arithmetic is BicycleStepper<float>::step's, lane-wise; the inline
// trigonometry falls back to the standard functions per lane outside its ranges, like the scalar
// StepperTrig<float>.
typedef float v4f __attribute__((vector_size(16)));
typedef int32_t v4i __attribute__((vector_size(16)));

inline v4f splat(float a) { return v4f{a, a, a, a}; }
inline v4f vmin(v4f a, v4f b) { return a < b ? a : b; }
inline v4f vmax(v4f a, v4f b) { return a > b ? a : b; }
inline v4f vabs(v4f a) { return a < splat(0.f) ? -a : a; }
inline bool any(v4i m) { return (m[0] | m[1] | m[2] | m[3]) != 0; }

// CostVolume::lookup for four points at once: the index arithmetic in vectors, then per lane the
// lethal byte and the 8 interleaved cost values (4 cells x 2 speeds), blended in vectors. Lanes
// outside the map get the unknown cost and are never lethal; their (clamped) addresses stay valid.
// Cell indices are computed in float, exact below 2^24 cells x speeds.
inline v4f lookupPack(const CostVolume::Raw& m, const CostVolume::Frame& f, v4f x, v4f y, v4f v, v4i& lethal_out) {
  const v4f r = f.row_offset - x * f.inv_resolution;
  const v4f c = f.col_offset - y * f.inv_resolution;
  const v4i inside = (r >= -0.5f) & (c >= -0.5f) & (r < m.row_limit) & (c < m.col_limit);
  const v4f rc = vmin(vmax(r, splat(0.f)), splat(m.max_row));
  const v4f cc = vmin(vmax(c, splat(0.f)), splat(m.max_col));
  const v4f rn = __builtin_convertvector(__builtin_convertvector(rc + 0.5f, v4i), v4f);
  const v4f cn = __builtin_convertvector(__builtin_convertvector(cc + 0.5f, v4i), v4f);
  const v4f r0 = vmin(__builtin_convertvector(__builtin_convertvector(rc, v4i), v4f), splat(float(m.rows - 2)));
  const v4f c0 = vmin(__builtin_convertvector(__builtin_convertvector(cc, v4i), v4f), splat(float(m.cols - 2)));
  const v4f wr = rc - r0, wc = cc - c0;
  v4f knot = splat(m.knots[0]), inv = splat(m.inv_step[0]), seg = splat(0.f);
  for (int k = 1; k <= m.last_segment; ++k) {
    const v4i above = v > m.knots[k];
    knot = above ? splat(m.knots[k]) : knot;
    inv = above ? splat(m.inv_step[k]) : inv;
    seg = above ? splat(float(k)) : seg;
  }
  const v4f ws = vmin(vmax((v - knot) * inv, splat(0.f)), splat(1.f));
  const float rows = float(m.rows), ns = float(m.nspeeds);
  const v4i cell = __builtin_convertvector((c0 * rows + r0) * ns + seg, v4i);
  const v4i nearest = __builtin_convertvector(cn * rows + rn, v4i);
  const size_t col_stride = static_cast<size_t>(m.rows) * m.nspeeds;
  v4f a0, a1, b0, b1, e0, e1, g0, g1;  // (r0,c0) (r1,c0) (r0,c1) (r1,c1), speeds s and s+1
  for (int p = 0; p < 4; ++p) {
    lethal_out[p] = (inside[p] && m.lethal[nearest[p]]) ? -1 : 0;
    const float* p00 = m.data + cell[p];
    const float* p10 = p00 + m.nspeeds;
    const float* p01 = p00 + col_stride;
    const float* p11 = p01 + m.nspeeds;
    a0[p] = p00[0];
    a1[p] = p00[1];
    b0[p] = p10[0];
    b1[p] = p10[1];
    e0[p] = p01[0];
    e1[p] = p01[1];
    g0[p] = p11[0];
    g1[p] = p11[1];
  }
  const v4f a00 = a0 + ws * (a1 - a0), a10 = b0 + ws * (b1 - b0);
  const v4f a01 = e0 + ws * (e1 - e0), a11 = g0 + ws * (g1 - g0);
  const v4f top = a00 + wr * (a10 - a00);
  const v4f bottom = a01 + wr * (a11 - a01);
  const v4f value = top + wc * (bottom - top);
  if (m.hold_edge) return value;  // rc, cc were clamped to the edge
  if (!m.outside) return inside ? value : splat(m.unknown);
  if (!any(~inside)) return value;
  // Beyond the map, a cost per speed layer (the expected unknown model), blended like the map.
  v4f o0, o1;
  for (int p = 0; p < 4; ++p) {
    const int s = static_cast<int>(seg[p]);
    o0[p] = m.outside[s];
    o1[p] = m.outside[s + 1];
  }
  return inside ? value : o0 + ws * (o1 - o0);
}

struct PackState {
  v4f x, y, theta, c, s, v, delta;
};

// Returns the step's mean speed (the arc it covers is |v_bar| dt).
inline v4f stepPack(const BicycleStepper<float>& k, PackState& st, v4f v_des, v4f d_des) {
  const v4f dv = st.v - v_des, dd = st.delta - d_des;
  const v4f v_bar = v_des + dv * k.mean_v;
  const v4f d_bar = d_des + dd * k.mean_delta;
  const v4f y2 = d_bar * d_bar;
  v4f tn = d_bar * (945.0f + y2 * (-105.0f + y2)) / (945.0f + y2 * (-420.0f + 15.0f * y2));
  const v4i tan_far = vabs(d_bar) > 1.0f;
  if (any(tan_far))
    for (int p = 0; p < 4; ++p)
      if (tan_far[p]) tn[p] = std::tan(d_bar[p]);
  const v4f dtheta = v_bar * tn * (k.inv_wheelbase * k.dt);
  const v4f half = 0.5f * dtheta;
  const v4f h2 = half * half;
  v4f sh = half * (1.0f - h2 * (1.0f / 6.0f - h2 * (1.0f / 120.0f - h2 * (1.0f / 5040.0f - h2 * (1.0f / 362880.0f)))));
  v4f ch = 1.0f - h2 * (0.5f - h2 * (1.0f / 24.0f - h2 * (1.0f / 720.0f - h2 * (1.0f / 40320.0f))));
  v4f sinc = 1.0f - h2 * (1.0f / 6.0f - h2 * (1.0f / 120.0f - h2 * (1.0f / 5040.0f)));
  const v4i trig_far = vabs(half) > 0.4f;
  if (any(trig_far))
    for (int p = 0; p < 4; ++p)
      if (trig_far[p]) {
        sh[p] = std::sin(half[p]);
        ch[p] = std::cos(half[p]);
        sinc[p] = sh[p] / half[p];
      }
  const v4f chord = v_bar * k.dt * sinc;
  const v4f dir_c = st.c * ch - st.s * sh;
  const v4f dir_s = st.s * ch + st.c * sh;
  st.x += chord * dir_c;
  st.y += chord * dir_s;
  st.c = dir_c * ch - dir_s * sh;
  st.s = dir_s * ch + dir_c * sh;
  st.theta += dtheta;
  st.v = vmin(vmax(v_des + dv * k.decay_v, splat(k.v_min)), splat(k.v_max));
  st.delta = vmin(vmax(d_des + dd * k.decay_delta, splat(-k.delta_max)), splat(k.delta_max));
  return v_bar;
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

void rolloutCosts(const CostVolume& volume, const CostVolume::Frame& frame, const BicycleStepper<float>& stepper,
                  const VehicleState& s0, const float* controls, int count, int horizon, const RolloutTerms& terms,
                  RolloutResult* out) {
  // Rollouts are advanced kRolloutLanes at a time, step by step: a single rollout is one long
  // chain of dependent float operations (latency bound); interleaving independent ones lets the
  // CPU overlap them. Every lane runs the same instructions, and a short last pack repeats its last
  // rollout, so a rollout's cost does not depend on which pack it lands in (thread-count
  // independence).
  constexpr int P = kRolloutLanes;
  static_assert(P == 4, "the pack stepper is written for 4 lanes");
  const float th0 = static_cast<float>(s0.theta);
  const float c0 = static_cast<float>(std::cos(s0.theta)), sn0 = static_cast<float>(std::sin(s0.theta));
  const size_t stride = static_cast<size_t>(horizon) * 2;
  const float r2 = terms.has_next ? terms.switch_radius * terms.switch_radius : -1.f;
  const CostVolume::Raw raw = volume.raw();
  for (int base = 0; base < count; base += P) {
    const float* u[P];
    for (int p = 0; p < P; ++p) u[p] = controls + stride * static_cast<size_t>(std::min(base + p, count - 1));
    PackState st;
    st.x = st.y = splat(0.f);
    st.theta = splat(th0);
    st.c = splat(c0);
    st.s = splat(sn0);
    st.v = splat(static_cast<float>(s0.v));
    st.delta = splat(static_cast<float>(s0.delta));
    v4f sum = splat(0.f), end_x = splat(0.f), end_y = splat(0.f);
    v4i live = {-1, -1, -1, -1}, reach = {0, 0, 0, 0};
    for (int t = 0; t < horizon; ++t) {
      const v4f v_des = {u[0][2 * t], u[1][2 * t], u[2][2 * t], u[3][2 * t]};
      const v4f d_des = {u[0][2 * t + 1], u[1][2 * t + 1], u[2][2 * t + 1], u[3][2 * t + 1]};
      const v4f v_bar = stepPack(stepper, st, v_des, d_des);
      // Cost at the rollout's own speed; reversing reads the layer of the same |v|.
      v4i lethal;
      const v4f cost = lookupPack(raw, frame, st.x, st.y, vabs(st.v), lethal);
      for (int q = 0; q < terms.checks; ++q) {  // the rest of the footprint: lethal only
        v4i front_lethal;
        const v4f d = splat(terms.check_offset[q]);
        lookupPack(raw, frame, st.x + st.c * d, st.y + st.s * d, vabs(st.v), front_lethal);
        lethal |= front_lethal;
      }
      const v4i hit = live & lethal;
      if (any(hit)) {  // freeze those lanes where they hit the obstacle
        end_x = hit ? st.x : end_x;
        end_y = hit ? st.y : end_y;
        live &= ~lethal;
        if (!any(live)) break;
      }
      const v4f step_cost = terms.per_distance ? cost * (vabs(v_bar) * terms.distance_scale) : cost;
      sum += live ? step_cost : splat(0.f);
      const v4f gx = st.x - terms.goal_x, gy = st.y - terms.goal_y;
      reach |= live & (gx * gx + gy * gy < r2);
    }
    end_x = live ? st.x : end_x;
    end_y = live ? st.y : end_y;
    for (int p = 0; p < P && base + p < count; ++p) {
      const float x = end_x[p], y = end_y[p];
      const bool blocked = live[p] == 0;
      float to_go;
      if (reach[p]) {
        to_go = std::hypot(x - terms.next_x, y - terms.next_y);
      } else {
        to_go = std::hypot(x - terms.goal_x, y - terms.goal_y);
        if (terms.has_next) to_go += std::hypot(terms.next_x - terms.goal_x, terms.next_y - terms.goal_y);
      }
      out[base + p].blocked = blocked;
      out[base + p].cost = static_cast<double>(terms.map_weight * sum[p] + terms.goal_weight * to_go) +
                           (blocked ? static_cast<double>(terms.blocked_cost) : 0.0);
    }
  }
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
  terms_.goal_weight = static_cast<float>(config_.goal_weight);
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
