// The bicycle model against analytic cases: straight line, constant-steer circle of radius
// L / tan(delta), first-order lag step response; the ODE itself; limits; the float stepper's
// inline trigonometry.
#include <gtest/gtest.h>

#include <cmath>
#include <random>

#include "hdif/bicycle.hpp"

namespace hdif {
namespace {

BicycleParams params() {
  BicycleParams p;
  p.wheelbase = 2.5;
  p.k_v = 1.5;
  p.k_delta = 4.0;
  p.v_max = p.v_des_max = 10.0;
  p.delta_max = p.delta_des_max = 0.6;
  return p;
}

TEST(Bicycle, DerivativeIsAlgorithmOne) {
  const BicycleModel m(params());
  VehicleState s;
  s.theta = 0.7;
  s.v = 3.0;
  s.delta = 0.2;
  const VehicleState d = m.derivative(s, Control{5.0, -0.1});
  EXPECT_DOUBLE_EQ(d.x, 3.0 * std::cos(0.7));
  EXPECT_DOUBLE_EQ(d.y, 3.0 * std::sin(0.7));
  EXPECT_DOUBLE_EQ(d.theta, 3.0 * std::tan(0.2) / 2.5);
  EXPECT_DOUBLE_EQ(d.v, 1.5 * (5.0 - 3.0));
  EXPECT_DOUBLE_EQ(d.delta, 4.0 * (-0.1 - 0.2));
}

TEST(Bicycle, StraightLineAtConstantSpeed) {
  const BicycleModel m(params());
  VehicleState s;
  s.theta = 0.3;
  s.v = 4.0;
  for (int i = 0; i < 100; ++i) s = m.step(s, Control{4.0, 0.0}, 0.05);
  const double dist = 4.0 * 5.0;
  EXPECT_NEAR(s.x, dist * std::cos(0.3), 1e-9);
  EXPECT_NEAR(s.y, dist * std::sin(0.3), 1e-9);
  EXPECT_NEAR(s.theta, 0.3, 1e-12);
  EXPECT_NEAR(s.v, 4.0, 1e-12);
}

TEST(Bicycle, ConstantSteerDrivesCircleOfRadiusLOverTanDelta) {
  const BicycleModel m(params());
  const double delta = 0.35, v = 3.0, L = params().wheelbase;
  const double R = L / std::tan(delta);
  VehicleState s;
  s.v = v;
  s.delta = delta;  // actuators already settled: the circle is exact
  // Centre of the circle is at (0, R) for a left turn from the origin heading +x.
  double max_err = 0.0;
  for (int i = 0; i < 400; ++i) {
    s = m.step(s, Control{v, delta}, 0.1);
    max_err = std::max(max_err, std::abs(std::hypot(s.x, s.y - R) - R));
  }
  EXPECT_LT(max_err, 1e-9 * R);
  // Heading grows at v / R, and the position is where the arc length puts it.
  const double t = 40.0;
  EXPECT_NEAR(s.theta, v * t / R, 1e-9);
  EXPECT_NEAR(s.x, R * std::sin(v * t / R), 1e-8);
  EXPECT_NEAR(s.y, R - R * std::cos(v * t / R), 1e-8);
}

TEST(Bicycle, FirstOrderLagStepResponse) {
  const BicycleModel m(params());
  VehicleState s;
  for (int i = 1; i <= 40; ++i) {
    s = m.step(s, Control{6.0, 0.4}, 0.05);
    const double t = 0.05 * i;
    EXPECT_NEAR(s.v, 6.0 * (1.0 - std::exp(-1.5 * t)), 1e-12);
    EXPECT_NEAR(s.delta, 0.4 * (1.0 - std::exp(-4.0 * t)), 1e-12);
  }
  // Distance along a straight line while the speed lags: integral of v(t).
  VehicleState line;
  for (int i = 0; i < 40; ++i) line = m.step(line, Control{6.0, 0.0}, 0.05);
  const double T = 2.0;
  EXPECT_NEAR(line.x, 6.0 * (T - (1.0 - std::exp(-1.5 * T)) / 1.5), 1e-9);
}

TEST(Bicycle, StableForStiffGainsWhereEulerWouldDiverge) {
  BicycleParams p = params();
  p.k_delta = 50.0;  // K dt = 5: explicit Euler would oscillate with growing amplitude
  const BicycleModel m(p);
  VehicleState s;
  for (int i = 0; i < 20; ++i) {
    s = m.step(s, Control{2.0, 0.3}, 0.1);
    EXPECT_GE(s.delta, 0.0);
    EXPECT_LE(s.delta, 0.3 + 1e-12);
  }
  EXPECT_NEAR(s.delta, 0.3, 1e-9);
}

// While the actuators move the integrator is approximate; it converges to the ODE's solution.
TEST(Bicycle, ConvergesToOdeSolutionWhileActuatorsMove) {
  const BicycleModel m(params());
  auto rk4 = [&](VehicleState s, const Control& a, double dt, int n) {
    auto add = [](VehicleState s, const VehicleState& d, double h) {
      s.x += h * d.x;
      s.y += h * d.y;
      s.theta += h * d.theta;
      s.v += h * d.v;
      s.delta += h * d.delta;
      return s;
    };
    for (int i = 0; i < n; ++i) {
      const VehicleState k1 = m.derivative(s, a), k2 = m.derivative(add(s, k1, dt / 2), a),
                         k3 = m.derivative(add(s, k2, dt / 2), a), k4 = m.derivative(add(s, k3, dt), a);
      s = add(s, k1, dt / 6);
      s = add(s, k2, dt / 3);
      s = add(s, k3, dt / 3);
      s = add(s, k4, dt / 6);
    }
    return s;
  };
  VehicleState s0;
  s0.v = 1.0;
  const Control a{5.0, 0.5};
  const VehicleState ref = rk4(s0, a, 1e-4, 20000);  // 2 s
  double prev_err = 1e9;
  for (int n : {20, 40, 80}) {
    VehicleState s = s0;
    for (int i = 0; i < n; ++i) s = m.step(s, a, 2.0 / n);
    const double err = std::hypot(s.x - ref.x, s.y - ref.y);
    EXPECT_LT(err, prev_err / 3.0) << n;  // second order: halving dt cuts the error ~4x
    prev_err = err;
  }
  EXPECT_LT(prev_err, 2e-3);
}

TEST(Bicycle, ClampsSetpointsAndState) {
  BicycleParams p = params();
  p.v_des_max = 3.0;
  p.delta_des_max = 0.3;
  const BicycleModel m(p);
  const Control c = m.clamp(Control{20.0, -2.0});
  EXPECT_EQ(c.v_des, 3.0);
  EXPECT_EQ(c.delta_des, -0.3);
  VehicleState s;
  for (int i = 0; i < 200; ++i) s = m.step(s, Control{20.0, 2.0}, 0.1);
  EXPECT_NEAR(s.v, 3.0, 1e-9);
  EXPECT_NEAR(s.delta, 0.3, 1e-9);
  // A measured state beyond the limits is pulled back inside after one step.
  VehicleState fast;
  fast.v = 15.0;
  fast.delta = 0.9;
  const VehicleState n = m.step(fast, Control{3.0, 0.3}, 0.01);
  EXPECT_LE(n.v, p.v_max);
  EXPECT_LE(n.delta, p.delta_max);
}

TEST(Bicycle, FloatStepperMatchesDoubleStepper) {
  const BicycleParams p = params();
  const BicycleStepper<float> f(p, 0.1);
  const BicycleStepper<double> d(p, 0.1);
  std::mt19937 rng(5);
  std::uniform_real_distribution<double> uv(0.0, 10.0), ud(-0.6, 0.6);
  float fx = 0, fy = 0, fth = 0, fc = 1, fs = 0, fv = 2, fd = 0;
  double dx = 0, dy = 0, dth = 0, dc = 1, ds = 0, dv = 2, dd = 0;
  for (int i = 0; i < 50; ++i) {
    const double v = uv(rng), de = ud(rng);
    f.step(fx, fy, fth, fc, fs, fv, fd, float(v), float(de));
    d.step(dx, dy, dth, dc, ds, dv, dd, v, de);
  }
  EXPECT_NEAR(fx, dx, 1e-3);
  EXPECT_NEAR(fy, dy, 1e-3);
  EXPECT_NEAR(fth, dth, 1e-4);
  EXPECT_NEAR(fc * fc + fs * fs, 1.0, 1e-5);
}

TEST(Bicycle, InlineTrigMatchesStandardLibrary) {
  for (float x = -1.4f; x <= 1.4f; x += 0.001f) {
    EXPECT_NEAR(StepperTrig<float>::tan(x), std::tan(x), 4e-7f * (1.0f + std::abs(std::tan(x)))) << x;
    float s, c;
    StepperTrig<float>::sinCos(x, s, c);
    EXPECT_NEAR(s, std::sin(x), 2e-7f) << x;
    EXPECT_NEAR(c, std::cos(x), 2e-7f) << x;
    if (x != 0.0f) {
      EXPECT_NEAR(StepperTrig<float>::sinc(x, s), std::sin(x) / x, 2e-7f) << x;
    }
  }
}

TEST(Bicycle, RejectsBadParametersByName) {
  auto expectBad = [](const char* name, void (*spoil)(BicycleParams&)) {
    BicycleParams p;
    spoil(p);
    try {
      p.validate();
      ADD_FAILURE() << "no exception for " << name;
    } catch (const std::invalid_argument& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
    EXPECT_THROW(BicycleModel m(p), std::invalid_argument);
  };
  expectBad("wheelbase", [](BicycleParams& p) { p.wheelbase = 0.0; });
  expectBad("wheelbase", [](BicycleParams& p) { p.wheelbase = std::nan(""); });
  expectBad("k_v", [](BicycleParams& p) { p.k_v = 0.0; });
  expectBad("k_delta", [](BicycleParams& p) { p.k_delta = -3.0; });
  expectBad("v_max", [](BicycleParams& p) { p.v_max = p.v_min - 1.0; });
  expectBad("v_des_max", [](BicycleParams& p) { p.v_des_max = p.v_des_min - 1.0; });
  expectBad("delta_max", [](BicycleParams& p) { p.delta_max = 1.57; });
  expectBad("delta_des_max", [](BicycleParams& p) { p.delta_des_max = 0.0; });
  EXPECT_THROW(BicycleStepper<float>(BicycleParams(), 0.0), std::invalid_argument);
}

}  // namespace
}  // namespace hdif
