// Motion compensation benchmark: CPU time per cloud for a 64-beam, 1800-azimuth scan (115,200
// points) over 0.1 s, the lidar driving an arc at 5 m/s and 0.5 rad/s with odometry at 100 Hz
// (50 poses from 0.2 s before the stamp to 0.3 s after). Two time layouts: one time per azimuth
// (the 64 points of a firing share it, as Ouster's `t`) and a distinct time per point.
//
//   bench_motion_compensation            the report
//
// The minimum of the thread's CPU time over repeats (the machine is shared: other processes stretch
// the wall time, not the CPU time).
#include <algorithm>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <vector>

#include "hdif/motion_compensation.hpp"

namespace {

double cpuSeconds() {
  timespec ts;
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

std::vector<hdif::SensorPose> odometry() {
  std::vector<hdif::SensorPose> poses;
  const double v = 5.0, w = 0.5;
  for (int k = 0; k <= 50; ++k) {
    hdif::SensorPose p;
    p.t = -0.2 + 0.01 * k;
    const double yaw = w * p.t;
    p.position = {v / w * std::sin(yaw), v / w * (1.0 - std::cos(yaw)), 1.8};
    p.orientation = Eigen::Quaterniond(Eigen::AngleAxisd(yaw, Eigen::Vector3d::UnitZ()));
    poses.push_back(p);
  }
  return poses;
}

}  // namespace

int main() {
  constexpr int kAzimuths = 1800, kBeams = 64;
  std::vector<float> xyz0(3 * kAzimuths * kBeams), per_firing(kAzimuths * kBeams), per_point(kAzimuths * kBeams);
  for (int a = 0; a < kAzimuths; ++a)
    for (int b = 0; b < kBeams; ++b) {
      const int i = a * kBeams + b;
      const double az = a * 2 * M_PI / kAzimuths, el = (-25.0 + b * 40.0 / 63) * M_PI / 180, r = 5.0 + (i % 37);
      xyz0[3 * i] = static_cast<float>(r * std::cos(el) * std::cos(az));
      xyz0[3 * i + 1] = static_cast<float>(r * std::cos(el) * std::sin(az));
      xyz0[3 * i + 2] = static_cast<float>(r * std::sin(el));
      per_firing[i] = static_cast<float>(0.1 * a / kAzimuths);
      per_point[i] = static_cast<float>(0.1 * i / (kAzimuths * kBeams));
    }
  const std::vector<hdif::SensorPose> poses = odometry();
  for (const auto* layout : {&per_firing, &per_point}) {
    double best = 1e9;
    for (int rep = 0; rep < 20; ++rep) {
      std::vector<float> xyz = xyz0;
      const double t0 = cpuSeconds();
      hdif::compensateMotion(poses, 0.0, layout->data(), xyz.data(), layout->size());
      best = std::min(best, cpuSeconds() - t0);
    }
    std::printf("%-22s %6.2f ms CPU min per cloud -> %5.1f M points/s per core\n",
                layout == &per_firing ? "one time per firing" : "one time per point", 1e3 * best,
                layout->size() / best * 1e-6);
  }
  return 0;
}
