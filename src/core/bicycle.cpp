#include "hdif/bicycle.hpp"

#include "hdif/validate.hpp"

namespace hdif {

void BicycleParams::validate() const {
  requireFinite(wheelbase, "BicycleParams: wheelbase");
  requireFinite(k_v, "BicycleParams: k_v");
  requireFinite(k_delta, "BicycleParams: k_delta");
  requireFinite(v_min, "BicycleParams: v_min");
  requireFinite(v_max, "BicycleParams: v_max");
  requireFinite(delta_max, "BicycleParams: delta_max");
  requireFinite(v_des_min, "BicycleParams: v_des_min");
  requireFinite(v_des_max, "BicycleParams: v_des_max");
  requireFinite(delta_des_max, "BicycleParams: delta_des_max");
  if (!(wheelbase > 0.0)) throw std::invalid_argument("BicycleParams: wheelbase must be > 0");
  if (!(k_v > 0.0)) throw std::invalid_argument("BicycleParams: k_v must be > 0");
  if (!(k_delta > 0.0)) throw std::invalid_argument("BicycleParams: k_delta must be > 0");
  if (!(v_max >= v_min)) throw std::invalid_argument("BicycleParams: v_max must be >= v_min");
  if (!(v_des_max >= v_des_min)) throw std::invalid_argument("BicycleParams: v_des_max must be >= v_des_min");
  // tan(delta) must stay finite and the turn well defined: |delta| < pi/2.
  if (!(delta_max > 0.0 && delta_max < 1.5))
    throw std::invalid_argument("BicycleParams: delta_max must be in (0, 1.5) rad");
  if (!(delta_des_max > 0.0 && delta_des_max < 1.5))
    throw std::invalid_argument("BicycleParams: delta_des_max must be in (0, 1.5) rad");
}

BicycleModel::BicycleModel(const BicycleParams& params) : params_(params) { params_.validate(); }

VehicleState BicycleModel::derivative(const VehicleState& s, const Control& a) const {
  VehicleState d;
  d.x = s.v * std::cos(s.theta);
  d.y = s.v * std::sin(s.theta);
  d.theta = s.v * std::tan(s.delta) / params_.wheelbase;
  d.v = params_.k_v * (a.v_des - s.v);
  d.delta = params_.k_delta * (a.delta_des - s.delta);
  return d;
}

Control BicycleModel::clamp(const Control& a) const {
  Control c = a;
  c.v_des = std::min(std::max(c.v_des, params_.v_des_min), params_.v_des_max);
  c.delta_des = std::min(std::max(c.delta_des, -params_.delta_des_max), params_.delta_des_max);
  return c;
}

VehicleState BicycleModel::step(const VehicleState& s, const Control& a, double dt) const {
  const BicycleStepper<double> stepper(params_, dt);
  double v_des = a.v_des, delta_des = a.delta_des;
  stepper.clampControl(v_des, delta_des);
  VehicleState n = s;
  double c = std::cos(s.theta), sn = std::sin(s.theta);
  stepper.step(n.x, n.y, n.theta, c, sn, n.v, n.delta, v_des, delta_des);
  return n;
}

}  // namespace hdif
