// Kinematic bicycle model with first-order actuator lag (paper, appendix Algorithm 1).
//
//   x'     = v cos(theta)
//   y'     = v sin(theta)
//   theta' = v tan(delta) / L
//   v'     = K_v     (v_des     - v)
//   delta' = K_delta (delta_des - delta)
//
// Integrator (fixed dt, controls held constant over a step, i.e. zero-order hold):
//  - the two actuator lags are linear ODEs with a constant input, so they are integrated EXACTLY:
//    v(t+dt) = v_des + (v - v_des) e^{-K_v dt}. Explicit Euler would overshoot and oscillate once
//    K dt > 1 and diverge for K dt > 2; the exact solution is stable for any gain and any dt.
//  - the pose is advanced along a circular arc using the step-mean speed and steering (both also
//    known in closed form). For constant speed and steering this is the exact solution (a circle of
//    radius L / tan(delta)), so the model's analytic cases hold to rounding, and while the actuators
//    are still moving the error is second order in dt. It costs one sin/cos pair per step, fewer
//    evaluations than RK4 (four tan, sin and cos each), which matters in the MPPI hot loop.
//  - after each step v and delta are clamped to their limits (actuator saturation).
#pragma once

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

namespace hdif {

struct BicycleParams {
  double wheelbase = 2.0;  // L [m]
  double k_v = 1.0;        // K_v, velocity lag gain [1/s]
  double k_delta = 4.0;    // K_delta, steering lag gain [1/s]
  double v_min = 0.0;      // speed limits [m/s]
  double v_max = 5.0;
  double delta_max = 0.5;  // |delta| limit [rad]
  double v_des_min = 0.0;  // setpoint limits
  double v_des_max = 5.0;
  double delta_des_max = 0.5;

  // Throws std::invalid_argument naming the first bad parameter.
  void validate() const;
};

struct VehicleState {
  double x = 0.0, y = 0.0, theta = 0.0, v = 0.0, delta = 0.0;
  bool finite() const {
    return std::isfinite(x) && std::isfinite(y) && std::isfinite(theta) && std::isfinite(v) && std::isfinite(delta);
  }
};

struct Control {
  double v_des = 0.0;
  double delta_des = 0.0;
};

// Trigonometry for the stepper. In double (the reference model) the standard functions; in float
// (the MPPI hot loop) inline rational/polynomial forms on the ranges that occur, which keep the
// loop free of libm calls (a call there forces register spills and costs more than the rest of a
// step), with the standard functions as the fallback outside those ranges.
template <typename T>
struct StepperTrig {
  static T tan(T x) { return std::tan(x); }
  static void sinCos(T x, T& s, T& c) {
    s = std::sin(x);
    c = std::cos(x);
  }
  // sin(x) / x
  static T sinc(T x, T s) { return std::abs(x) > T(1e-4) ? s / x : T(1) - x * x / T(6); }
};

template <>
struct StepperTrig<float> {
  // The continued fraction of tan truncated after 9: x (945 - 105 x^2 + x^4) / (945 - 420 x^2 +
  // 15 x^4); relative error < 2e-8 for |x| <= 0.8 and < 3e-7 for |x| <= 1 (float eps is 6e-8).
  static float tan(float x) {
    if (std::abs(x) > 1.0f) return std::tan(x);
    const float y = x * x;
    return x * (945.0f + y * (-105.0f + y)) / (945.0f + y * (-420.0f + 15.0f * y));
  }
  // Taylor series to x^9 / x^8: error < 3e-10 for |x| <= 0.4 rad (a half step of 0.4 rad is an
  // extreme turn per step: 8 rad/s at dt = 0.1 s).
  static void sinCos(float x, float& s, float& c) {
    if (std::abs(x) > 0.4f) {
      s = std::sin(x);
      c = std::cos(x);
      return;
    }
    const float y = x * x;
    s = x * (1.0f - y * (1.0f / 6.0f - y * (1.0f / 120.0f - y * (1.0f / 5040.0f - y * (1.0f / 362880.0f)))));
    c = 1.0f - y * (0.5f - y * (1.0f / 24.0f - y * (1.0f / 720.0f - y * (1.0f / 40320.0f))));
  }
  static float sinc(float x, float s) {
    if (std::abs(x) > 0.4f) return s / x;
    const float y = x * x;
    return 1.0f - y * (1.0f / 6.0f - y * (1.0f / 120.0f - y * (1.0f / 5040.0f)));
  }
};

// The stepping arithmetic for one fixed dt, with everything that depends only on the parameters
// precomputed. Templated on the scalar so the MPPI hot loop runs it in float and the reference
// model in double: both are the same integrator.
template <typename T>
struct BicycleStepper {
  T dt = T(0.1);
  T inv_wheelbase = T(0.5);
  T decay_v = T(0), decay_delta = T(0);  // e^{-K dt}
  T mean_v = T(1), mean_delta = T(1);    // (1 - e^{-K dt}) / (K dt): weight of (x0 - x_des) in the step mean
  T v_min = T(0), v_max = T(5), delta_max = T(0.5);
  T v_des_min = T(0), v_des_max = T(5), delta_des_max = T(0.5);

  BicycleStepper() = default;
  BicycleStepper(const BicycleParams& p, double step) {
    p.validate();
    if (!(step > 0.0) || !std::isfinite(step)) throw std::invalid_argument("BicycleStepper: dt must be finite and > 0");
    dt = T(step);
    inv_wheelbase = T(1.0 / p.wheelbase);
    decay_v = T(std::exp(-p.k_v * step));
    decay_delta = T(std::exp(-p.k_delta * step));
    mean_v = T(-std::expm1(-p.k_v * step) / (p.k_v * step));
    mean_delta = T(-std::expm1(-p.k_delta * step) / (p.k_delta * step));
    v_min = T(p.v_min);
    v_max = T(p.v_max);
    delta_max = T(p.delta_max);
    v_des_min = T(p.v_des_min);
    v_des_max = T(p.v_des_max);
    delta_des_max = T(p.delta_des_max);
  }

  void clampControl(T& v_des, T& delta_des) const {
    v_des = std::min(std::max(v_des, v_des_min), v_des_max);
    delta_des = std::min(std::max(delta_des, -delta_des_max), delta_des_max);
  }

  // The exact mean speed over the next step from speed v with setpoint v_des (what step() moves
  // the pose by: the step covers |meanSpeed| * dt of arc).
  inline T meanSpeed(T v, T v_des) const { return v_des + (v - v_des) * mean_v; }

  // One step. The heading is carried both as an angle and as (cos, sin) so the hot loop never
  // calls atan2 and rotates instead of re-evaluating trig of the absolute heading.
  inline void step(T& x, T& y, T& theta, T& cos_th, T& sin_th, T& v, T& delta, T v_des, T delta_des) const {
    const T dv = v - v_des;
    const T dd = delta - delta_des;
    const T v_bar = v_des + dv * mean_v;          // exact mean speed over the step
    const T d_bar = delta_des + dd * mean_delta;  // exact mean steering over the step
    const T dtheta = v_bar * StepperTrig<T>::tan(d_bar) * inv_wheelbase * dt;
    const T half = T(0.5) * dtheta;
    T sh, ch;
    StepperTrig<T>::sinCos(half, sh, ch);
    // Chord of the arc: length v_bar dt * sinc(half), direction theta + half.
    const T sinc = StepperTrig<T>::sinc(half, sh);
    const T chord = v_bar * dt * sinc;
    const T dir_c = cos_th * ch - sin_th * sh;
    const T dir_s = sin_th * ch + cos_th * sh;
    x += chord * dir_c;
    y += chord * dir_s;
    // Rotate (cos, sin) by the full dtheta = twice the half rotation.
    cos_th = dir_c * ch - dir_s * sh;
    sin_th = dir_s * ch + dir_c * sh;
    theta += dtheta;
    v = std::min(std::max(v_des + dv * decay_v, v_min), v_max);
    delta = std::min(std::max(delta_des + dd * decay_delta, -delta_max), delta_max);
  }
};

class BicycleModel {
 public:
  explicit BicycleModel(const BicycleParams& params);

  const BicycleParams& params() const { return params_; }

  // ds/dt exactly as Algorithm 1 (no clamping: the ODE itself).
  VehicleState derivative(const VehicleState& s, const Control& a) const;

  // The setpoint clamped to its limits.
  Control clamp(const Control& a) const;

  // One integration step of length dt (clamped setpoint, exact lag, arc pose update, clamped state).
  VehicleState step(const VehicleState& s, const Control& a, double dt) const;

 private:
  BicycleParams params_;
};

}  // namespace hdif
