// Savitzky–Golay smoothing: polynomials up to the order pass unchanged (centre and ends),
// noise is reduced, history is read and not written, bad arguments throw.
#include <gtest/gtest.h>

#include <cmath>
#include <random>
#include <stdexcept>
#include <vector>

#include "hdif/savitzky_golay.hpp"

namespace hdif {
namespace {

TEST(SavitzkyGolay, PreservesPolynomialsUpToOrder) {
  const SavitzkyGolay sg(4, 3);
  const int n = 30;
  std::vector<float> x(2 * n), out(2 * n, -99.f);
  for (int j = 0; j < n; ++j) {
    const float t = 0.1f * j;
    x[2 * j] = 1.0f + 2.0f * t - 0.5f * t * t + 0.1f * t * t * t;
    x[2 * j + 1] = -t;
  }
  sg.apply(x.data(), out.data(), n, 4, 2);
  sg.apply(x.data() + 1, out.data() + 1, n, 4, 2);
  for (int j = 4; j < n; ++j) {
    EXPECT_NEAR(out[2 * j], x[2 * j], 2e-5f) << j;
    EXPECT_NEAR(out[2 * j + 1], x[2 * j + 1], 2e-5f) << j;
  }
  for (int j = 0; j < 4; ++j) EXPECT_EQ(out[2 * j], -99.f);  // history not written
}

TEST(SavitzkyGolay, ReducesWhiteNoise) {
  const SavitzkyGolay sg(4, 2);
  std::mt19937 rng(3);
  std::normal_distribution<float> nd(0.f, 1.f);
  const int n = 2000;
  std::vector<float> x(n), out(n);
  for (float& v : x) v = nd(rng);
  sg.apply(x.data(), out.data(), n, 0, 1);
  double var = 0.0;
  for (int j = 100; j < n - 100; ++j) var += out[j] * out[j];
  var /= (n - 200);
  EXPECT_LT(var, 0.5);  // a 9-point quadratic SG passes ~0.26 of white-noise power
  EXPECT_GT(var, 0.1);
}

TEST(SavitzkyGolay, ZeroHalfWindowIsIdentity) {
  const SavitzkyGolay sg(0, 0);
  std::vector<float> x{1, 2, 5}, out(3);
  sg.apply(x.data(), out.data(), 3, 0, 1);
  EXPECT_EQ(out, x);
}

TEST(SavitzkyGolay, RejectsBadArguments) {
  EXPECT_THROW(SavitzkyGolay(-1, 2), std::invalid_argument);
  EXPECT_THROW(SavitzkyGolay(2, 5), std::invalid_argument);
  EXPECT_THROW(SavitzkyGolay(2, -1), std::invalid_argument);
  EXPECT_NO_THROW(SavitzkyGolay(2, 4));
}

}  // namespace
}  // namespace hdif
