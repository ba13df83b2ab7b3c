// MPPI benchmark: ns per sample-step of the rollout kernel (bilinear lookup at the rollout's own
// speed + bicycle model), and full solves of K x T on 1 and 2 threads, on a realistic local map
// (600 x 600 at 0.02 m, four speed layers, lethal obstacles).
//
//   bench_mppi                      the report (kernel ns/sample-step, 2048 x 50 on 1 and 2 threads)
//   bench_mppi --kernel [options]   only the kernel against the one it replaced, alternating
//                                   (--rounds R, default 10), thread CPU and wall ns/sample-step
//   bench_mppi --solve [options]    one configuration, one line
//                                   "ms_per_solve_min=<x> ms_per_solve_median=<y>", for
//                                   bench_mppi_vs_pytorch.py
//   bench_mppi --dump-map DIR       writes the benchmark's cost volume (meta.json, volume.f32,
//                                   lethal.u8) so another implementation can solve the same problem
// options: --samples K --horizon T --dt S --threads N --iters I --speed V (target speed)
//          --footprint-front F (lethal also checked up to F m ahead of the rear axle; default 0)
//
// Timings are reported as the minimum (least disturbed: this machine is shared) and the median; the
// kernel lines by the thread's CPU time (CLOCK_THREAD_CPUTIME_ID), which leaves out time other
// processes held the core.
//
// Build: g++ -O2 -std=c++17 -I include -I /usr/include/eigen3 src/core/*.cpp bench/bench_mppi.cpp -pthread
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <ctime>
#include <limits>
#include <random>
#include <string>
#include <vector>

#include "hdif/cost_volume.hpp"
#include "hdif/fusion.hpp"
#include "hdif/lethal.hpp"
#include "hdif/mppi.hpp"

namespace {

using Clock = std::chrono::steady_clock;

struct Options {
  bool solve_only = false;
  bool kernel_only = false;  // only the kernel against its reference
  int rounds = 10;           // alternating rounds of that comparison
  std::string dump_dir;
  int samples = 2048, horizon = 50, threads = 1, iters = 30;
  double dt = 0.1, speed = 3.5, footprint_front = 0.0;
  bool per_distance = false;  // map cost per metre (MapCost::kPerDistance) instead of per step
};

// Smooth pseudo-terrain cost in [0, 1] that grows with speed, plus lethal rocks, in the layout
// the costmap node publishes: map centred 4 m ahead of the robot (robot frame -2..10 m x -6..6 m).
hdif::Grid makeFusedMap() {
  hdif::GridGeometry g;
  g.resolution = 0.02;
  g.rows = 600;
  g.cols = 600;
  g.center = {4.0, 0.0};
  g.frame_id = "odom";
  hdif::Grid learned(g);
  const std::vector<double> speeds{1.0, 3.0, 5.0, 7.0};
  hdif::Grid::Layer base(g.rows, g.cols);
  for (int c = 0; c < g.cols; ++c)
    for (int r = 0; r < g.rows; ++r) {
      const Eigen::Vector2d p = learned.position(r, c);
      base(r, c) = static_cast<float>(0.5 + 0.25 * std::sin(0.9 * p.x()) * std::cos(0.7 * p.y()) +
                                      0.2 * std::sin(3.1 * p.x() + 1.3 * p.y()));
    }
  for (double v : speeds) {
    char name[32];
    std::snprintf(name, sizeof(name), "cost_v%.1f", v);
    learned.add(name, (base.array() * static_cast<float>(0.4 + 0.1 * v)).matrix().eval());
  }
  // Local map with a few rocks 0.8 m tall; everything else flat ground.
  hdif::Grid local(g);
  local.add("height_min", 0.0f);
  hdif::Grid::Layer& hmax = local.add("height_max", 0.05f);
  std::mt19937 rng(7);
  std::uniform_real_distribution<double> ux(1.0, 10.0), uy(-5.0, 5.0);
  for (int i = 0; i < 12; ++i) {
    const double cx = ux(rng), cy = uy(rng);
    if (std::abs(cy) < 1.0) continue;  // keep a path open straight ahead
    for (int c = 0; c < g.cols; ++c)
      for (int r = 0; r < g.rows; ++r) {
        const Eigen::Vector2d p = local.position(r, c);
        if ((p - Eigen::Vector2d(cx, cy)).norm() < 0.3) hmax(r, c) = 0.8f;
      }
  }
  hdif::LethalConfig lc;
  const hdif::Grid::Layer lethal = hdif::lethalLayer(local, lc);
  hdif::FusionConfig fc;
  return hdif::fuseCostmaps(g, &learned, &lethal, nullptr, fc);
}

hdif::MppiConfig makeConfig(const Options& o) {
  hdif::MppiConfig c;
  c.samples = o.samples;
  c.horizon = o.horizon;
  c.dt = o.dt;
  c.threads = o.threads;
  c.vehicle.v_max = c.vehicle.v_des_max = o.speed;
  c.smoothing_half_window = std::min(4, o.horizon - 1);
  c.footprint_front = o.footprint_front;
  return c;
}

struct Timing {
  double min_ms, median_ms;
};

// ms per solve over `iters` solves (after 3 warm-up solves), stamps advancing by dt.
Timing timeSolves(const Options& o, const std::shared_ptr<const hdif::CostVolume>& volume, double* inside_fraction) {
  hdif::Mppi mppi(makeConfig(o));
  mppi.setCostVolume(volume);
  mppi.setGoal({40.0, 0.0});
  hdif::VehicleState s;
  s.v = 0.8 * o.speed;
  std::vector<double> ms;
  for (int i = 0; i < o.iters + 3; ++i) {
    const auto t0 = Clock::now();
    const hdif::MppiResult r = mppi.solve(s, i * o.dt);
    const auto t1 = Clock::now();
    if (r.stop) {
      std::fprintf(stderr, "bench: solve stopped: %s\n", hdif::toString(r.status));
      std::exit(1);
    }
    if (i >= 3) ms.push_back(std::chrono::duration<double, std::milli>(t1 - t0).count());
  }
  if (inside_fraction) {
    // Fraction of rollout points inside the map, for reading the numbers honestly.
    long inside = 0, total = 0;
    for (int k = 0; k < o.samples; k += 16) {
      for (const hdif::VehicleState& p : mppi.sampleRollout(k, s)) {
        ++total;
        inside += volume->geometry().rows > 0 &&
                  std::abs(p.x - volume->geometry().center.x()) < 0.5 * volume->geometry().lengthX() &&
                  std::abs(p.y - volume->geometry().center.y()) < 0.5 * volume->geometry().lengthY();
      }
    }
    *inside_fraction = double(inside) / double(total);
  }
  std::sort(ms.begin(), ms.end());
  return Timing{ms.front(), ms[ms.size() / 2]};
}

void dumpMap(const hdif::CostVolume& volume, const std::string& dir) {
  const hdif::CostVolume::Raw raw = volume.raw();
  const hdif::GridGeometry& g = volume.geometry();
  const size_t cells = static_cast<size_t>(raw.rows) * raw.cols;
  FILE* f = std::fopen((dir + "/volume.f32").c_str(), "wb");
  FILE* l = std::fopen((dir + "/lethal.u8").c_str(), "wb");
  FILE* m = std::fopen((dir + "/meta.json").c_str(), "w");
  if (!f || !l || !m) {
    std::fprintf(stderr, "bench_mppi: cannot write to %s\n", dir.c_str());
    std::exit(1);
  }
  std::fwrite(raw.data, sizeof(float), cells * raw.nspeeds, f);
  std::fwrite(raw.lethal, 1, cells, l);
  std::fprintf(m,
               "{\"rows\": %d, \"cols\": %d, \"nspeeds\": %d, \"resolution\": %.17g, "
               "\"center\": [%.17g, %.17g], \"unknown\": %.9g, \"speeds\": [",
               raw.rows, raw.cols, raw.nspeeds, g.resolution, g.center.x(), g.center.y(), raw.unknown);
  for (int s = 0; s < raw.nspeeds; ++s) std::fprintf(m, "%s%.9g", s ? ", " : "", raw.knots[s]);
  std::fprintf(m, "], \"layout\": \"(col * rows + row) * nspeeds + speed\"}\n");
  std::fclose(f);
  std::fclose(l);
  std::fclose(m);
}

// Wall and thread CPU time of one call. The machine is shared: the thread's CPU time leaves out
// the time other processes held the core, which the wall time includes.
struct Stopwatch {
  Clock::time_point wall;
  timespec cpu;
  static timespec cpuNow() {
    timespec t;
    clock_gettime(CLOCK_THREAD_CPUTIME_ID, &t);
    return t;
  }
  Stopwatch() : wall(Clock::now()), cpu(cpuNow()) {}
  double wallNs() const { return std::chrono::duration<double, std::nano>(Clock::now() - wall).count(); }
  double cpuNs() const {
    const timespec t = cpuNow();
    return double(t.tv_sec - cpu.tv_sec) * 1e9 + double(t.tv_nsec - cpu.tv_nsec);
  }
};

// ns per sample-step, least disturbed of the repetitions, by both clocks.
struct KernelTiming {
  double wall_ns = 1e30, cpu_ns = 1e30;
};

using Kernel = void (*)(const hdif::CostVolume&, const hdif::CostVolume::Frame&, const hdif::BicycleStepper<float>&,
                        const hdif::VehicleState&, const float*, int, int, const hdif::RolloutTerms&,
                        hdif::RolloutResult*);

// ns per sample-step of `kernel` (rolloutCosts, the hot loop, unless told otherwise) alone on
// fixed, pre-clamped random controls; the results of the last repetition in `results` if given.
KernelTiming kernelNs(const Options& o, const hdif::CostVolume& volume, Kernel kernel = hdif::rolloutCosts,
                      std::vector<hdif::RolloutResult>* results_out = nullptr, int reps = 7) {
  const hdif::MppiConfig cfg = makeConfig(o);
  const hdif::BicycleStepper<float> stepper(cfg.vehicle, cfg.dt);
  const int K = o.samples, T = o.horizon;
  std::vector<float> controls(static_cast<size_t>(K) * T * 2);
  std::mt19937 rng(3);
  std::normal_distribution<float> nv(0.8f * o.speed, 0.5f), nd(0.0f, 0.15f);
  for (size_t i = 0; i < controls.size(); i += 2) {
    float v = nv(rng), d = nd(rng);
    stepper.clampControl(v, d);
    controls[i] = v;
    controls[i + 1] = d;
  }
  hdif::VehicleState s;
  s.v = 0.8 * o.speed;
  const hdif::CostVolume::Frame frame = volume.frameAt(0.0, 0.0);
  double sink = 0.0;
  std::vector<hdif::RolloutResult> results(K);
  hdif::RolloutTerms terms;
  terms.goal_x = 40.f;
  terms.goal_weight = static_cast<float>(cfg.goal_weight);
  hdif::footprintChecks(cfg.footprint_front, &terms);
  terms.per_distance = o.per_distance;
  terms.distance_scale = o.per_distance ? static_cast<float>(1.0 / o.speed) : 1.f;
  KernelTiming best;
  const double steps = double(K) * T;
  for (int rep = 0; rep < reps; ++rep) {
    const Stopwatch watch;
    kernel(volume, frame, stepper, s, controls.data(), K, T, terms, results.data());
    const double cpu = watch.cpuNs(), wall = watch.wallNs();
    sink += results[K / 2].cost;
    best.wall_ns = std::min(best.wall_ns, wall / steps);
    best.cpu_ns = std::min(best.cpu_ns, cpu / steps);
  }
  if (sink == 12345.678) std::printf("%f\n", sink);  // keep the work observable
  if (results_out) *results_out = results;
  return best;
}

// rolloutCosts held at 4 lanes (what a CPU without AVX2 runs).
void rolloutCosts4(const hdif::CostVolume& volume, const hdif::CostVolume::Frame& frame,
                   const hdif::BicycleStepper<float>& stepper, const hdif::VehicleState& s0, const float* controls,
                   int count, int horizon, const hdif::RolloutTerms& terms, hdif::RolloutResult* out) {
  hdif::rolloutCostsWithLanes(4, volume, frame, stepper, s0, controls, count, horizon, terms, out);
}

// The kernel against the one it replaced (rolloutCostsReference), alternating in one run so both
// see the same load: per round each runs `reps` times; per kernel the best and the median round.
void benchKernelAgainstReference(const Options& o, const hdif::CostVolume& volume, int rounds) {
  std::vector<double> ref_cpu, new_cpu, ref_wall, new_wall, four_cpu;
  bool identical = true;
  const auto same = [](const std::vector<hdif::RolloutResult>& a, const std::vector<hdif::RolloutResult>& b) {
    for (size_t k = 0; k < a.size(); ++k)
      if (a[k].cost != b[k].cost || a[k].blocked != b[k].blocked) return false;
    return true;
  };
  for (int round = 0; round < rounds; ++round) {
    std::vector<hdif::RolloutResult> a, b, c;
    const KernelTiming r = kernelNs(o, volume, hdif::rolloutCostsReference, &a, 5);
    const KernelTiming n = kernelNs(o, volume, hdif::rolloutCosts, &b, 5);
    const KernelTiming f = kernelNs(o, volume, rolloutCosts4, &c, 5);
    identical = identical && same(a, b) && same(a, c);
    ref_cpu.push_back(r.cpu_ns);
    new_cpu.push_back(n.cpu_ns);
    ref_wall.push_back(r.wall_ns);
    new_wall.push_back(n.wall_ns);
    four_cpu.push_back(f.cpu_ns);
  }
  const auto minOf = [](std::vector<double> v) { return *std::min_element(v.begin(), v.end()); };
  const auto medianOf = [](std::vector<double> v) {
    std::sort(v.begin(), v.end());
    return v[v.size() / 2];
  };
  std::printf(
      "kernel vs reference, dt=%.2f, footprint_front %.1f m, %d alternating rounds: thread CPU ns/sample-step "
      "reference %.2f (median %.2f), kernel %.2f (median %.2f), %.2fx (medians %.2fx); wall reference %.2f "
      "(median %.2f), kernel %.2f (median %.2f), %.2fx; kernel at 4 lanes (no AVX2) thread CPU %.2f (median %.2f); "
      "%d lanes here; results identical: %s\n",
      o.dt, o.footprint_front, rounds, minOf(ref_cpu), medianOf(ref_cpu), minOf(new_cpu), medianOf(new_cpu),
      minOf(ref_cpu) / minOf(new_cpu), medianOf(ref_cpu) / medianOf(new_cpu), minOf(ref_wall), medianOf(ref_wall),
      minOf(new_wall), medianOf(new_wall), minOf(ref_wall) / minOf(new_wall), minOf(four_cpu), medianOf(four_cpu),
      hdif::rolloutLanes(), identical ? "yes" : "NO");
}

// Fills o from the command line; false (after a one-line error) on an unknown argument.
bool parseOptions(int argc, char** argv, Options* o) {
  for (int i = 1; i < argc; ++i) {
    const std::string a = argv[i];
    auto next = [&]() -> const char* {
      if (i + 1 >= argc) {
        std::fprintf(stderr, "bench_mppi: %s needs a value\n", a.c_str());
        std::exit(2);
      }
      return argv[++i];
    };
    if (a == "--solve")
      o->solve_only = true;
    else if (a == "--kernel")
      o->kernel_only = true;
    else if (a == "--rounds")
      o->rounds = std::atoi(next());
    else if (a == "--dump-map")
      o->dump_dir = next();
    else if (a == "--samples")
      o->samples = std::atoi(next());
    else if (a == "--horizon")
      o->horizon = std::atoi(next());
    else if (a == "--threads")
      o->threads = std::atoi(next());
    else if (a == "--iters")
      o->iters = std::atoi(next());
    else if (a == "--dt")
      o->dt = std::atof(next());
    else if (a == "--speed")
      o->speed = std::atof(next());
    else if (a == "--footprint-front")
      o->footprint_front = std::atof(next());
    else {
      std::fprintf(stderr, "bench_mppi: unknown argument '%s'\n", a.c_str());
      return false;
    }
  }
  if (o->iters < 1) o->iters = 1;
  if (o->rounds < 1) o->rounds = 1;
  return true;
}

// Per-costmap work (not per solve): lethal layer, fusion, volume build.
void benchPerCostmap(const hdif::Grid& fused, const hdif::Grid& local) {
  hdif::Grid learned(fused.geometry());
  for (const char* n : {"cost_v1.0", "cost_v3.0", "cost_v5.0", "cost_v7.0"}) learned.add(n, 0.3f);
  double lethal_ms = 1e30, fuse_ms = 1e30, volume_ms = 1e30;
  for (int rep = 0; rep < 5; ++rep) {
    const auto t0 = Clock::now();
    const hdif::Grid::Layer lethal = hdif::lethalLayer(local, hdif::LethalConfig());
    const auto t1 = Clock::now();
    const hdif::Grid f = hdif::fuseCostmaps(fused.geometry(), &learned, &lethal, nullptr, hdif::FusionConfig());
    const auto t2 = Clock::now();
    const auto v = hdif::CostVolume::fromFused(f, 0.5f);
    const auto t3 = Clock::now();
    lethal_ms = std::min(lethal_ms, std::chrono::duration<double, std::milli>(t1 - t0).count());
    fuse_ms = std::min(fuse_ms, std::chrono::duration<double, std::milli>(t2 - t1).count());
    volume_ms = std::min(volume_ms, std::chrono::duration<double, std::milli>(t3 - t2).count());
  }
  std::printf(
      "per costmap: lethal layer (1 m ground window, 1 m inflation) %.2f ms, fusion of 4 speed "
      "layers %.2f ms, cost volume %.2f ms\n",
      lethal_ms, fuse_ms, volume_ms);
}

// The expected unknown model on a view known to 6 m ahead (x < 4 m here) and unknown beyond.
void benchUnknownModels(const hdif::Grid& fused, const hdif::Grid& local) {
  hdif::Grid partial(fused.geometry());
  for (const char* n : {"cost_v1.0", "cost_v3.0", "cost_v5.0", "cost_v7.0"}) {
    hdif::Grid::Layer& l = partial.add(n, 0.3f);
    for (int c = 0; c < l.cols(); ++c)
      for (int r = 0; r < l.rows(); ++r)
        if (partial.position(r, c).x() > 4.0) l(r, c) = std::numeric_limits<float>::quiet_NaN();
  }
  hdif::FusionConfig expected;
  expected.unknown_model = hdif::UnknownModel::kExpected;
  const hdif::Grid::Layer lethal = hdif::lethalLayer(local, hdif::LethalConfig());
  double constant_ms = 1e30, expected_ms = 1e30, expected_volume_ms = 1e30;
  for (int rep = 0; rep < 5; ++rep) {
    const auto t0 = Clock::now();
    const hdif::Grid a = hdif::fuseCostmaps(fused.geometry(), &partial, &lethal, nullptr, hdif::FusionConfig());
    const auto t1 = Clock::now();
    hdif::OutsideCosts outside;
    const hdif::Grid b = hdif::fuseCostmaps(fused.geometry(), &partial, &lethal, nullptr, expected, &outside);
    const auto t2 = Clock::now();
    const auto v = hdif::CostVolume::fromFused(b, 0.5f, false, &outside);
    const auto t3 = Clock::now();
    constant_ms = std::min(constant_ms, std::chrono::duration<double, std::milli>(t1 - t0).count());
    expected_ms = std::min(expected_ms, std::chrono::duration<double, std::milli>(t2 - t1).count());
    expected_volume_ms = std::min(expected_volume_ms, std::chrono::duration<double, std::milli>(t3 - t2).count());
  }
  std::printf(
      "per costmap, half the map unknown: fusion of 4 speed layers, unknown_model constant %.2f ms, "
      "expected %.2f ms (cost volume with outside costs %.2f ms)\n",
      constant_ms, expected_ms, expected_volume_ms);
}

// The rollout kernel alone: at two time steps, then its options against the paper's point check
// (thread CPU time; the first lines also the wall time).
void benchKernelVariants(const Options& o, const hdif::Grid& fused,
                         const std::shared_ptr<const hdif::CostVolume>& volume) {
  for (double dt : {0.1, 0.05}) {
    Options k = o;
    k.dt = dt;
    double inside = 0.0;
    Options probe = k;
    probe.iters = 1;
    timeSolves(probe, volume, &inside);
    const KernelTiming t = kernelNs(k, *volume);
    std::printf(
        "kernel (bilinear at own speed + bicycle), 1 thread, dt=%.2f, %.0f%% of points in map: "
        "%.2f ns/sample-step thread CPU, %.2f wall\n",
        dt, 100.0 * inside, t.cpu_ns, t.wall_ns);
  }
  Options point = o, footprint = o;
  point.footprint_front = 0.0;
  footprint.footprint_front = 2.5;  // the ATV: 2 extra lethal checks per step
  const double a = kernelNs(point, *volume).cpu_ns, b = kernelNs(footprint, *volume).cpu_ns;
  std::printf(
      "kernel, dt=%.2f: lethal checked at the rear axle %.2f ns/sample-step, up to the front "
      "(footprint_front 2.5 m) %.2f ns/sample-step (%.2fx)\n",
      o.dt, a, b, b / a);
  // Beyond the map: the unknown cost (the paper's way) or the edge cell's (hold_map_edge).
  const auto held = hdif::CostVolume::fromFused(fused, 0.5f, true);
  const double e = kernelNs(point, *held).cpu_ns;
  std::printf(
      "kernel, dt=%.2f: beyond the map the unknown cost %.2f ns/sample-step, the edge's "
      "(hold_map_edge) %.2f ns/sample-step (%.2fx)\n",
      o.dt, a, e, e / a);
  // Map cost per metre instead of per step; beyond the map a cost per speed (expected model).
  Options per_distance = point;
  per_distance.per_distance = true;
  const double d = kernelNs(per_distance, *volume).cpu_ns;
  std::printf(
      "kernel, dt=%.2f: map cost per_step %.2f ns/sample-step, per_distance %.2f ns/sample-step "
      "(%.2fx)\n",
      o.dt, a, d, d / a);
  const hdif::OutsideCosts outside{
      {"fused_v1.0", 0.4f}, {"fused_v3.0", 0.5f}, {"fused_v5.0", 0.6f}, {"fused_v7.0", 0.7f}};
  const auto by_speed = hdif::CostVolume::fromFused(fused, 0.5f, false, &outside);
  const double b2 = kernelNs(point, *by_speed).cpu_ns;
  std::printf(
      "kernel, dt=%.2f: beyond the map one unknown cost %.2f ns/sample-step, a cost per speed "
      "(unknown_model expected) %.2f ns/sample-step (%.2fx)\n",
      o.dt, a, b2, b2 / a);
}

void benchFullSolves(const Options& o, const std::shared_ptr<const hdif::CostVolume>& volume) {
  for (int threads : {1, 2}) {
    Options s = o;
    s.threads = threads;
    const Timing t = timeSolves(s, volume, nullptr);
    std::printf(
        "full solve %d x %d (noise, rollouts, softmax, average, smoothing), %d thread%s: "
        "min %.3f ms = %.0f Hz (median %.3f ms = %.0f Hz), %.2f ns/sample-step at min\n",
        s.samples, s.horizon, threads, threads > 1 ? "s" : "", t.min_ms, 1000.0 / t.min_ms, t.median_ms,
        1000.0 / t.median_ms, 1e6 * t.min_ms / (double(s.samples) * s.horizon));
  }
}

}  // namespace

int main(int argc, char** argv) {
  Options o;
  if (!parseOptions(argc, argv, &o)) return 2;

  const hdif::Grid fused = makeFusedMap();
  const auto volume = hdif::CostVolume::fromFused(fused, 0.5f);

  if (!o.dump_dir.empty()) {
    dumpMap(*volume, o.dump_dir);
    return 0;
  }
  if (o.solve_only) {
    const Timing t = timeSolves(o, volume, nullptr);
    std::printf("ms_per_solve_min=%.4f ms_per_solve_median=%.4f\n", t.min_ms, t.median_ms);
    return 0;
  }

  std::printf("map: 600 x 600 at 0.02 m, speed layers 1/3/5/7 m/s, lethal rocks inflated 1 m\n");
  if (o.kernel_only) {
    benchKernelAgainstReference(o, *volume, o.rounds);
    return 0;
  }
  hdif::Grid local(fused.geometry());
  local.add("height_min", 0.0f);
  local.add("height_max", fused.at("lethal"));  // 1 m where lethal: something to inflate
  benchPerCostmap(fused, local);
  benchUnknownModels(fused, local);
  benchKernelAgainstReference(o, *volume, o.rounds);
  benchKernelVariants(o, fused, volume);
  benchFullSolves(o, volume);
  return 0;
}
