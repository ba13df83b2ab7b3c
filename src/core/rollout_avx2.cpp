// rolloutCosts at 8 lanes for CPUs with AVX2, chosen at run time (rolloutLanes()), so the shipped
// build stays portable (no -march): only the code below the target pragma is built for AVX2, and
// it is all internal to this file. Everything included before the pragma keeps the default target,
// so no inline function of a shared header is ever emitted here with AVX2 instructions. AVX2
// does not enable FMA: every operation rounds as in the 4-lane build, so the results are equal.
#include <immintrin.h>

#include <cmath>
#include <cstddef>
#include <cstdint>
#include <cstring>

#include "hdif/bicycle.hpp"
#include "hdif/cost_volume.hpp"
#include "hdif/mppi.hpp"

#if defined(__x86_64__) && defined(__GNUC__) && !defined(__clang__)
#pragma GCC push_options
#pragma GCC target("avx2")

#define HDIF_KERNEL_AVX2 1
#include "rollout_kernel.hpp"

namespace hdif {

void rolloutCostsAvx2(const CostVolume::Raw& raw, const CostVolume::Frame& frame, const BicycleStepper<float>& stepper,
                      const VehicleState& s0, const float* controls, int count, int horizon, const RolloutTerms& terms,
                      RolloutResult* out) {
  rolloutCostsLanes<8>(raw, frame, stepper, s0, controls, count, horizon, terms, out);
}

}  // namespace hdif

#pragma GCC pop_options
#endif
