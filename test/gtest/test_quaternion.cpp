// include/hdif/quaternion.hpp: the same rule as hdif/geometry.py (refuse zero and non-finite,
// normalise the rest, say which).
#include <gtest/gtest.h>

#include <cmath>
#include <hdif/quaternion.hpp>
#include <limits>

namespace {

TEST(Quaternion, ZeroAndNonFiniteAreInvalid) {
  EXPECT_FALSE(hdif::unitQuaternion(0, 0, 0, 0).valid);
  EXPECT_FALSE(hdif::unitQuaternion(0, 0, 0, 1e-7).valid);
  const double nan = std::numeric_limits<double>::quiet_NaN(), inf = std::numeric_limits<double>::infinity();
  EXPECT_FALSE(hdif::unitQuaternion(nan, 0, 0, 1).valid);
  EXPECT_FALSE(hdif::unitQuaternion(0, 0, inf, 1).valid);
  EXPECT_FALSE(hdif::unitQuaternion(1e200, 1e200, 0, 0).valid);  // the norm overflows
}

TEST(Quaternion, NonUnitIsNormalisedToTheSameHeading) {
  const hdif::UnitQuaternion q = hdif::unitQuaternion(0, 0, 0.8, 0.8);
  ASSERT_TRUE(q.valid);
  EXPECT_TRUE(q.normalised);
  EXPECT_NEAR(hdif::yawOfUnit(q) * 180.0 / M_PI, 90.0, 1e-9);
  EXPECT_NEAR(q.x * q.x + q.y * q.y + q.z * q.z + q.w * q.w, 1.0, 1e-12);
  const hdif::UnitQuaternion u = hdif::unitQuaternion(0, 0, std::sqrt(0.5), std::sqrt(0.5));
  ASSERT_TRUE(u.valid);
  EXPECT_FALSE(u.normalised);
  EXPECT_NEAR(hdif::yawOfUnit(u) * 180.0 / M_PI, 90.0, 1e-9);
}

}  // namespace
