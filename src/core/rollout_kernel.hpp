// The MPPI rollout kernel (rolloutCosts), written once for a lane count W: W rollouts advance
// together in GCC/Clang vector extensions. mppi.cpp instantiates it at 4 lanes (SSE2 on any
// x86-64, NEON on ARM, no -march flags); rollout_avx2.cpp at 8 lanes inside an AVX2 target region,
// chosen at run time where the CPU has AVX2. Every operation is the same IEEE single-precision one
// at every width (no FMA is enabled anywhere, so nothing is contracted), so a rollout's result does
// not depend on the width, and equals rolloutCostsReference's.
//
// Internal to src/core: everything is in an anonymous namespace, so the two instantiations, built
// for different targets, never share a symbol.
#pragma once

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "hdif/bicycle.hpp"
#include "hdif/cost_volume.hpp"
#include "hdif/mppi.hpp"

#if defined(__SSE2__)
#include <immintrin.h>
#endif

// Set by the includer that builds the kernel in an AVX2 target region (GCC's target pragma does
// not define __AVX2__ there).
#if !defined(HDIF_KERNEL_AVX2)
#define HDIF_KERNEL_AVX2 0
#endif

namespace hdif {
namespace {

template <int W>
struct Lanes;
template <>
struct Lanes<4> {
  typedef float F __attribute__((vector_size(16)));
  typedef int32_t I __attribute__((vector_size(16)));
};
template <>
struct Lanes<8> {
  typedef float F __attribute__((vector_size(32)));
  typedef int32_t I __attribute__((vector_size(32)));
};

template <class F>
inline F splat(float a) {
  return F{} + a;
}

// min, max and |a| as single instructions where the ISA has them (a < b ? a : b is exactly minps,
// a > b ? a : b maxps); |a| clears the sign bit, which differs from a < 0 ? -a : a only in the
// sign of a zero, and no result below depends on that sign.
template <class F>
inline F vmin(F a, F b) {
#if HDIF_KERNEL_AVX2
  if constexpr (sizeof(F) == 32)
    return reinterpret_cast<F>(_mm256_min_ps(reinterpret_cast<__m256>(a), reinterpret_cast<__m256>(b)));
#endif
#if defined(__SSE2__)
  if constexpr (sizeof(F) == 16)
    return reinterpret_cast<F>(_mm_min_ps(reinterpret_cast<__m128>(a), reinterpret_cast<__m128>(b)));
#endif
  return a < b ? a : b;
}
template <class F>
inline F vmax(F a, F b) {
#if HDIF_KERNEL_AVX2
  if constexpr (sizeof(F) == 32)
    return reinterpret_cast<F>(_mm256_max_ps(reinterpret_cast<__m256>(a), reinterpret_cast<__m256>(b)));
#endif
#if defined(__SSE2__)
  if constexpr (sizeof(F) == 16)
    return reinterpret_cast<F>(_mm_max_ps(reinterpret_cast<__m128>(a), reinterpret_cast<__m128>(b)));
#endif
  return a > b ? a : b;
}
template <class F, class I>
inline F vabs(F a) {
  return reinterpret_cast<F>(reinterpret_cast<I>(a) & 0x7FFFFFFF);
}

// Lane p of a mask (0 or -1 per lane) as bit p: tests and combinations of masks stay in one
// integer register instead of lane extractions.
template <int W, class I>
inline int laneBits(I m) {
#if HDIF_KERNEL_AVX2
  if constexpr (W == 8) return _mm256_movemask_ps(reinterpret_cast<__m256>(m));
#endif
#if defined(__SSE2__)
  if constexpr (W == 4) return _mm_movemask_ps(reinterpret_cast<__m128>(m));
#endif
  int bits = 0;
  for (int p = 0; p < W; ++p) bits |= (m[p] & 1) << p;
  return bits;
}

// The mask whose lane p is -1 where bit p of `bits` is set.
template <int W, class I>
inline I laneMask(int bits) {
  I bit;
  for (int p = 0; p < W; ++p) bit[p] = 1 << p;
  return ((I{} + bits) & bit) != 0;
}

// Where CostVolume::lookup reads for W points, split from the reads so that a pack's next steps
// can be computed (and their cache lines requested) before the reads of this one. The arithmetic
// is lookup()'s, in vectors; cell indices are computed in float, exact below 2^24 cells x speeds.
// Lanes outside the map read clamped, valid addresses.
template <int W>
struct PackIndex {
  typedef typename Lanes<W>::F F;
  typedef typename Lanes<W>::I I;
  I cell;     // the first of the 8 interleaved values (r0, c0, speed s)
  I nearest;  // the lethal byte of the cell containing the point
  I inside;   // the point is in the map
  I seg;      // speed segment s
  F wr, wc, ws;
};

// The lethal cell of W points (the footprint checks read nothing else).
template <int W, class F = typename Lanes<W>::F, class I = typename Lanes<W>::I>
inline void lethalIndexPack(const CostVolume::Raw& m, const CostVolume::Frame& f, F x, F y, I& nearest, I& inside) {
  const F r = f.row_offset - x * f.inv_resolution;
  const F c = f.col_offset - y * f.inv_resolution;
  inside = (r >= -0.5f) & (c >= -0.5f) & (r < m.row_limit) & (c < m.col_limit);
  const F rc = vmin(vmax(r, splat<F>(0.f)), splat<F>(m.max_row));
  const F cc = vmin(vmax(c, splat<F>(0.f)), splat<F>(m.max_col));
  const F rn = __builtin_convertvector(__builtin_convertvector(rc + 0.5f, I), F);
  const F cn = __builtin_convertvector(__builtin_convertvector(cc + 0.5f, I), F);
  nearest = __builtin_convertvector(cn * float(m.rows) + rn, I);
}

template <int W, class F = typename Lanes<W>::F, class I = typename Lanes<W>::I>
inline PackIndex<W> indexPack(const CostVolume::Raw& m, const CostVolume::Frame& f, F x, F y, F v) {
  PackIndex<W> ix;
  const F r = f.row_offset - x * f.inv_resolution;
  const F c = f.col_offset - y * f.inv_resolution;
  ix.inside = (r >= -0.5f) & (c >= -0.5f) & (r < m.row_limit) & (c < m.col_limit);
  const F rc = vmin(vmax(r, splat<F>(0.f)), splat<F>(m.max_row));
  const F cc = vmin(vmax(c, splat<F>(0.f)), splat<F>(m.max_col));
  const F rn = __builtin_convertvector(__builtin_convertvector(rc + 0.5f, I), F);
  const F cn = __builtin_convertvector(__builtin_convertvector(cc + 0.5f, I), F);
  const F r0 = vmin(__builtin_convertvector(__builtin_convertvector(rc, I), F), splat<F>(float(m.rows - 2)));
  const F c0 = vmin(__builtin_convertvector(__builtin_convertvector(cc, I), F), splat<F>(float(m.cols - 2)));
  ix.wr = rc - r0;
  ix.wc = cc - c0;
  // The speed segment: the last knot below v (knots increase, so the masks are nested). The weight
  // of every candidate segment is computed and the segment's selected: the same value as computing
  // it from the selected knot, for one select instead of three per knot.
  F ws = (v - m.knots[0]) * m.inv_step[0];
  I seg = I{};
  for (int k = 1; k <= m.last_segment; ++k) {
    const I above = v > m.knots[k];
    ws = above ? (v - m.knots[k]) * m.inv_step[k] : ws;
    seg -= above;
  }
  ix.ws = vmin(vmax(ws, splat<F>(0.f)), splat<F>(1.f));
  ix.seg = seg;
  const float rows = float(m.rows), ns = float(m.nspeeds);
  ix.cell = __builtin_convertvector((c0 * rows + r0) * ns, I) + seg;
  ix.nearest = __builtin_convertvector(cn * rows + rn, I);
  return ix;
}

// Asks for the cache lines a lookup will read: the two runs (r0 and r0 + 1 at speeds s, s + 1) of
// columns c0 and c0 + 1, and the lethal byte. The map is megabytes and a rollout moves to new
// lines every step, so without this most steps wait for the memory.
template <int W>
inline void prefetchPack(const CostVolume::Raw& m, size_t col_stride, const PackIndex<W>& ix) {
  for (int p = 0; p < W; ++p) {
    const float* p00 = m.data + ix.cell[p];
    __builtin_prefetch(p00);
    __builtin_prefetch(p00 + m.nspeeds + 1);
    __builtin_prefetch(p00 + col_stride);
    __builtin_prefetch(p00 + col_stride + m.nspeeds + 1);
    __builtin_prefetch(m.lethal + ix.nearest[p]);
  }
}

// Lanes whose lethal byte is set (points outside the map never are; the bytes are 0 or 1).
template <int W, class I>
inline int lethalBits(const CostVolume::Raw& m, I nearest, I inside) {
  int bits = 0;
  for (int p = 0; p < W; ++p) bits |= m.lethal[nearest[p]] << p;
  return bits & laneBits<W>(inside);
}

#if defined(__SSE2__)
// (r0, speeds s, s + 1 | r0 + 1, speeds s, s + 1) of one column: two 8-byte loads.
inline __m128 loadRun(const float* p, int nspeeds) {
  return _mm_loadh_pi(_mm_loadl_pi(_mm_setzero_ps(), reinterpret_cast<const __m64*>(p)),
                      reinterpret_cast<const __m64*>(p + nspeeds));
}
#endif

// The 8 values of each lane (4 cells x 2 speeds) as per-value vectors: (r0,c0) (r1,c0) (r0,c1)
// (r1,c1), speeds s and s + 1. With SSE/AVX per lane two 8-byte loads per column and a 4 x 4
// transpose (in each 128-bit half) instead of 8 lane insertions through the stack.
template <int W, class F = typename Lanes<W>::F>
inline void gatherValues(const CostVolume::Raw& m, size_t col_stride, const PackIndex<W>& ix, F v[8]) {
#if HDIF_KERNEL_AVX2
  if constexpr (W == 8) {
    __m256 top[4], bottom[4];
    for (int p = 0; p < 4; ++p) {
      const float* lo = m.data + ix.cell[p];
      const float* hi = m.data + ix.cell[p + 4];
      top[p] = _mm256_insertf128_ps(_mm256_castps128_ps256(loadRun(lo, m.nspeeds)), loadRun(hi, m.nspeeds), 1);
      bottom[p] = _mm256_insertf128_ps(_mm256_castps128_ps256(loadRun(lo + col_stride, m.nspeeds)),
                                       loadRun(hi + col_stride, m.nspeeds), 1);
    }
    for (int half = 0; half < 2; ++half) {
      const __m256* r = half ? bottom : top;
      const __m256 t0 = _mm256_unpacklo_ps(r[0], r[1]), t1 = _mm256_unpackhi_ps(r[0], r[1]);
      const __m256 t2 = _mm256_unpacklo_ps(r[2], r[3]), t3 = _mm256_unpackhi_ps(r[2], r[3]);
      v[4 * half + 0] = reinterpret_cast<F>(_mm256_shuffle_ps(t0, t2, 0x44));
      v[4 * half + 1] = reinterpret_cast<F>(_mm256_shuffle_ps(t0, t2, 0xEE));
      v[4 * half + 2] = reinterpret_cast<F>(_mm256_shuffle_ps(t1, t3, 0x44));
      v[4 * half + 3] = reinterpret_cast<F>(_mm256_shuffle_ps(t1, t3, 0xEE));
    }
    return;
  }
#endif
#if defined(__SSE2__)
  if constexpr (W == 4) {
    __m128 top[4], bottom[4];
    for (int p = 0; p < 4; ++p) {
      top[p] = loadRun(m.data + ix.cell[p], m.nspeeds);
      bottom[p] = loadRun(m.data + ix.cell[p] + col_stride, m.nspeeds);
    }
    _MM_TRANSPOSE4_PS(top[0], top[1], top[2], top[3]);
    _MM_TRANSPOSE4_PS(bottom[0], bottom[1], bottom[2], bottom[3]);
    for (int q = 0; q < 4; ++q) {
      v[q] = reinterpret_cast<F>(top[q]);
      v[4 + q] = reinterpret_cast<F>(bottom[q]);
    }
    return;
  }
#endif
  float lanes[8][W];
  for (int p = 0; p < W; ++p) {
    const float* p00 = m.data + ix.cell[p];
    const float* p01 = p00 + col_stride;
    lanes[0][p] = p00[0];
    lanes[1][p] = p00[1];
    lanes[2][p] = p00[m.nspeeds];
    lanes[3][p] = p00[m.nspeeds + 1];
    lanes[4][p] = p01[0];
    lanes[5][p] = p01[1];
    lanes[6][p] = p01[m.nspeeds];
    lanes[7][p] = p01[m.nspeeds + 1];
  }
  for (int q = 0; q < 8; ++q) std::memcpy(&v[q], lanes[q], sizeof(F));
}

// The cost lookup() gives at an index, blended in vectors. Outside the map the unknown cost, the
// held edge, or the cost per speed layer beyond it, as lookup().
template <int W, class F = typename Lanes<W>::F>
inline F gatherPack(const CostVolume::Raw& m, size_t col_stride, const PackIndex<W>& ix) {
  F g[8];
  gatherValues<W>(m, col_stride, ix, g);
  const F ws = ix.ws, wr = ix.wr, wc = ix.wc;
  const F a00 = g[0] + ws * (g[1] - g[0]), a10 = g[2] + ws * (g[3] - g[2]);
  const F a01 = g[4] + ws * (g[5] - g[4]), a11 = g[6] + ws * (g[7] - g[6]);
  const F top = a00 + wr * (a10 - a00);
  const F bottom = a01 + wr * (a11 - a01);
  const F value = top + wc * (bottom - top);
  if (m.hold_edge) return value;  // rc, cc were clamped to the edge
  if (!m.outside) return ix.inside ? value : splat<F>(m.unknown);
  if (laneBits<W>(ix.inside) == (1 << W) - 1) return value;
  // Beyond the map, a cost per speed layer (the expected unknown model), blended like the map.
  F o0, o1;
  for (int p = 0; p < W; ++p) {
    o0[p] = m.outside[ix.seg[p]];
    o1[p] = m.outside[ix.seg[p] + 1];
  }
  return ix.inside ? value : o0 + ws * (o1 - o0);
}

template <int W>
struct PackState {
  typename Lanes<W>::F x, y, theta, c, s, v, delta;
};

// The W lanes' controls of steps t and t + 1 (when t + 1 < horizon) from rows of (v_des,
// delta_des) pairs: with SSE/AVX one 16-byte load per lane and a transpose.
template <int W, class F = typename Lanes<W>::F>
inline void loadControls(const float* const* u, int t, int horizon, F& v_des, F& d_des, F& v_next, F& d_next) {
#if HDIF_KERNEL_AVX2
  if constexpr (W == 8) {
    if (t + 1 < horizon) {
      __m256 r[4];
      for (int p = 0; p < 4; ++p)
        r[p] =
            _mm256_insertf128_ps(_mm256_castps128_ps256(_mm_loadu_ps(u[p] + 2 * t)), _mm_loadu_ps(u[p + 4] + 2 * t), 1);
      const __m256 t0 = _mm256_unpacklo_ps(r[0], r[1]), t1 = _mm256_unpackhi_ps(r[0], r[1]);
      const __m256 t2 = _mm256_unpacklo_ps(r[2], r[3]), t3 = _mm256_unpackhi_ps(r[2], r[3]);
      v_des = reinterpret_cast<F>(_mm256_shuffle_ps(t0, t2, 0x44));
      d_des = reinterpret_cast<F>(_mm256_shuffle_ps(t0, t2, 0xEE));
      v_next = reinterpret_cast<F>(_mm256_shuffle_ps(t1, t3, 0x44));
      d_next = reinterpret_cast<F>(_mm256_shuffle_ps(t1, t3, 0xEE));
      return;
    }
  }
#endif
#if defined(__SSE2__)
  if constexpr (W == 4) {
    if (t + 1 < horizon) {
      __m128 q0 = _mm_loadu_ps(u[0] + 2 * t), q1 = _mm_loadu_ps(u[1] + 2 * t);
      __m128 q2 = _mm_loadu_ps(u[2] + 2 * t), q3 = _mm_loadu_ps(u[3] + 2 * t);
      _MM_TRANSPOSE4_PS(q0, q1, q2, q3);
      v_des = reinterpret_cast<F>(q0);
      d_des = reinterpret_cast<F>(q1);
      v_next = reinterpret_cast<F>(q2);
      d_next = reinterpret_cast<F>(q3);
      return;
    }
  }
#endif
  for (int p = 0; p < W; ++p) {
    v_des[p] = u[p][2 * t];
    d_des[p] = u[p][2 * t + 1];
    if (t + 1 < horizon) {
      v_next[p] = u[p][2 * t + 2];
      d_next[p] = u[p][2 * t + 3];
    }
  }
}

// BicycleStepper<float>::step, lane-wise; the inline trigonometry falls back to the standard
// functions per lane outside its ranges, like the scalar StepperTrig<float>. Returns the step's
// mean speed (the arc it covers is |v_bar| dt).
template <int W, class F = typename Lanes<W>::F, class I = typename Lanes<W>::I>
inline F stepPack(const BicycleStepper<float>& k, PackState<W>& st, F v_des, F d_des) {
  const F dv = st.v - v_des, dd = st.delta - d_des;
  const F v_bar = v_des + dv * k.mean_v;
  const F d_bar = d_des + dd * k.mean_delta;
  const F y2 = d_bar * d_bar;
  F tn = d_bar * (945.0f + y2 * (-105.0f + y2)) / (945.0f + y2 * (-420.0f + 15.0f * y2));
  const int tan_far = laneBits<W>(vabs<F, I>(d_bar) > 1.0f);
  if (tan_far)
    for (int p = 0; p < W; ++p)
      if (tan_far >> p & 1) tn[p] = std::tan(d_bar[p]);
  const F dtheta = v_bar * tn * (k.inv_wheelbase * k.dt);
  const F half = 0.5f * dtheta;
  const F h2 = half * half;
  F sh = half * (1.0f - h2 * (1.0f / 6.0f - h2 * (1.0f / 120.0f - h2 * (1.0f / 5040.0f - h2 * (1.0f / 362880.0f)))));
  F ch = 1.0f - h2 * (0.5f - h2 * (1.0f / 24.0f - h2 * (1.0f / 720.0f - h2 * (1.0f / 40320.0f))));
  F sinc = 1.0f - h2 * (1.0f / 6.0f - h2 * (1.0f / 120.0f - h2 * (1.0f / 5040.0f)));
  const int trig_far = laneBits<W>(vabs<F, I>(half) > 0.4f);
  if (trig_far)
    for (int p = 0; p < W; ++p)
      if (trig_far >> p & 1) {
        sh[p] = std::sin(half[p]);
        ch[p] = std::cos(half[p]);
        sinc[p] = sh[p] / half[p];
      }
  const F chord = v_bar * k.dt * sinc;
  const F dir_c = st.c * ch - st.s * sh;
  const F dir_s = st.s * ch + st.c * sh;
  st.x += chord * dir_c;
  st.y += chord * dir_s;
  st.c = dir_c * ch - dir_s * sh;
  st.s = dir_s * ch + dir_c * sh;
  st.theta += dtheta;
  st.v = vmin(vmax(v_des + dv * k.decay_v, splat<F>(k.v_min)), splat<F>(k.v_max));
  st.delta = vmin(vmax(d_des + dd * k.decay_delta, splat<F>(-k.delta_max)), splat<F>(k.delta_max));
  return v_bar;
}

// What every pack of one rolloutCosts call shares.
struct KernelSetup {
  float th0, c0, sn0;  // the start heading and its cosine and sine
  size_t stride;       // floats per rollout in `controls`
  size_t col_stride;   // floats per map column (rows x speed layers)
  float r2;            // squared waypoint-switch radius; < 0 without a next waypoint
};

inline KernelSetup kernelSetup(const CostVolume::Raw& raw, const VehicleState& s0, int horizon,
                               const RolloutTerms& terms) {
  KernelSetup k;
  k.th0 = static_cast<float>(s0.theta);
  k.c0 = static_cast<float>(std::cos(s0.theta));
  k.sn0 = static_cast<float>(std::sin(s0.theta));
  k.stride = static_cast<size_t>(horizon) * 2;
  k.col_stride = static_cast<size_t>(raw.rows) * raw.nspeeds;
  k.r2 = terms.has_next ? terms.switch_radius * terms.switch_radius : -1.f;
  return k;
}

constexpr int kAhead = 8;  // steps computed ahead of their map reads; even: controls load two steps at a time

// One step computed ahead of its reads: where the pack is and which cells it will read.
template <int W>
struct Ahead {
  typedef typename Lanes<W>::F F;
  typedef typename Lanes<W>::I I;
  PackIndex<W> index;
  I check_nearest[RolloutTerms::kMaxChecks], check_inside[RolloutTerms::kMaxChecks];
  F x, y, v_bar;
};

// A pack's running totals: map cost, where blocked lanes stopped, the last pose, which lanes reached
// the waypoint, and which are still live (a bit per lane).
template <int W>
struct PackTotals {
  typedef typename Lanes<W>::F F;
  typedef typename Lanes<W>::I I;
  F sum, end_x, end_y, last_x, last_y;
  I reach;
  int live;
};

// The pack's start: the rollouts' control rows (a short last pack repeats its last rollout) and
// the vehicle's state in every lane.
template <int W, class F = typename Lanes<W>::F>
inline void startPack(const KernelSetup& k, const VehicleState& s0, const float* controls, int base, int count,
                      const float* u[W], PackState<W>& st) {
  for (int p = 0; p < W; ++p) {
    const int r = base + p < count ? base + p : count - 1;
    u[p] = controls + k.stride * static_cast<size_t>(r);
  }
  st.x = st.y = splat<F>(0.f);
  st.theta = splat<F>(k.th0);
  st.c = splat<F>(k.c0);
  st.s = splat<F>(k.sn0);
  st.v = splat<F>(static_cast<float>(s0.v));
  st.delta = splat<F>(static_cast<float>(s0.delta));
}

// Steps t0 .. t0+n-1: advance the pack and request the cache lines each step's reads will need.
template <int W, class F = typename Lanes<W>::F, class I = typename Lanes<W>::I>
inline void stepAhead(const CostVolume::Raw& raw, const CostVolume::Frame& frame, const BicycleStepper<float>& stepper,
                      const KernelSetup& k, const RolloutTerms& terms, const float* const* u, int t0, int n,
                      int horizon, PackState<W>& st, Ahead<W>* ahead) {
  const F zero = splat<F>(0.f);
  F v_des = zero, d_des = zero, v_next = zero, d_next = zero;
  for (int i = 0; i < n; ++i) {
    Ahead<W>& a = ahead[i];
    if (i % 2 == 0) {
      loadControls<W>(u, t0 + i, horizon, v_des, d_des, v_next, d_next);
      a.v_bar = stepPack<W>(stepper, st, v_des, d_des);
    } else {
      a.v_bar = stepPack<W>(stepper, st, v_next, d_next);
    }
    a.x = st.x;
    a.y = st.y;
    // Cost at the rollout's own speed; reversing reads the layer of the same |v|.
    a.index = indexPack<W>(raw, frame, st.x, st.y, vabs<F, I>(st.v));
    prefetchPack<W>(raw, k.col_stride, a.index);
    for (int q = 0; q < terms.checks; ++q) {  // the rest of the footprint: lethal only
      const F d = splat<F>(terms.check_offset[q]);
      lethalIndexPack<W>(raw, frame, st.x + st.c * d, st.y + st.s * d, a.check_nearest[q], a.check_inside[q]);
      for (int p = 0; p < W; ++p) __builtin_prefetch(raw.lethal + a.check_nearest[q][p]);
    }
  }
}

// The reads of the n steps computed ahead, in step order: costs summed over live lanes, lanes that
// hit a lethal cell frozen where they hit it, the waypoint's reach recorded.
template <int W, class F = typename Lanes<W>::F, class I = typename Lanes<W>::I>
inline void readAhead(const CostVolume::Raw& raw, const KernelSetup& k, const RolloutTerms& terms,
                      const Ahead<W>* ahead, int n, PackTotals<W>& acc) {
  for (int i = 0; i < n; ++i) {
    const Ahead<W>& a = ahead[i];
    const F cost = gatherPack<W>(raw, k.col_stride, a.index);
    int lethal = lethalBits<W>(raw, a.index.nearest, a.index.inside);
    for (int q = 0; q < terms.checks; ++q) lethal |= lethalBits<W>(raw, a.check_nearest[q], a.check_inside[q]);
    acc.last_x = a.x;
    acc.last_y = a.y;
    if (acc.live & lethal) {  // freeze those lanes where they hit the obstacle
      const I hit = laneMask<W, I>(acc.live & lethal);
      acc.end_x = hit ? a.x : acc.end_x;
      acc.end_y = hit ? a.y : acc.end_y;
      acc.live &= ~lethal;
      if (!acc.live) return;
    }
    const I live_mask = laneMask<W, I>(acc.live);
    const F step_cost = terms.per_distance ? cost * (vabs<F, I>(a.v_bar) * terms.distance_scale) : cost;
    acc.sum += live_mask ? step_cost : splat<F>(0.f);
    if (terms.has_next) {  // without a next waypoint there is nothing to switch to
      const F gx = a.x - terms.goal_x, gy = a.y - terms.goal_y;
      acc.reach |= live_mask & (gx * gx + gy * gy < k.r2);
    }
  }
}

// Each real rollout's result from its lane: map cost plus the goal term from where it ended (the
// next waypoint's distance when it reached this one), plus the blocked cost.
template <int W, class I = typename Lanes<W>::I>
inline void writePack(const RolloutTerms& terms, PackTotals<W>& acc, int base, int count, RolloutResult* out) {
  const I live_mask = laneMask<W, I>(acc.live);
  acc.end_x = live_mask ? acc.last_x : acc.end_x;
  acc.end_y = live_mask ? acc.last_y : acc.end_y;
  for (int p = 0; p < W && base + p < count; ++p) {
    const float x = acc.end_x[p], y = acc.end_y[p];
    const bool blocked = (acc.live >> p & 1) == 0;
    float to_go;
    if (acc.reach[p]) {
      to_go = std::hypot(x - terms.next_x, y - terms.next_y);
    } else {
      to_go = std::hypot(x - terms.goal_x, y - terms.goal_y);
      if (terms.has_next) to_go += std::hypot(terms.next_x - terms.goal_x, terms.next_y - terms.goal_y);
    }
    out[base + p].blocked = blocked;
    out[base + p].cost = static_cast<double>(terms.map_weight * acc.sum[p] + terms.goal_weight * to_go) +
                         (blocked ? static_cast<double>(terms.blocked_cost) : 0.0);
  }
}

// rolloutCosts at W lanes.
template <int W>
void rolloutCostsLanes(const CostVolume::Raw& raw, const CostVolume::Frame& frame, const BicycleStepper<float>& stepper,
                       const VehicleState& s0, const float* controls, int count, int horizon, const RolloutTerms& terms,
                       RolloutResult* out) {
  // Rollouts are advanced W at a time: a single rollout is one long chain of dependent float
  // operations (latency bound); interleaving independent ones lets the CPU overlap them. Within a
  // pack the steps are computed kAhead at a time ahead of their map reads: the pose chain does not
  // depend on the costs, so the steps' cache lines are requested first and read after, instead of
  // every step waiting for its own. The arithmetic of every step and every read is the same as
  // reading right after each step (rolloutCostsReference), so are the results. Every lane runs the
  // same instructions, and a short last pack repeats its last rollout, so a rollout's cost does not
  // depend on which pack it lands in (thread-count independence).
  typedef typename Lanes<W>::F F;
  typedef typename Lanes<W>::I I;
  const KernelSetup k = kernelSetup(raw, s0, horizon, terms);
  Ahead<W> ahead[kAhead];
  for (int base = 0; base < count; base += W) {
    const float* u[W];
    PackState<W> st;
    startPack<W>(k, s0, controls, base, count, u, st);
    PackTotals<W> acc;
    acc.sum = acc.end_x = acc.end_y = acc.last_x = acc.last_y = splat<F>(0.f);
    acc.reach = I{};
    acc.live = (1 << W) - 1;
    for (int t0 = 0; t0 < horizon && acc.live; t0 += kAhead) {
      const int n = horizon - t0 < kAhead ? horizon - t0 : kAhead;
      stepAhead<W>(raw, frame, stepper, k, terms, u, t0, n, horizon, st, ahead);
      readAhead<W>(raw, k, terms, ahead, n, acc);
    }
    writePack<W>(terms, acc, base, count, out);
  }
}

}  // namespace
}  // namespace hdif

// The 8-lane instantiation (rollout_avx2.cpp, an AVX2 target region), built on x86-64 with GCC;
// rolloutCostsWithLanes calls it only where the CPU has AVX2 (rolloutLanes()).
#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#define HDIF_ROLLOUT_AVX2 1
namespace hdif {
void rolloutCostsAvx2(const CostVolume::Raw& raw, const CostVolume::Frame& frame, const BicycleStepper<float>& stepper,
                      const VehicleState& s0, const float* controls, int count, int horizon, const RolloutTerms& terms,
                      RolloutResult* out);
}  // namespace hdif
#else
#define HDIF_ROLLOUT_AVX2 0
#endif
