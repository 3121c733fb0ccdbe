#include "photocharge/control/plant.hpp"
#include "photocharge/emission/switching.hpp"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <cstddef>
#include <vector>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

namespace photocharge::control {

namespace {
constexpr double kmV = 1e3;   // V -> mV
constexpr double kV = 1e-3;   // mV -> V (a product: no division in the hot paths)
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
  std::vector<double> scratch(4 * n);
  double* uv = scratch.data();
  double* qy = uv + n;
  double* lambda = qy + n;
  double* lambda_left = lambda + n;
  env_.uv_power.fill(t0, dt, n, uv);
  env_.quantum_yield.fill(t0, dt, n, qy);
  env_.charging_e_per_s.fill(t0, dt, n, false, lambda);
  env_.charging_e_per_s.fill(t0, dt, n, true, lambda_left);
  const bool constant_d = env_.disturbance_mV_per_s.amplitude == 0;
  const double d0 = env_.disturbance_mV_per_s(t0);
  for (std::size_t j = 0; j < n; ++j) {
    const double t = t0 + static_cast<double>(j) * dt;
    out[j].actuator_scale = uv[j] * qy[j];
    const double d = constant_d ? d0 : env_.disturbance_mV_per_s(t);
    out[j].environment_mV_per_s = mV_per_s_per_e_per_s_ * lambda[j] + d;
    out[j].environment_left_mV_per_s = mV_per_s_per_e_per_s_ * lambda_left[j] + d;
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

LinearPlant::Rk4Coefficients LinearPlant::rk4_coefficients(double h) const {
  // dV/dt = alpha V + b(t), b(t) = B s(t) u + E(t) + common. The RK4 stages
  //   k1 = alpha V + b0, k2 = alpha (V + h k1 / 2) + bh, k3 = alpha (V + h k2 / 2) + bh,
  //   k4 = alpha (V + h k3) + b1,  V' = V + h (k1 + 2 k2 + 2 k3 + k4) / 6
  // expand, with z = h alpha, to V' = P V + c0 b0 + ch bh + c1 b1:
  const double alpha = A_ + mV_per_s_per_e_per_s_ * env_.charging_slope_e_per_s_per_V / kmV;
  const double z = h * alpha;
  Rk4Coefficients k;
  k.P = 1 + z * (1 + z * (0.5 + z * (1.0 / 6 + z / 24)));
  k.c0 = h / 6 * (1 + z * (1 + z * (0.5 + z * 0.25)));
  k.ch = h / 6 * (4 + z * (2 + z * 0.5));
  k.c1 = h / 6;
  return k;
}

void LinearPlant::affine_rk4(const Rk4Coefficients& k, const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, const PlantNoise& n,
                             AffineStep& step) const {
  step.P = k.P;
  step.G_u = B_ * (k.c0 * t0.actuator_scale + k.ch * th.actuator_scale + k.c1 * t1.actuator_scale);
  step.G_0 = affine_G0(k, t0, th, t1, n.charging_e_per_s, n.bias_V);
}

bool LinearPlant::affine_rk4(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double h, const PlantNoise& n,
                             AffineStep& step) const {
  affine_rk4(rk4_coefficients(h), t0, th, t1, n, step);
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
  a.u_mV_per_s = delivered(u);
  a.applied_mV_per_s = a.u_mV_per_s;
  a.saturated = a.u_mV_per_s != u;
}

double LinearPlant::actuator_rate(const TimeTerms& tt, double, const Actuation& a) const {
  return B_ * tt.actuator_scale * a.u_mV_per_s;
}

double LinearPlant::derivative(const TimeTerms& tt, double v, const Actuation& a, const PlantNoise& n) const {
  return derivative_of(tt, v, a.u_mV_per_s, n.charging_e_per_s, n.bias_V);
}

PhotoemissionPlant::PhotoemissionPlant(std::shared_ptr<const emission::PhotoemissionModel> model, double bias_V, double max_power_W,
                                       Environment env, bool tabulate)
    : Plant(std::move(env)), model_(std::move(model)), bias_V_(bias_V), max_power_W_(max_power_W) {
  if (!(max_power_W > 0)) throw InputError("the maximum LED power must be positive");
  set_capacitance(model_->capacitance_F());
  g_per_s_ = mV_per_s_per_e_per_s() * environment().charging_slope_e_per_s_per_V * kV;
  // The switching principle (emission/switching.hpp) at the power cap and 0 V.
  const emission::SwitchingModes sw =
      emission::choose_switching_modes(*model_, std::vector<double>(static_cast<std::size_t>(model_->source_count()), max_power_W), bias_V, 0.0);
  if (sw.charging.source >= 0) pos_ = {sw.charging.source, sw.charging.bias_V};
  if (sw.discharging.source >= 0) neg_ = {sw.discharging.source, sw.discharging.bias_V};
  rho_pos_ = sw.charging.dvdt_V_per_s * kmV;
  rho_neg_ = 0.0 - sw.discharging.dvdt_V_per_s * kmV;  // 0 - x: no negative zero where there is no discharging mode
  if (pos_.source < 0 || neg_.source < 0) {
    char b[200];
    std::snprintf(b, sizeof b, "(at the power cap %.4g nW: rho+ %.4g mV/s, rho- %.4g mV/s)", max_power_W / 1e-9, rho_pos_, rho_neg_);
    throw InputError(std::string("the photoemission plant needs both a charging and a discharging mode at 0 V ") + b);
  }
  if (!tabulate) return;
  tabulated_ = true;
  const std::size_t n = static_cast<std::size_t>(std::llround(2 * kTableHalfRange_V / kTableStep_V)) + 1;
  for (int k = 0; k < 2; ++k) {
    const Mode& m = k == 0 ? pos_ : neg_;
    ModeTable& t = tab_[k];
    t.lo = -kTableHalfRange_V;
    t.h = kTableStep_V;
    t.inv_h = 1 / kTableStep_V;
    std::vector<double> r(n), sl(n), sb(n);  // per W at the nodes: rate, d rate / d V_TM, d rate / d bias
    for (std::size_t i = 0; i < n; ++i) {
      const double v = t.lo + t.h * static_cast<double>(i);
      const auto rs = model_->rate_and_slopes(m.source, 1.0, m.bias_V, v, true);
      r[i] = rs.rate_e_per_s;
      sl[i] = rs.slope_vtm_e_per_s_per_V;
      sb[i] = rs.slope_bias_e_per_s_per_V;
    }
    // Hermite basis on (g0, d0, g1, d1) with d = h * slope, as a polynomial in u.
    t.cells.resize(n - 1);
    for (std::size_t i = 0; i + 1 < n; ++i) {
      const double g0 = r[i], g1 = r[i + 1], d0 = t.h * sl[i], d1 = t.h * sl[i + 1];
      t.cells[i] = Cell{g0, d0, 3 * (g1 - g0) - 2 * d0 - d1, 2 * (g0 - g1) + d0 + d1, sb[i], sb[i + 1] - sb[i], 0};
    }
    // Cells holding a corner of the rate (and both neighbours of a corner on a node) call the model.
    for (double c : model_->rate_corners_V(m.source, m.bias_V)) {
      const double x = (c - t.lo) / t.h;
      if (x < -1 || x > static_cast<double>(n)) continue;
      const long i = static_cast<long>(std::floor(x));
      for (long j = i - 1; j <= i + 1; ++j)
        if (j >= 0 && j < static_cast<long>(n - 1)) t.cells[static_cast<std::size_t>(j)].exact = 1;
    }
  }
}

PhotoemissionPlant::PhotoemissionPlant(const PhotoemissionPlant& same, Environment env) : PhotoemissionPlant(same) {
  env_ = std::move(env);
  g_per_s_ = mV_per_s_per_e_per_s() * environment().charging_slope_e_per_s_per_V * kV;
}

PhotoemissionPlant::ModeRate PhotoemissionPlant::mode_rate_per_W(int mode, double v, bool with_bias) const {
  const ModeTable& t = tab_[mode];
  if (tabulated_) {
    const double x = (v - t.lo) * t.inv_h;
    const std::size_t i = x >= 0 ? static_cast<std::size_t>(x) : t.cells.size();
    if (i < t.cells.size() && !t.cells[i].exact) {
      const Cell& q = t.cells[i];
      const double u = x - static_cast<double>(i);
      ModeRate out;
      // Estrin's scheme (two products deep instead of three): this lookup is on the step's
      // critical path.
      const double u2 = u * u;
      out.rate = (q.c0 + u * q.c1) + u2 * (q.c2 + u * q.c3);
      out.slope = ((q.c1 + u * (2 * q.c2)) + u2 * (3 * q.c3)) * t.inv_h;
      out.bias_slope = with_bias ? q.sb0 + u * q.dsb : 0.0;
      return out;
    }
  }
  const Mode& m = mode == 0 ? pos_ : neg_;
  const auto r = model_->rate_and_slopes(m.source, 1.0, m.bias_V, v, with_bias);
  return {r.rate_e_per_s, r.slope_vtm_e_per_s_per_V, r.slope_bias_e_per_s_per_V};
}

PhotoemissionPlant::ModeRate PhotoemissionPlant::step_rate(const Actuation& a, double v_V, bool with_bias_slope) const {
  // The actuation looked the mode up at the measured potential: the same lookup when that is the state.
  if (!with_bias_slope && v_V == a.at_V) return {a.rate_per_W, a.slope_per_W, 0.0};
  return mode_rate_per_W(a.mode, v_V, with_bias_slope);
}

void PhotoemissionPlant::actuate_into(double, double u, double measured_mV, Actuation& a) const {
  if (u == 0) {
    a = Actuation{};
    return;
  }
  const int mode = u > 0 ? 0 : 1;
  const ModeRate mr = mode_rate_per_W(mode, measured_mV * kV, false);
  const double per_W = mr.rate * mV_per_s_per_e_per_s();  // mV/s per W
  if (!(per_W * u > 0)) {  // this mode cannot push that way here
    a = Actuation{};
    a.saturated = true;
    return;
  }
  // Every field written below (the hot path: no reset of the whole record first).
  a.mode = mode;
  const double wanted = u / per_W;
  a.power_W = std::clamp(wanted, 0.0, max_power_W_);
  a.saturated = wanted > max_power_W_;
  a.u_mV_per_s = u;
  a.applied_mV_per_s = a.saturated ? per_W * a.power_W : u;
  a.at_V = measured_mV * kV;
  a.rate_per_W = mr.rate;
  a.slope_per_W = mr.slope;
}

double PhotoemissionPlant::charging_mode_rate_at_cap_e_per_s(double vtm_V) const {
  return model_->rate_e_per_s(pos_.source, max_power_W_, pos_.bias_V, vtm_V);
}
double PhotoemissionPlant::discharging_mode_rate_at_cap_e_per_s(double vtm_V) const {
  return model_->rate_e_per_s(neg_.source, max_power_W_, neg_.bias_V, vtm_V);
}

double PhotoemissionPlant::actuator_rate(const TimeTerms& tt, double v_mV, const Actuation& a) const {
  if (a.mode < 0 || a.power_W <= 0) return 0.0;
  return tt.actuator_scale * a.power_W * mode_rate_per_W(a.mode, v_mV * kV, false).rate * mV_per_s_per_e_per_s();
}

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"  // T = lanes::vd only inside the lane members below
template <class T>
T PhotoemissionPlant::linearised_rk4(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, T v, double h, T r0, T s0, T b0,
                                     T charging) const {
  // dV/dt = a_t + c_t (x - v) within the step (the photocurrent to first order about v, the
  // environment affine in V): a_t = scale_t (r0 + b0) + environment_rate(t, v), c_t = scale_t s0 + g.
  const double g = g_per_s_;  // the environment's V_TM slope, 1/s
  const T ev = mV_per_s_per_e_per_s() * (environment().charging_slope_e_per_s_per_V * v * kV + charging);
  const T a0 = t0.actuator_scale * (r0 + b0) + (t0.environment_mV_per_s + ev);
  const T ah = th.actuator_scale * (r0 + b0) + (th.environment_mV_per_s + ev);
  const T a1 = t1.actuator_scale * (r0 + b0) + (t1.environment_mV_per_s + ev);
  const T ch = th.actuator_scale * s0 + g, c1 = t1.actuator_scale * s0 + g;
  // The four stages k1 = a0, k2 = ah + q k1, k3 = ah + q k2, k4 = a1 + w k3 (q = h ch / 2,
  // w = h c1) summed as (a0 + 2 ah + a1 + 2 q a0) + (2 + w) k3 with k3 = ah (1 + q) + q^2 a0: the
  // same polynomial, fewer operations deep (the step is the loop's critical path).
  const T q = 0.5 * h * ch, w = h * c1;
  const T k3 = ah * (1 + q) + (q * q) * a0;
  return v + h / 6 * (((a0 + a1) + 2 * (ah + q * a0)) + (2 + w) * k3);
}
#pragma GCC diagnostic pop

double PhotoemissionPlant::rk4_step(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double v, double h,
                                    const Actuation& a, const PlantNoise& n) const {
  if (a.mode < 0 || a.power_W <= 0) return Plant::rk4_step(t0, th, t1, v, h, a, n);
  const double k = mV_per_s_per_e_per_s() * a.power_W;  // mV/s per (e/s per W)
  const bool bias = n.bias_V != 0;
  const ModeRate mr = step_rate(a, v * kV, bias);
  const double r0 = mr.rate * k;         // mV/s
  const double s0 = mr.slope * k * kV;   // 1/s
  // The bias noise through the bias slope at the step's start, like the V_TM slope (derivative()).
  const double b0 = n.bias_V != 0 ? mr.bias_slope * k * n.bias_V : 0.0;  // mV/s
  return linearised_rk4(t0, th, t1, v, h, r0, s0, b0, n.charging_e_per_s);
}

double PhotoemissionPlant::derivative(const TimeTerms& tt, double v, const Actuation& a, const PlantNoise& n) const {
  if (a.mode < 0 || a.power_W <= 0) return environment_rate(tt, v, n);
  const bool bias = n.bias_V != 0;
  const ModeRate mr = step_rate(a, v * kV, bias);
  const double k = mV_per_s_per_e_per_s() * a.power_W;
  return tt.actuator_scale * k * (mr.rate + mr.bias_slope * n.bias_V) + environment_rate(tt, v, n);
}

}  // namespace photocharge::control

// ---- Four realisations at once (lanes::vd) ----------------------------------------------------
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"

namespace photocharge::control {

namespace {
using lanes::vd;
using lanes::vm;
/// The four lanes' rows {a0, a1, a2, a3} (one per realisation) as the columns: out[k] lane l = rows[l][k].
/// Reads 32 bytes from each row (a cell's half, padding included).
inline void transpose4(const void* r0, const void* r1, const void* r2, const void* r3, vd out[4]) {
  vd a, b, c, d;
  __builtin_memcpy(&a, r0, sizeof a);
  __builtin_memcpy(&b, r1, sizeof b);
  __builtin_memcpy(&c, r2, sizeof c);
  __builtin_memcpy(&d, r3, sizeof d);
  const vd ab_even = __builtin_shuffle(a, b, vm{0, 4, 2, 6}), ab_odd = __builtin_shuffle(a, b, vm{1, 5, 3, 7});
  const vd cd_even = __builtin_shuffle(c, d, vm{0, 4, 2, 6}), cd_odd = __builtin_shuffle(c, d, vm{1, 5, 3, 7});
  out[0] = __builtin_shuffle(ab_even, cd_even, vm{0, 1, 4, 5});
  out[1] = __builtin_shuffle(ab_odd, cd_odd, vm{0, 1, 4, 5});
  out[2] = __builtin_shuffle(ab_even, cd_even, vm{2, 3, 6, 7});
  out[3] = __builtin_shuffle(ab_odd, cd_odd, vm{2, 3, 6, 7});
}
inline bool any(vm m) {
  static_assert(lanes::kWidth == 4, "four lanes");
  return (m[0] | m[1] | m[2] | m[3]) != 0;
}
}  // namespace

PhotoemissionPlant::LaneRate PhotoemissionPlant::mode_rate_lanes(vm mode, vd v, vm with_bias, vm active) const {
  LaneRate out{};
  vm scalar = active;  // the lanes the scalar member computes
  if (tabulated_) {
    // mode_rate_per_W's table path: both modes' tables share lo and h.
    const ModeTable& t = tab_[0];
    const double n = static_cast<double>(t.cells.size());
    const vd x = (v - t.lo) * t.inv_h;
    const vm inside = (x >= 0) & (x < n);  // i = floor(x) < cells (NaN: outside)
    const vm i = __builtin_convertvector(inside ? x : vd{}, vm);
    const Cell* row[lanes::kWidth];
    for (int l = 0; l < lanes::kWidth; ++l) row[l] = &tab_[mode[l] == 1 ? 1 : 0].cells[static_cast<std::size_t>(i[l])];
    // A cell's first half (c0 ... c3) and second half (sb0, dsb, exact, padding) as four columns each.
    static_assert(sizeof(Cell) == 64 && offsetof(Cell, sb0) == 32 && offsetof(Cell, exact) == 48 && sizeof(long) == 8, "two halves of 32 bytes");
    vd c[4], b[4];
    transpose4(&row[0]->c0, &row[1]->c0, &row[2]->c0, &row[3]->c0, c);
    transpose4(&row[0]->sb0, &row[1]->sb0, &row[2]->sb0, &row[3]->sb0, b);
    vm exact;
    __builtin_memcpy(&exact, &b[2], sizeof exact);
    const vd u = x - __builtin_convertvector(i, vd);
    const vd u2 = u * u;
    out.rate = (c[0] + u * c[1]) + u2 * (c[2] + u * c[3]);
    out.slope = ((c[1] + u * (2.0 * c[2])) + u2 * (3.0 * c[3])) * t.inv_h;
    out.bias_slope = with_bias ? b[0] + u * b[1] : vd{};
    scalar = active & ~(inside & (exact == 0));
  }
  if (any(scalar))
    for (int l = 0; l < lanes::kWidth; ++l) {
      if (!scalar[l]) continue;
      const ModeRate m = mode_rate_per_W(static_cast<int>(mode[l]), v[l], with_bias[l] != 0);
      out.rate[l] = m.rate;
      out.slope[l] = m.slope;
      out.bias_slope[l] = m.bias_slope;
    }
  return out;
}

void PhotoemissionPlant::actuate_lanes(vd u, vd measured_mV, LaneActuation& a) const {
  // actuate_into: u = 0 leaves the LED off; otherwise the mode that pushes u's way, its power for
  // u at the measured potential, clipped to the cap; a mode that cannot push that way: off and
  // saturated.
  const vm nonzero = u != 0;
  const vm mode = u > 0 ? vm{} : vm{} + 1;
  const vd at_V = measured_mV * kV;
  const LaneRate mr = mode_rate_lanes(mode, at_V, vm{}, nonzero);
  const vd per_W = mr.rate * mV_per_s_per_e_per_s();
  const vm pushes = nonzero & (per_W * u > 0);
  const vd wanted = u / per_W;
  const vd cap = lanes::broadcast<vd>(max_power_W_);
  const vd power = lanes::clamp(wanted, vd{}, cap);
  const vm saturated = wanted > cap;
  a.mode = pushes ? mode : vm{} - 1;
  a.power_W = pushes ? power : vd{};
  a.saturated = pushes ? saturated : nonzero;
  a.u_mV_per_s = pushes ? u : vd{};
  a.applied_mV_per_s = pushes ? (saturated ? per_W * power : u) : vd{};
}

vd PhotoemissionPlant::rk4_lanes(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, vd v, double h, const LaneActuation& a,
                                 vd charging, vd bias_V) const {
  const vm on = (a.mode >= 0) & (a.power_W > 0);
  vd off_step{}, on_step{};
  if (any(~on)) {
    // Plant::rk4_step with derivative() = environment_rate: the LED off.
    const vd k1 = environment_rate_lanes(t0, v, charging);
    const vd k2 = environment_rate_lanes(th, v + 0.5 * h * k1, charging);
    const vd k3 = environment_rate_lanes(th, v + 0.5 * h * k2, charging);
    const vd k4 = environment_rate_lanes(t1, v + h * k3, charging);
    off_step = v + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4);
  }
  if (any(on)) {
    // rk4_step's linearised photocurrent, term by term as there.
    const vd k = mV_per_s_per_e_per_s() * a.power_W;
    const vm bias = bias_V != 0;
    const LaneRate mr = mode_rate_lanes(a.mode, v * kV, bias, on);
    const vd r0 = mr.rate * k;
    const vd s0 = mr.slope * k * kV;
    const vd b0 = bias ? mr.bias_slope * k * bias_V : vd{};
    on_step = linearised_rk4(t0, th, t1, v, h, r0, s0, b0, charging);
  }
  return on ? on_step : off_step;
}

vd PhotoemissionPlant::derivative_lanes(const TimeTerms& tt, vd v, const LaneActuation& a, vd charging, vd bias_V) const {
  const vm on = (a.mode >= 0) & (a.power_W > 0);
  const vd environment = environment_rate_lanes(tt, v, charging);
  if (!any(on)) return environment;
  const vm bias = bias_V != 0;
  const LaneRate mr = mode_rate_lanes(a.mode, v * kV, bias, on);
  const vd k = mV_per_s_per_e_per_s() * a.power_W;
  return on ? tt.actuator_scale * k * (mr.rate + mr.bias_slope * bias_V) + environment : environment;
}

}  // namespace photocharge::control

#pragma GCC diagnostic pop
