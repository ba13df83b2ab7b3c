// The rollout kernel as it was before the pipelined one in mppi.cpp: one pack of four rollouts
// stepped and looked up in lock-step, the gathers lane by lane. Kept unchanged as the reference
// that rolloutCosts is tested against (gtest: equal results on random inputs) and benchmarked
// against in the same run (bench_mppi).
#include <algorithm>
#include <cmath>

#include "hdif/mppi.hpp"

namespace hdif {

namespace {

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

void rolloutCostsReference(const CostVolume& volume, const CostVolume::Frame& frame,
                           const BicycleStepper<float>& stepper, const VehicleState& s0, const float* controls,
                           int count, int horizon, const RolloutTerms& terms, RolloutResult* out) {
  // Rollouts are advanced four at a time, step by step: a single rollout is one long
  // chain of dependent float operations (latency bound); interleaving independent ones lets the
  // CPU overlap them. Every lane runs the same instructions, and a short last pack repeats its last
  // rollout, so a rollout's cost does not depend on which pack it lands in (thread-count
  // independence).
  constexpr int P = 4;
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

}  // namespace hdif
