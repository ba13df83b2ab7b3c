// Motion compensation of a lidar scan by odometry. A spinning lidar takes ~0.1 s per scan and each
// point is measured in the sensor frame of its own instant; at 5 m/s the last points of a scan are
// 0.5 m off where the cloud's header stamp says they are. Given each point's time (relative to a
// reference time, the cloud's stamp) and the sensor's pose in a frame where the world stands still
// at a set of times, every point is re-expressed in the sensor frame at the reference time:
//   p_ref = T(t_ref)^-1 * T(t_i) * p_i.
// T(t) is interpolated between the two poses around t: position linearly, orientation by slerp
// (the shortest arc; for a constant yaw rate that is exactly the yaw interpolated linearly).
// ROS-free (Eigen only); the nodelet (src/nodelets/colorize_nodelet.cpp) builds the poses from
// nav_msgs/Odometry and the lidar's extrinsic.
#pragma once

#include <Eigen/Geometry>
#include <cstddef>
#include <vector>

namespace hdif {

// The sensor's pose at time `t` (seconds on the same clock as the point times and the reference).
struct SensorPose {
  double t = 0.0;
  Eigen::Vector3d position = Eigen::Vector3d::Zero();
  Eigen::Quaterniond orientation = Eigen::Quaterniond::Identity();
};

struct MotionCompensationStats {
  std::size_t points = 0;
  std::size_t dropped = 0;         // non-finite time: coordinates set to NaN (a consumer drops them)
  std::size_t clamped = 0;         // time outside the poses' span: the nearest end pose was used
  bool reference_clamped = false;  // the reference time itself lay outside the span
};

// Pose at `t`, interpolated; outside [front().t, back().t] the nearest end pose (then *clamped is
// set when given). `poses` must be valid (see validatePoses). Equal neighbouring poses interpolate
// to exactly that pose, so a sensor at rest leaves its points bit-exact.
SensorPose interpolatePose(const std::vector<SensorPose>& poses, double t, bool* clamped = nullptr);

// Throws std::invalid_argument (one line, naming the first bad pose) unless there is at least one
// pose, every time and position is finite, every orientation is a finite quaternion of norm >= 1e-6
// and the times strictly increase. Orientations are normalised in place.
void validatePoses(std::vector<SensorPose>* poses);

// Re-expresses, in place, the `n` points at `xyz` (x, y, z floats, consecutive points `stride`
// floats apart, stride >= 3) measured at `reference_time + times[i]` in the sensor frame at
// `reference_time`. Points with a non-finite time get NaN coordinates and are counted dropped;
// points with non-finite coordinates are left as they are. Validates `poses` (validatePoses; throws
// before touching any point).
MotionCompensationStats compensateMotion(std::vector<SensorPose> poses, double reference_time, const float* times,
                                         float* xyz, std::size_t n, std::size_t stride = 3);

}  // namespace hdif
