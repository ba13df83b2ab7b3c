#include "hdif/motion_compensation.hpp"

#include <algorithm>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <string>

namespace hdif {

namespace {

bool samePose(const SensorPose& a, const SensorPose& b) {
  return a.position == b.position && a.orientation.coeffs() == b.orientation.coeffs();
}

}  // namespace

void validatePoses(std::vector<SensorPose>* poses) {
  if (poses->empty()) throw std::invalid_argument("motion compensation: no poses");
  for (std::size_t k = 0; k < poses->size(); ++k) {
    SensorPose& p = (*poses)[k];
    const std::string which = "motion compensation: pose " + std::to_string(k) + " ";
    if (!std::isfinite(p.t)) throw std::invalid_argument(which + "has a non-finite time");
    if (!p.position.allFinite()) throw std::invalid_argument(which + "has a non-finite position");
    const double norm = p.orientation.norm();
    if (!p.orientation.coeffs().allFinite() || !(norm >= 1e-6))
      throw std::invalid_argument(which + "has a non-finite or zero quaternion");
    // Already unit (as odometry usually is): left untouched, so equal poses stay bit-equal.
    if (norm != 1.0) p.orientation.coeffs() /= norm;
    if (k > 0 && !(p.t > (*poses)[k - 1].t))
      throw std::invalid_argument(which + "is not later than the one before (times must strictly increase)");
  }
}

SensorPose interpolatePose(const std::vector<SensorPose>& poses, double t, bool* clamped) {
  if (clamped) *clamped = false;
  if (t <= poses.front().t || t >= poses.back().t) {
    const bool before = t <= poses.front().t;
    const SensorPose& end = before ? poses.front() : poses.back();
    if (clamped) *clamped = t != end.t;
    SensorPose p = end;
    p.t = t;
    return p;
  }
  // First pose later than t: 1 <= hi < size, since front().t < t < back().t.
  const auto it =
      std::upper_bound(poses.begin(), poses.end(), t, [](double value, const SensorPose& p) { return value < p.t; });
  const SensorPose& b = *it;
  const SensorPose& a = *(it - 1);
  SensorPose p;
  p.t = t;
  if (samePose(a, b)) {
    p.position = a.position;
    p.orientation = a.orientation;
    return p;
  }
  const double s = (t - a.t) / (b.t - a.t);
  p.position = a.position + s * (b.position - a.position);
  p.orientation =
      a.orientation.coeffs() == b.orientation.coeffs() ? a.orientation : a.orientation.slerp(s, b.orientation);
  return p;
}

MotionCompensationStats compensateMotion(std::vector<SensorPose> poses, double reference_time, const float* times,
                                         float* xyz, std::size_t n, std::size_t stride) {
  if (stride < 3) throw std::invalid_argument("motion compensation: stride must be at least 3");
  validatePoses(&poses);
  MotionCompensationStats st;
  st.points = n;
  bool ref_clamped = false;
  const SensorPose ref = interpolatePose(poses, reference_time, &ref_clamped);
  st.reference_clamped = ref_clamped;
  const Eigen::Quaterniond ref_inverse = ref.orientation.conjugate();
  constexpr float kNaN = std::numeric_limits<float>::quiet_NaN();

  // Points of one firing (a lidar column) share a time: the relative transform is reused.
  double last_time = std::numeric_limits<double>::quiet_NaN();
  bool last_clamped = false, last_identity = true;
  Eigen::Matrix3d R = Eigen::Matrix3d::Identity();
  Eigen::Vector3d tr = Eigen::Vector3d::Zero();
  for (std::size_t i = 0; i < n; ++i) {
    float* p = xyz + i * stride;
    const float dt = times[i];
    if (!std::isfinite(dt)) {
      p[0] = p[1] = p[2] = kNaN;
      ++st.dropped;
      continue;
    }
    const double t = reference_time + static_cast<double>(dt);
    if (!(t == last_time)) {
      const SensorPose at = interpolatePose(poses, t, &last_clamped);
      last_time = t;
      // No motion between the two instants: the point stays exactly as measured.
      last_identity = samePose(at, ref);
      if (!last_identity) {
        R = (ref_inverse * at.orientation).toRotationMatrix();
        tr = ref_inverse * (at.position - ref.position);
      }
    }
    if (last_clamped) ++st.clamped;
    if (last_identity) continue;
    const Eigen::Vector3d q = R * Eigen::Vector3d(p[0], p[1], p[2]) + tr;
    p[0] = static_cast<float>(q.x());
    p[1] = static_cast<float>(q.y());
    p[2] = static_cast<float>(q.z());
  }
  return st;
}

}  // namespace hdif
