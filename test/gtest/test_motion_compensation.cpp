// Motion compensation core: a moving sensor's scan of a straight wall lands back on the wall, an
// uncompensated scan is skewed by v * dt, a sensor at rest is left bit-exact, and bad times and
// poses are handled.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <limits>
#include <random>
#include <stdexcept>
#include <vector>

#include "hdif/motion_compensation.hpp"

namespace hdif {
namespace {

constexpr double kPi = 3.14159265358979323846;

// The sensor moves at a constant velocity `v` (fixed frame) and yaw rate `w` from `p0`, heading `yaw0`.
struct Motion {
  Eigen::Vector3d p0{0, 0, 0.5};
  Eigen::Vector3d v{0, 0, 0};
  double yaw0 = 0.0, w = 0.0;
  // arc: `v` is in the body frame (a vehicle driving a circle: v.x() forward), not the fixed frame.
  bool arc = false;
  Eigen::Isometry3d at(double t) const {
    Eigen::Isometry3d T = Eigen::Isometry3d::Identity();
    const double yaw = yaw0 + w * t;
    T.linear() = Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()).toRotationMatrix();
    if (!arc || w == 0.0) {
      T.translation() = p0 + (arc ? Eigen::Vector3d(T.linear() * v) : v) * t;
    } else {
      // Integral of R(yaw0 + w s) * v over [0, t].
      const double s0 = std::sin(yaw0), c0 = std::cos(yaw0), s1 = std::sin(yaw), c1 = std::cos(yaw);
      const double ix = (s1 - s0) / w, iy = (c0 - c1) / w;  // integrals of cos and sin
      T.translation() = p0 + Eigen::Vector3d(ix * v.x() - iy * v.y(), iy * v.x() + ix * v.y(), v.z() * t);
    }
    return T;
  }
};

// Odometry-like samples of the motion every `dt` over [t0, t1].
std::vector<SensorPose> sample(const Motion& m, double t0, double t1, double dt) {
  std::vector<SensorPose> poses;
  const int steps = static_cast<int>(std::round((t1 - t0) / dt));
  for (int k = 0; k <= steps; ++k) {
    const double t = t0 + k * dt;
    const Eigen::Isometry3d T = m.at(t);
    SensorPose p;
    p.t = t;
    p.position = T.translation();
    p.orientation = Eigen::Quaterniond(T.linear());
    poses.push_back(p);
  }
  return poses;
}

// A wall: the plane n . x = d in the fixed frame.
struct Wall {
  Eigen::Vector3d n{1, 0, 0};
  double d = 10.0;
};

struct Scan {
  std::vector<float> xyz, times;
  std::vector<Eigen::Vector3d> truth;  // each hit in the sensor frame at time 0
};

// A scan of the wall over times in [t_begin, t_end]: point i is fired at its own time along an
// azimuth sweeping the sector facing the wall, and measured in the sensor frame of that instant.
Scan scanWall(const Motion& m, const Wall& wall, double t_begin, double t_end, int n) {
  Scan s;
  const Eigen::Isometry3d T0inv = m.at(0.0).inverse();
  for (int i = 0; i < n; ++i) {
    const double t = t_begin + (t_end - t_begin) * i / (n - 1);
    const Eigen::Isometry3d T = m.at(t);
    // A ray in the sensor frame, turned so it points at the wall (+-40 deg about its normal, some elevation).
    const double az = std::atan2(wall.n.y(), wall.n.x()) - (m.yaw0 + m.w * t) + (-0.7 + 1.4 * i / (n - 1));
    const double el = -0.2 + 0.3 * ((i * 7) % n) / n;
    const Eigen::Vector3d dir_s(std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el));
    const Eigen::Vector3d dir_w = T.linear() * dir_s;
    const double range = (wall.d - wall.n.dot(T.translation())) / wall.n.dot(dir_w);
    const Eigen::Vector3d hit = T.translation() + range * dir_w;
    const Eigen::Vector3d meas = T.inverse() * hit;
    s.xyz.insert(s.xyz.end(),
                 {static_cast<float>(meas.x()), static_cast<float>(meas.y()), static_cast<float>(meas.z())});
    s.times.push_back(static_cast<float>(t));
    s.truth.push_back(T0inv * hit);
  }
  return s;
}

// Distance of a point in the sensor frame at time 0 from the wall.
double wallDistance(const Motion& m, const Wall& wall, const float* p) {
  const Eigen::Vector3d w = m.at(0.0) * Eigen::Vector3d(p[0], p[1], p[2]);
  return std::abs(wall.n.dot(w) - wall.d);
}

TEST(MotionCompensation, ConstantVelocityWallIsStraight) {
  Motion m;
  m.v = {5.0, 0.0, 0.0};  // towards the wall at x = 10
  const Wall wall;
  Scan s = scanWall(m, wall, 0.0, 0.1, 500);
  const std::vector<float> raw = s.xyz;
  // Without compensation each point is off the wall by v * dt: it was measured nearer.
  for (std::size_t i = 0; i < s.times.size(); ++i)
    EXPECT_NEAR(wallDistance(m, wall, &raw[3 * i]), 5.0 * s.times[i], 1e-4) << i;
  EXPECT_NEAR(wallDistance(m, wall, &raw[3 * 499]), 0.5, 1e-4);
  const MotionCompensationStats st =
      compensateMotion(sample(m, -0.05, 0.15, 0.01), 0.0, s.times.data(), s.xyz.data(), s.times.size());
  EXPECT_EQ(st.points, 500u);
  EXPECT_EQ(st.dropped, 0u);
  EXPECT_EQ(st.clamped, 0u);
  EXPECT_FALSE(st.reference_clamped);
  for (std::size_t i = 0; i < s.times.size(); ++i) {
    EXPECT_LT(wallDistance(m, wall, &s.xyz[3 * i]), 1e-4) << i;
    EXPECT_LT((Eigen::Vector3d(s.xyz[3 * i], s.xyz[3 * i + 1], s.xyz[3 * i + 2]) - s.truth[i]).norm(), 1e-4) << i;
  }
}

// Random velocities, yaw rates, headings and walls; the stamp mid-scan (negative and positive times),
// odometry at 50 Hz that starts and ends off the scan's instants.
TEST(MotionCompensation, RandomMotionsLandOnTheWall) {
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 200; ++trial) {
    Motion m;
    m.v = {6.0 * u(rng), 6.0 * u(rng), 0.5 * u(rng)};
    m.w = 1.5 * u(rng);
    m.yaw0 = kPi * u(rng);
    m.p0 = {3.0 * u(rng), 3.0 * u(rng), 0.5 + 0.3 * u(rng)};
    Wall wall;
    const double wall_az = kPi * u(rng);
    wall.n = {std::cos(wall_az), std::sin(wall_az), 0.0};
    wall.d = wall.n.dot(m.p0) + 8.0 + 4.0 * (u(rng) + 1.0);
    Scan s = scanWall(m, wall, -0.05, 0.05, 200);
    const std::vector<float> raw = s.xyz;
    const MotionCompensationStats st =
        compensateMotion(sample(m, -0.0537, 0.0663, 0.02), 0.0, s.times.data(), s.xyz.data(), s.times.size());
    ASSERT_EQ(st.clamped, 0u) << trial;
    double worst = 0.0, raw_last = 0.0;
    for (std::size_t i = 0; i < s.times.size(); ++i) {
      worst = std::max(worst, wallDistance(m, wall, &s.xyz[3 * i]));
      worst = std::max(worst, (Eigen::Vector3d(s.xyz[3 * i], s.xyz[3 * i + 1], s.xyz[3 * i + 2]) - s.truth[i]).norm());
    }
    raw_last = (Eigen::Vector3d(raw[3 * 199], raw[3 * 199 + 1], raw[3 * 199 + 2]) - s.truth[199]).norm();
    EXPECT_LT(worst, 1e-4) << "trial " << trial;
    // Uncompensated, the last point (0.05 s after the stamp) is off (v * dt exactly: next test).
    EXPECT_GT(raw_last, 1e-3) << "trial " << trial;
  }
}

// A vehicle driving arcs (body speed up to 5 m/s, yaw rate up to 1 rad/s), odometry at 100 Hz: the
// position is interpolated along chords, off the arc by at most v * w * dt^2 / 8 = 6e-5 m.
TEST(MotionCompensation, ArcsWithOdometryAt100Hz) {
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 100; ++trial) {
    Motion m;
    m.arc = true;
    m.v = {5.0 * u(rng), 0.3 * u(rng), 0.0};
    m.w = u(rng);
    m.yaw0 = kPi * u(rng);
    Wall wall;
    wall.n = {std::cos(m.yaw0), std::sin(m.yaw0), 0.0};  // ahead
    wall.d = wall.n.dot(m.p0) + 10.0;
    Scan s = scanWall(m, wall, 0.0, 0.1, 200);
    compensateMotion(sample(m, -0.02, 0.12, 0.01), 0.0, s.times.data(), s.xyz.data(), s.times.size());
    for (std::size_t i = 0; i < s.times.size(); ++i) {
      ASSERT_LT(wallDistance(m, wall, &s.xyz[3 * i]), 1e-4) << trial << " " << i;
      ASSERT_LT((Eigen::Vector3d(s.xyz[3 * i], s.xyz[3 * i + 1], s.xyz[3 * i + 2]) - s.truth[i]).norm(), 1e-4)
          << trial << " " << i;
    }
  }
}

// Pure translation: the uncompensated error of every point is exactly v * dt, for random velocities.
TEST(MotionCompensation, UncompensatedSkewIsVelocityTimesDt) {
  std::mt19937 rng(11);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 100; ++trial) {
    Motion m;
    m.v = {8.0 * u(rng), 8.0 * u(rng), 0.0};
    m.yaw0 = kPi * u(rng);
    const Wall wall{Eigen::Vector3d(std::cos(m.yaw0), std::sin(m.yaw0), 0.0), 20.0};
    Scan s = scanWall(m, wall, 0.0, 0.1, 100);
    const std::vector<float> raw = s.xyz;
    compensateMotion(sample(m, -0.01, 0.11, 0.01), 0.0, s.times.data(), s.xyz.data(), s.times.size());
    for (std::size_t i = 0; i < s.times.size(); ++i) {
      const Eigen::Vector3d r(raw[3 * i], raw[3 * i + 1], raw[3 * i + 2]);
      const Eigen::Vector3d c(s.xyz[3 * i], s.xyz[3 * i + 1], s.xyz[3 * i + 2]);
      EXPECT_NEAR((c - r).norm(), m.v.norm() * s.times[i], 1e-4) << trial << " " << i;
      EXPECT_LT((c - s.truth[i]).norm(), 1e-4) << trial << " " << i;
    }
  }
}

// A sensor at rest (any pose, repeated): every point comes back bit for bit.
TEST(MotionCompensation, ZeroMotionIsIdentity) {
  std::mt19937 rng(3);
  std::uniform_real_distribution<double> u(-1.0, 1.0);
  for (int trial = 0; trial < 50; ++trial) {
    SensorPose rest;
    rest.position = {10 * u(rng), 10 * u(rng), u(rng)};
    rest.orientation = Eigen::Quaterniond(u(rng), u(rng), u(rng), u(rng)).normalized();
    std::vector<SensorPose> poses;
    for (int k = 0; k < 12; ++k) {
      rest.t = -0.01 + 0.01 * k;
      poses.push_back(rest);
    }
    std::vector<float> xyz(3 * 300), times(300);
    for (std::size_t i = 0; i < times.size(); ++i) {
      times[i] = static_cast<float>(0.1 * (u(rng) + 1.0) / 2.0);
      for (int k = 0; k < 3; ++k) xyz[3 * i + k] = static_cast<float>(30.0 * u(rng));
    }
    const std::vector<float> before = xyz;
    const MotionCompensationStats st = compensateMotion(poses, 0.0, times.data(), xyz.data(), times.size());
    EXPECT_EQ(st.clamped, 0u);
    EXPECT_EQ(std::memcmp(before.data(), xyz.data(), sizeof(float) * xyz.size()), 0) << trial;
  }
}

TEST(MotionCompensation, BadTimesDroppedOrClamped) {
  Motion m;
  m.v = {4.0, 0.0, 0.0};
  const std::vector<SensorPose> poses = sample(m, 0.0, 0.05, 0.01);  // odometry ends mid-scan
  const float nan = std::numeric_limits<float>::quiet_NaN(), inf = std::numeric_limits<float>::infinity();
  std::vector<float> times = {0.0f, 0.02f, nan, inf, -inf, 0.08f, -0.03f, 0.04f};
  std::vector<float> xyz(3 * times.size(), 1.0f);
  xyz[3 * 1] = nan;  // a point with a bad coordinate is left as it is
  const MotionCompensationStats st = compensateMotion(poses, 0.0, times.data(), xyz.data(), times.size());
  EXPECT_EQ(st.points, 8u);
  EXPECT_EQ(st.dropped, 3u);
  EXPECT_EQ(st.clamped, 2u);  // 0.08 and -0.03
  EXPECT_FALSE(st.reference_clamped);
  for (int i : {2, 3, 4})
    for (int k = 0; k < 3; ++k) EXPECT_TRUE(std::isnan(xyz[3 * i + k])) << i;
  EXPECT_TRUE(std::isnan(xyz[3 * 1]));
  EXPECT_FLOAT_EQ(xyz[3 * 0], 1.0f);                // at the reference: unchanged
  EXPECT_NEAR(xyz[3 * 5], 1.0 + 4.0 * 0.05, 1e-6);  // clamped to the last pose (t = 0.05)
  EXPECT_NEAR(xyz[3 * 6], 1.0, 1e-6);               // clamped to the first pose (the reference)
  EXPECT_NEAR(xyz[3 * 7], 1.0 + 4.0 * 0.04, 1e-6);  // in the span: interpolated
  for (int i : {0, 5, 6, 7}) {
    EXPECT_FLOAT_EQ(xyz[3 * i + 1], 1.0f);
    EXPECT_FLOAT_EQ(xyz[3 * i + 2], 1.0f);
  }
  // A reference time outside the odometry: the nearest pose, flagged.
  std::vector<float> one = {1.0f, 0.0f, 0.0f};
  const float zero = 0.0f;
  EXPECT_TRUE(compensateMotion(poses, 1.0, &zero, one.data(), 1).reference_clamped);
}

TEST(MotionCompensation, BadPosesRejectedBeforeTouchingPoints) {
  Motion m;
  m.v = {1.0, 0.0, 0.0};
  std::vector<float> xyz = {1.0f, 2.0f, 3.0f};
  const float t = 0.01f;
  auto expectThrows = [&](std::vector<SensorPose> poses) {
    std::vector<float> copy = xyz;
    EXPECT_THROW(compensateMotion(poses, 0.0, &t, copy.data(), 1), std::invalid_argument);
    EXPECT_EQ(copy, xyz);
  };
  expectThrows({});
  std::vector<SensorPose> p = sample(m, 0.0, 0.03, 0.01);
  std::swap(p[1], p[2]);  // out of order
  expectThrows(p);
  p = sample(m, 0.0, 0.03, 0.01);
  p[2].t = p[1].t;  // repeated stamp
  expectThrows(p);
  p = sample(m, 0.0, 0.03, 0.01);
  p[1].position.y() = std::numeric_limits<double>::quiet_NaN();
  expectThrows(p);
  p = sample(m, 0.0, 0.03, 0.01);
  p[0].orientation.coeffs().setZero();
  expectThrows(p);
  p = sample(m, 0.0, 0.03, 0.01);
  p[3].t = std::numeric_limits<double>::infinity();
  expectThrows(p);
  std::vector<float> copy = xyz;
  EXPECT_THROW(compensateMotion(sample(m, 0.0, 0.03, 0.01), 0.0, &t, copy.data(), 1, 2), std::invalid_argument);
}

// A scaled quaternion is normalised; slerp between two headings is the heading in between.
TEST(MotionCompensation, InterpolationOfPoses) {
  std::vector<SensorPose> poses(2);
  poses[0].t = 0.0;
  poses[1].t = 1.0;
  poses[1].position = {2.0, -4.0, 1.0};
  poses[0].orientation = Eigen::Quaterniond(Eigen::AngleAxisd(0.2, Eigen::Vector3d::UnitZ()));
  poses[1].orientation = Eigen::Quaterniond(Eigen::AngleAxisd(1.0, Eigen::Vector3d::UnitZ()));
  poses[1].orientation.coeffs() *= 3.0;
  validatePoses(&poses);
  EXPECT_NEAR(poses[1].orientation.norm(), 1.0, 1e-12);
  bool clamped = true;
  const SensorPose mid = interpolatePose(poses, 0.25, &clamped);
  EXPECT_FALSE(clamped);
  EXPECT_NEAR((mid.position - Eigen::Vector3d(0.5, -1.0, 0.25)).norm(), 0.0, 1e-12);
  const Eigen::Quaterniond expected(Eigen::AngleAxisd(0.4, Eigen::Vector3d::UnitZ()));
  EXPECT_NEAR(mid.orientation.angularDistance(expected), 0.0, 1e-9);
  interpolatePose(poses, 1.5, &clamped);
  EXPECT_TRUE(clamped);
  interpolatePose(poses, 1.0, &clamped);
  EXPECT_FALSE(clamped);
}

}  // namespace
}  // namespace hdif
