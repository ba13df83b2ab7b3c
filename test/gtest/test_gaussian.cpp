// The ziggurat normal sampler: moments, tail probabilities and a Kolmogorov–Smirnov distance
// against the exact normal CDF; per-seed reproducibility.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <vector>

#include "hdif/gaussian.hpp"

namespace hdif {
namespace {

std::vector<float> draw(uint64_t seed, int n) {
  SplitMix64 rng{seed};
  const ZigguratNormal& z = ZigguratNormal::instance();
  std::vector<float> out(n);
  for (float& x : out) x = z.sample(rng);
  return out;
}

TEST(ZigguratNormal, MomentsMatchStandardNormal) {
  const int n = 400000;
  const std::vector<float> x = draw(11, n);
  double m1 = 0, m2 = 0, m3 = 0, m4 = 0;
  for (float v : x) {
    m1 += v;
    m2 += v * v;
    m3 += double(v) * v * v;
    m4 += double(v) * v * v * v;
  }
  m1 /= n;
  m2 /= n;
  m3 /= n;
  m4 /= n;
  // Standard errors: mean 1/sqrt(n) = 0.0016, var sqrt(2/n) = 0.0022, skew sqrt(15/n), kurt sqrt(96/n).
  EXPECT_NEAR(m1, 0.0, 0.008);
  EXPECT_NEAR(m2, 1.0, 0.011);
  EXPECT_NEAR(m3, 0.0, 0.03);
  EXPECT_NEAR(m4, 3.0, 0.08);
}

TEST(ZigguratNormal, TailsAndKolmogorovSmirnov) {
  const int n = 400000;
  std::vector<float> x = draw(12, n);
  // P(|Z| > 3) = 0.0026998; beyond the ziggurat's R = 3.44 the tail routine is exercised too.
  int beyond3 = 0, beyond_r = 0;
  for (float v : x) {
    beyond3 += std::abs(v) > 3.0f;
    beyond_r += std::abs(v) > 3.442619855899f;
  }
  EXPECT_NEAR(beyond3 / double(n), 0.0026998, 0.0005);
  EXPECT_NEAR(beyond_r / double(n), 0.000576, 0.00015);
  std::sort(x.begin(), x.end());
  double d = 0.0;
  for (int i = 0; i < n; ++i) {
    const double cdf = 0.5 * std::erfc(-x[i] / std::sqrt(2.0));
    d = std::max({d, std::abs(cdf - double(i) / n), std::abs(cdf - double(i + 1) / n)});
  }
  // KS critical value at alpha = 0.001 is 1.95 / sqrt(n) = 0.0031.
  EXPECT_LT(d, 1.95 / std::sqrt(double(n)));
}

TEST(ZigguratNormal, SameSeedSameStreamDifferentSeedDifferent) {
  EXPECT_EQ(draw(5, 1000), draw(5, 1000));
  EXPECT_NE(draw(5, 1000), draw(6, 1000));
}

}  // namespace
}  // namespace hdif
