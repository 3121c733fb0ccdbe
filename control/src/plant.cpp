#include "photocharge/control/plant.hpp"
#include "photocharge/emission/switching.hpp"

#include <algorithm>
#include <cmath>
#include <vector>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::control {

namespace {
constexpr double kmV = 1e3;  // V -> mV
}

void Plant::set_capacitance(double C) { mV_per_s_per_e_per_s_ = units::elementary_charge_C / C * kmV; }

TimeTerms Plant::time_terms(double t) const {
  TimeTerms tt;
  tt.actuator_scale = env_.uv_power(t) * env_.quantum_yield(t);
  const double d = env_.disturbance_mV_per_s(t);
  tt.environment_mV_per_s = mV_per_s_per_e_per_s_ * env_.charging_e_per_s(t) + d;
  tt.environment_left_mV_per_s = mV_per_s_per_e_per_s_ * env_.charging_e_per_s.left(t) + d;
  return tt;
}

void Plant::time_terms_grid(double t0, double dt, std::size_t n, TimeTerms* out) const {
  // Scratch of the call's own (a block of ~1000 points a call: the allocation is negligible, and a
  // plant shared between threads stays safe).
  std::vector<double> scratch(2 * n);
  double* uv = scratch.data();
  double* qy = scratch.data() + n;
  env_.uv_power.fill(t0, dt, n, uv);
  env_.quantum_yield.fill(t0, dt, n, qy);
  for (std::size_t j = 0; j < n; ++j) {
    const double t = t0 + static_cast<double>(j) * dt;
    out[j].actuator_scale = uv[j] * qy[j];
    const double d = env_.disturbance_mV_per_s(t);
    out[j].environment_mV_per_s = mV_per_s_per_e_per_s_ * env_.charging_e_per_s(t) + d;
    out[j].environment_left_mV_per_s = mV_per_s_per_e_per_s_ * env_.charging_e_per_s.left(t) + d;
  }
}

double Plant::environment_rate(const TimeTerms& tt, double v_mV, const PlantNoise& n) const {
  const double rate_e = env_.charging_slope_e_per_s_per_V * v_mV / kmV + n.charging_e_per_s;
  return tt.environment_mV_per_s + mV_per_s_per_e_per_s_ * rate_e;
}

double Plant::rk4_step(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double v, double h, const Actuation& a,
                       const PlantNoise& n) const {
  const double k1 = derivative(t0, v, a, n);
  const double k2 = derivative(th, v + 0.5 * h * k1, a, n);
  const double k3 = derivative(th, v + 0.5 * h * k2, a, n);
  const double k4 = derivative(t1, v + h * k3, a, n);
  return v + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4);
}

bool LinearPlant::affine_rk4(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double h, const PlantNoise& n,
                             AffineStep& step) const {
  // dV/dt = alpha V + b(t), b(t) = B s(t) u + E(t) + common. The RK4 stages
  //   k1 = alpha V + b0, k2 = alpha (V + h k1 / 2) + bh, k3 = alpha (V + h k2 / 2) + bh,
  //   k4 = alpha (V + h k3) + b1,  V' = V + h (k1 + 2 k2 + 2 k3 + k4) / 6
  // expand, with z = h alpha, to V' = P V + c0 b0 + ch bh + c1 b1:
  const double alpha = A_ + mV_per_s_per_e_per_s_ * env_.charging_slope_e_per_s_per_V / kmV;
  const double z = h * alpha;
  const double P = 1 + z * (1 + z * (0.5 + z * (1.0 / 6 + z / 24)));
  const double c0 = h / 6 * (1 + z * (1 + z * (0.5 + z * 0.25)));
  const double ch = h / 6 * (4 + z * (2 + z * 0.5));
  const double c1 = h / 6;
  const double common = mV_per_s_per_e_per_s_ * n.charging_e_per_s + k_bias_ * n.bias_V;
  step.P = P;
  step.G_u = B_ * (c0 * t0.actuator_scale + ch * th.actuator_scale + c1 * t1.actuator_scale);
  step.G_0 = c0 * t0.environment_mV_per_s + ch * th.environment_mV_per_s + c1 * t1.environment_mV_per_s + (c0 + ch + c1) * common;
  return true;
}

double LinearPlant::rk4_step(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double v, double h, const Actuation& a,
                             const PlantNoise& n) const {
  AffineStep s;
  affine_rk4(t0, th, t1, h, n, s);
  return s.apply(v, a.u_mV_per_s);
}

LinearPlant::LinearPlant(double A, double B, double C, double k_bias, Environment env)
    : Plant(std::move(env)), A_(A), B_(B), C_(C), k_bias_(k_bias) {
  if (!(C > 0)) throw InputError("the capacitance must be positive");
  set_capacitance(C);
}

void LinearPlant::actuate_into(double, double u, double, Actuation& a) const {
  a = Actuation{};
  a.u_mV_per_s = env_.u_max_mV_per_s > 0 ? std::clamp(u, -env_.u_max_mV_per_s, env_.u_max_mV_per_s) : u;
  a.applied_mV_per_s = a.u_mV_per_s;
  a.saturated = a.u_mV_per_s != u;
}

double LinearPlant::actuator_rate(const TimeTerms& tt, double, const Actuation& a) const {
  return B_ * tt.actuator_scale * a.u_mV_per_s;
}

double LinearPlant::derivative(const TimeTerms& tt, double v, const Actuation& a, const PlantNoise& n) const {
  return A_ * v + actuator_rate(tt, v, a) + environment_rate(tt, v, n) + k_bias_ * n.bias_V;
}

PhotoemissionPlant::PhotoemissionPlant(std::shared_ptr<const emission::PhotoemissionModel> model, double bias_V, double max_power_W,
                                       Environment env)
    : Plant(std::move(env)), model_(std::move(model)), bias_V_(bias_V), max_power_W_(max_power_W) {
  if (!(max_power_W > 0)) throw InputError("the maximum LED power must be positive");
  set_capacitance(model_->capacitance_F());
  // The switching principle (emission/switching.hpp) at the power cap and 0 V.
  const emission::SwitchingModes sw =
      emission::choose_switching_modes(*model_, std::vector<double>(static_cast<std::size_t>(model_->source_count()), max_power_W), bias_V, 0.0);
  if (sw.charging.source >= 0) pos_ = {sw.charging.source, sw.charging.bias_V};
  if (sw.discharging.source >= 0) neg_ = {sw.discharging.source, sw.discharging.bias_V};
  rho_pos_ = sw.charging.dvdt_V_per_s * kmV;
  rho_neg_ = -sw.discharging.dvdt_V_per_s * kmV;
  if (pos_.source < 0 || neg_.source < 0)
    throw InputError("the photoemission plant needs both a charging and a discharging mode at 0 V (found rho+ " +
                     std::to_string(rho_pos_) + " mV/s, rho- " + std::to_string(rho_neg_) + " mV/s)");
}

void PhotoemissionPlant::actuate_into(double, double u, double measured_mV, Actuation& a) const {
  a = Actuation{};
  if (u == 0) return;
  const Mode& m = u > 0 ? pos_ : neg_;
  const int mode = u > 0 ? 0 : 1;
  const double per_W = model_->dvdt_V_per_s(m.source, 1.0, m.bias_V, measured_mV / kmV) * kmV;  // mV/s per W
  if (!(per_W * u > 0)) {  // this mode cannot push that way here
    a.saturated = true;
    return;
  }
  a.mode = mode;
  const double wanted = u / per_W;
  a.power_W = std::clamp(wanted, 0.0, max_power_W_);
  a.saturated = wanted > max_power_W_;
  a.u_mV_per_s = u;
  a.applied_mV_per_s = a.saturated ? per_W * a.power_W : u;
}

double PhotoemissionPlant::charging_mode_rate_at_cap_e_per_s(double vtm_V) const {
  return model_->rate_e_per_s(pos_.source, max_power_W_, pos_.bias_V, vtm_V);
}
double PhotoemissionPlant::discharging_mode_rate_at_cap_e_per_s(double vtm_V) const {
  return model_->rate_e_per_s(neg_.source, max_power_W_, neg_.bias_V, vtm_V);
}

double PhotoemissionPlant::actuator_rate(const TimeTerms& tt, double v_mV, const Actuation& a) const {
  if (a.mode < 0 || a.power_W <= 0) return 0.0;
  const Mode& m = a.mode == 0 ? pos_ : neg_;
  return tt.actuator_scale * model_->dvdt_V_per_s(m.source, a.power_W, m.bias_V, v_mV / kmV) * kmV;
}

double PhotoemissionPlant::rk4_step(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double v, double h,
                                    const Actuation& a, const PlantNoise& n) const {
  if (a.mode < 0 || a.power_W <= 0) return Plant::rk4_step(t0, th, t1, v, h, a, n);
  const Mode& m = a.mode == 0 ? pos_ : neg_;
  const double k = units::elementary_charge_C / model_->capacitance_F() * kmV;  // mV/s per e/s
  const double r0 = model_->rate_e_per_s(m.source, a.power_W, m.bias_V, v / kmV) * k;            // mV/s
  const double s0 = model_->rate_slope_vtm(m.source, a.power_W, m.bias_V, v / kmV) * k / kmV;    // 1/s
  // The bias noise through the bias slope at the step's start, like the V_TM slope (derivative()).
  const double b0 = n.bias_V != 0 ? model_->rate_slope_bias(m.source, a.power_W, m.bias_V, v / kmV) * k * n.bias_V : 0.0;  // mV/s
  auto f = [&](const TimeTerms& tt, double x) { return tt.actuator_scale * (r0 + b0 + s0 * (x - v)) + environment_rate(tt, x, n); };
  const double k1 = f(t0, v);
  const double k2 = f(th, v + 0.5 * h * k1);
  const double k3 = f(th, v + 0.5 * h * k2);
  const double k4 = f(t1, v + h * k3);
  return v + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4);
}

double PhotoemissionPlant::derivative(const TimeTerms& tt, double v, const Actuation& a, const PlantNoise& n) const {
  double d = actuator_rate(tt, v, a) + environment_rate(tt, v, n);
  if (n.bias_V != 0 && a.mode >= 0 && a.power_W > 0) {
    const Mode& m = a.mode == 0 ? pos_ : neg_;
    const double k = model_->rate_slope_bias(m.source, a.power_W, m.bias_V, v / kmV) * units::elementary_charge_C / model_->capacitance_F();
    d += tt.actuator_scale * k * n.bias_V * kmV;
  }
  return d;
}

}  // namespace photocharge::control
