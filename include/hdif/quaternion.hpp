// Quaternions from messages, the one rule every node keeps (the Python side is hdif/geometry.py):
// all four components finite and a norm of at least kQuaternionMinNorm, then divided by the norm.
// A zero quaternion (an uninitialised message) is no rotation, and a scaled one read by the
// unit-norm formulas gives another heading (0, 0, 0.8, 0.8) reads 126.9 degrees instead of 90.
#pragma once

#include <cmath>

namespace hdif {

constexpr double kQuaternionMinNorm = 1e-6;
constexpr double kQuaternionUnitTolerance = 1e-6;  // |norm - 1| beyond this counts as normalised

struct UnitQuaternion {
  double x = 0.0, y = 0.0, z = 0.0, w = 1.0;
  bool valid = false;       // false: non-finite or below kQuaternionMinNorm (x..w then identity)
  bool normalised = false;  // the input was off unit norm
};

inline UnitQuaternion unitQuaternion(double x, double y, double z, double w) {
  UnitQuaternion q;
  if (!std::isfinite(x) || !std::isfinite(y) || !std::isfinite(z) || !std::isfinite(w)) return q;
  const double n = std::sqrt(x * x + y * y + z * z + w * w);
  if (!std::isfinite(n) || !(n >= kQuaternionMinNorm)) return q;
  q.x = x / n;
  q.y = y / n;
  q.z = z / n;
  q.w = w / n;
  q.valid = true;
  q.normalised = std::abs(n - 1.0) > kQuaternionUnitTolerance;
  return q;
}

// Heading of a valid unit quaternion.
inline double yawOfUnit(const UnitQuaternion& q) {
  return std::atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z));
}

}  // namespace hdif
