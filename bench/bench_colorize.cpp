// Colourising benchmark: points per second on one core for a 64-beam, 360 deg scan (1800 azimuths,
// ~110 k points on ground and a few boxes) against two 640 x 480 cameras (front and back, 90 deg),
// occlusion on, with the default flat footprints and with sloped ones; and the plain reference
// (colorizeNaive) on the same input, in the same process.
//
//   bench_colorize            the report
//
// Timings are the minimum over repeats (least disturbed: this machine is shared) and the median of
// wall time, and the minimum of the thread's CPU time (what the points per second per core are
// taken from: other processes on a loaded machine stretch the wall time, not the CPU time).
//
// Build: g++ -O2 -std=c++17 -I include -I /usr/include/eigen3 src/core/colorize.cpp bench/bench_colorize.cpp
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <ctime>
#include <vector>

#include "hdif/colorize.hpp"

namespace {

using Clock = std::chrono::steady_clock;

// Ray-cast a scan over flat ground with boxes (1 m cubes) around the sensor at 1.8 m.
std::vector<float> makeScan() {
  struct Box {
    float x, y, half;
  };
  const std::vector<Box> boxes{{6, 1, 0.5f}, {9, -3, 0.5f}, {-7, 2, 0.5f}, {4, -6, 0.5f}, {-5, -5, 0.5f}};
  std::vector<float> xyz;
  for (int a = 0; a < 1800; ++a)
    for (int b = 0; b < 64; ++b) {
      const double az = a * 2 * M_PI / 1800, el = (-25.0 + b * 40.0 / 63) * M_PI / 180;
      const double dx = std::cos(el) * std::cos(az), dy = std::cos(el) * std::sin(az), dz = std::sin(el);
      double best = 60.0;
      if (dz < -1e-3) best = std::min(best, 1.8 / -dz);
      for (const Box& bx : boxes) {  // slab test against the box [x +- h] x [y +- h] x [0, 2h]
        double t0 = 0, t1 = best;
        const double o[3] = {0, 0, 1.8}, d[3] = {dx, dy, dz};
        const double lo[3] = {bx.x - bx.half, bx.y - bx.half, 0}, hi[3] = {bx.x + bx.half, bx.y + bx.half, 2 * bx.half};
        bool hit = true;
        for (int k = 0; k < 3 && hit; ++k) {
          if (std::abs(d[k]) < 1e-12) {
            hit = o[k] >= lo[k] && o[k] <= hi[k];
            continue;
          }
          double ta = (lo[k] - o[k]) / d[k], tb = (hi[k] - o[k]) / d[k];
          if (ta > tb) std::swap(ta, tb);
          t0 = std::max(t0, ta);
          t1 = std::min(t1, tb);
          hit = t0 <= t1;
        }
        if (hit) best = std::min(best, t0);
      }
      if (best >= 60.0) continue;
      xyz.insert(xyz.end(),
                 {static_cast<float>(best * dx), static_cast<float>(best * dy), static_cast<float>(1.8 + best * dz)});
    }
  return xyz;
}

// Optical frame of a camera at height h looking along yaw (cloud frame x forward, z up).
Eigen::Isometry3f camera(float h, float yaw) {
  Eigen::Matrix3f R;
  R << 0, -1, 0, 0, 0, -1, 1, 0, 0;
  Eigen::Isometry3f T = Eigen::Isometry3f::Identity();
  T.linear() = R * Eigen::AngleAxisf(-yaw, Eigen::Vector3f::UnitZ()).toRotationMatrix();
  T.translation() = -(T.linear() * Eigen::Vector3f(0, 0, h));
  return T;
}

double threadCpuSeconds() {
  timespec ts{};
  clock_gettime(CLOCK_THREAD_CPUTIME_ID, &ts);
  return ts.tv_sec + 1e-9 * ts.tv_nsec;
}

struct Timing {
  std::vector<double> wall;  // sorted
  double cpu_min = 0;
};

template <class F>
Timing timeIt(F f, int repeats) {
  Timing t;
  t.cpu_min = 1e30;
  for (int i = 0; i < repeats; ++i) {
    const double c0 = threadCpuSeconds();
    const auto t0 = Clock::now();
    f();
    t.wall.push_back(std::chrono::duration<double>(Clock::now() - t0).count());
    t.cpu_min = std::min(t.cpu_min, threadCpuSeconds() - c0);
  }
  std::sort(t.wall.begin(), t.wall.end());
  return t;
}

}  // namespace

int main() {
  const std::vector<float> xyz = makeScan();
  const std::size_t n = xyz.size() / 3;
  const hdif::PinholeCamera cam(640, 480, 320, 320, 320, 240, {-0.05, 0.01, 0, 0, 0});
  std::vector<std::uint8_t> image(640 * 480 * 3);
  for (std::size_t i = 0; i < image.size(); ++i) image[i] = static_cast<std::uint8_t>(i * 7 % 251);
  const hdif::RgbImageView view{image.data(), 640, 480, 640 * 3};
  const std::vector<hdif::CameraFrame> frames{{cam, camera(1.75f, 0.0f), view},
                                              {cam, camera(1.75f, static_cast<float>(M_PI)), view}};
  std::vector<std::uint8_t> rgb(3 * n);
  std::vector<hdif::PointColour> state(n);
  hdif::Colorizer col;
  hdif::ColorizeStats st;
  const auto fast = timeIt([&] { st = col.colorize(xyz.data(), n, 3, frames, rgb.data(), state.data()); }, 30);
  const auto naive =
      timeIt([&] { hdif::colorizeNaive(col.config(), xyz.data(), n, 3, frames, rgb.data(), state.data()); }, 5);
  hdif::ColorizeConfig sloped_config;
  sloped_config.splat = hdif::OcclusionSplat::kSloped;
  hdif::Colorizer sloped(sloped_config);
  hdif::ColorizeStats st_sloped;
  const auto fast_sloped =
      timeIt([&] { st_sloped = sloped.colorize(xyz.data(), n, 3, frames, rgb.data(), state.data()); }, 30);
  const double pps = n / fast.cpu_min, pps_naive = n / naive.cpu_min, pps_sloped = n / fast_sloped.cpu_min;
  std::printf("cloud: %zu points, 2 cameras 640x480; coloured %zu, occluded %zu, out of view %zu\n", n, st.coloured,
              st.occluded, st.out_of_view);
  const auto line = [&](const char* name, const Timing& t, double p) {
    std::printf("%-18s %6.2f ms wall min, %6.2f ms median, %6.2f ms CPU min -> %5.2f M points/s per core (%s)\n", name,
                1e3 * t.wall.front(), 1e3 * t.wall[t.wall.size() / 2], 1e3 * t.cpu_min, p / 1e6,
                p >= 2e6 ? "target 2 M met" : "target 2 M NOT met");
  };
  line("colorize (flat):", fast, pps);
  line("naive reference:", naive, pps_naive);
  line("sloped footprints:", fast_sloped, pps_sloped);
  std::printf("flat: %.1fx the reference; sloped: %.2fx the flat path's CPU time (coloured %zu, occluded %zu)\n",
              pps / pps_naive, fast_sloped.cpu_min / fast.cpu_min, st_sloped.coloured, st_sloped.occluded);
  return 0;
}
