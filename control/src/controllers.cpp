#include "photocharge/control/controllers.hpp"

#include <algorithm>
#include <cmath>

#include "photocharge/common/error.hpp"

// lanes::vd values are passed only inside the simulator's inlined lane kernels.
#pragma GCC diagnostic ignored "-Wpsabi"

namespace photocharge::control {

namespace {
template <class... F>
struct Overloaded : F... {
  using F::operator()...;
};
template <class... F>
Overloaded(F...) -> Overloaded<F...>;

// Without branches: in a sliding mode the error's sign changes nearly every sample, and a branch
// on it would be mispredicted half the time.
template <class T>
T sgn(T e) {
  return lanes::sign_real(e);
}
template <class T>
T clip(T u, double umax) {
  return lanes::clamp(u, lanes::broadcast<T>(-umax), lanes::broadcast<T>(umax));
}

/// The DOSMC observer's fastest rate (1/s): sets its RK4 substep.
double observer_rate_per_s(const DosmcParams& p) {
  return std::max({p.K2_per_s, std::sqrt(std::max(0.0, p.K1_per_s2)), std::abs(p.model.A_per_s), 1e-12});
}

/// n classical RK4 steps over dt of the observer x = (f, v), dx/dt = M x + w with
/// M = [[0, -K1], [1, A - K2]] and w held; h * rate <= 0.2.
void observer_rk4(const DosmcParams& p, double& f, double& v, double wf, double wv, double dt) {
  const int n = static_cast<int>(std::clamp(std::ceil(dt * observer_rate_per_s(p) / 0.2), 1.0, 1e6));
  const double h = dt / n;
  const double a = p.model.A_per_s - p.K2_per_s, K1 = p.K1_per_s2;
  auto deriv = [&](double fx, double vx, double& df, double& dv) {
    df = -K1 * vx + wf;
    dv = fx + a * vx + wv;
  };
  for (int i = 0; i < n; ++i) {
    double k1f, k1v, k2f, k2v, k3f, k3v, k4f, k4v;
    deriv(f, v, k1f, k1v);
    deriv(f + 0.5 * h * k1f, v + 0.5 * h * k1v, k2f, k2v);
    deriv(f + 0.5 * h * k2f, v + 0.5 * h * k2v, k3f, k3v);
    deriv(f + h * k3f, v + h * k3v, k4f, k4v);
    f += h / 6 * (k1f + 2 * k2f + 2 * k3f + k4f);
    v += h / 6 * (k1v + 2 * k2v + 2 * k3v + k4v);
  }
}

void require(bool ok, const ControllerConfig& c, const std::string& what) {
  if (!ok) throw InputError("controller '" + c.name + "': " + what);
}
void nonneg(double v, const ControllerConfig& c, const char* name) { require(v >= 0, c, std::string(name) + " must be >= 0"); }
void check_sliding(const SlidingLaw& s, const ControllerConfig& c) {
  nonneg(s.kp_per_s, c, "kp_per_s");
  nonneg(s.rho_pos_mV_per_s, c, "rho_pos_mV_per_s");
  nonneg(s.rho_neg_mV_per_s, c, "rho_neg_mV_per_s");
  nonneg(s.boundary_mV, c, "boundary_mV");
  require(s.switching == Switching::sign || s.boundary_mV > 0, c, "saturation and tanh switching need a positive boundary_mV");
}
}  // namespace

template <class T>
T switching_function(Switching s, T e, double phi) {
  switch (s) {
    case Switching::sign: return sgn(e);
    case Switching::saturation: return phi > 0 ? lanes::clamp(e / phi, lanes::broadcast<T>(-1.0), lanes::broadcast<T>(1.0)) : sgn(e);
    case Switching::tanh:
      return phi > 0 ? lanes::each(e / phi, [](double x) { return std::tanh(x); }) : sgn(e);
  }
  return T{};
}

template <class T>
T SlidingLaw::operator()(T e) const {
  const T rho = lanes::select(e >= 0, lanes::broadcast<T>(rho_pos_mV_per_s), lanes::broadcast<T>(rho_neg_mV_per_s));
  return kp_per_s * e + rho * switching_function(switching, e, boundary_mV);
}

std::string_view type_name(const ControlLaw& law) {
  return std::visit(Overloaded{[](const PidParams&) { return std::string_view("pid"); },
                               [](const SmcParams&) { return std::string_view("smc"); },
                               [](const DosmcParams&) { return std::string_view("dosmc"); },
                               [](const SuperTwistingParams&) { return std::string_view("super_twisting"); },
                               [](const MracParams&) { return std::string_view("mrac"); },
                               [](const ConstantParams&) { return std::string_view("constant"); }},
                    law);
}

std::optional<AssumedModel> assumed_model(const ControlLaw& law) {
  if (const auto* d = std::get_if<DosmcParams>(&law)) return d->model;
  if (const auto* m = std::get_if<MracParams>(&law)) return m->model;
  return std::nullopt;
}

Controller::Controller(ControllerConfig config, double control_period_s) : config_(std::move(config)), period_s_(control_period_s) {
  const ControllerConfig& c = config_;
  if (!(period_s_ > 0) || !std::isfinite(period_s_)) throw InputError("control_period_s must be positive and finite");
  require(c.u_max_mV_per_s > 0, c, "u_max_mV_per_s must be positive");
  std::visit(Overloaded{[&](const PidParams& p) {
                          nonneg(p.kp_per_s, c, "kp_per_s");
                          nonneg(p.ki_per_s2, c, "ki_per_s2");
                          require(std::isfinite(p.kd), c, "kd must be finite");
                          nonneg(p.derivative_filter_s, c, "derivative_filter_s");
                        },
                        [&](const SmcParams& p) { check_sliding(p.law, c); },
                        [&](const DosmcParams& p) {
                          check_sliding(p.law, c);
                          require(p.K1_per_s2 > 0, c, "K1_per_s2 must be positive");
                          require(p.K2_per_s > p.model.A_per_s, c, "K2_per_s must exceed the model's A_per_s");
                          require(p.model.B != 0 && std::isfinite(p.model.B), c, "model_B must be non-zero");
                          require(period_s_ * observer_rate_per_s(p) <= 2e4, c,
                                  "observer gains K1, K2 too large to integrate over one control period");
                          // Columns of Phi and Gamma: the RK4 steps of the unit states and unit inputs.
                          for (int j = 0; j < 2; ++j) {
                            double f = j == 0, v = j == 1;
                            observer_rk4(p, f, v, 0, 0, period_s_);
                            phi_[0][j] = f;
                            phi_[1][j] = v;
                            f = v = 0;
                            observer_rk4(p, f, v, j == 0, j == 1, period_s_);
                            gam_[0][j] = f;
                            gam_[1][j] = v;
                          }
                        },
                        [&](const SuperTwistingParams& p) {
                          nonneg(p.kp_per_s, c, "kp_per_s");
                          nonneg(p.k1_sqrt_mV_per_s, c, "k1_sqrt_mV_per_s");
                          nonneg(p.k2_mV_per_s2, c, "k2_mV_per_s2");
                        },
                        [&](const MracParams& p) {
                          require(p.am_per_s > 0, c, "am_per_s must be positive");
                          nonneg(p.gamma_v_per_mV2_s2, c, "gamma_v_per_mV2_s2");
                          nonneg(p.gamma_r_per_mV2_s2, c, "gamma_r_per_mV2_s2");
                          nonneg(p.gamma_f_per_s2, c, "gamma_f_per_s2");
                          nonneg(p.leakage_per_s, c, "leakage_per_s");
                          require(p.model.B != 0 && std::isfinite(p.model.B), c, "model_B must be non-zero");
                        },
                        [&](const ConstantParams& p) { require(std::isfinite(p.u_mV_per_s), c, "u_mV_per_s must be finite"); }},
             c.law);
}

template <class T>
ControllerStateT<T> Controller::initial_state() const {
  using S = ControllerStateT<T>;
  return std::visit(Overloaded{[](const PidParams&) -> S { return PidStateT<T>{}; },
                               [](const SmcParams&) -> S { return StatelessState{}; },
                               [](const DosmcParams&) -> S { return DosmcStateT<T>{}; },
                               [](const SuperTwistingParams&) -> S { return SuperTwistingStateT<T>{}; },
                               [](const MracParams& p) -> S {
                                 // The parameters start at the values matching the assumed model
                                 // (f = 0): theta_v* = -(A + am) / B, theta_r* = am / B.
                                 MracStateT<T> x;
                                 x.theta_v_per_s = lanes::broadcast<T>(-(p.model.A_per_s + p.am_per_s) / p.model.B);
                                 x.theta_r_per_s = lanes::broadcast<T>(p.am_per_s / p.model.B);
                                 return x;
                               },
                               [](const ConstantParams&) -> S { return StatelessState{}; }},
                    config_.law);
}

template <class T>
T Controller::update(ControllerStateT<T>& state, T r, T y) const {
  const double T_s = period_s_, umax = config_.u_max_mV_per_s;
  const T e = r - y;
  return std::visit(
      Overloaded{
          [&](const PidParams& p) -> T {
            // PID with a first-order filtered derivative and conditional-integration anti-windup;
            // the integral includes the current error (docs/physics.md, "Discretisation").
            auto& x = std::get<PidStateT<T>>(state);
            if (!x.started) {
              x.e_prev_mV = e;
              x.started = true;
            }
            const T raw_d = (e - x.e_prev_mV) / T_s;
            const double a = p.derivative_filter_s > 0 ? T_s / (p.derivative_filter_s + T_s) : 1.0;
            x.derivative_mV_per_s += a * (raw_d - x.derivative_mV_per_s);
            x.e_prev_mV = e;
            const T trial = p.kp_per_s * e + p.ki_per_s2 * (x.integral_mV_s + e * T_s) + p.kd * x.derivative_mV_per_s;
            // Integrate only while not pushing further into saturation.
            x.integral_mV_s = lanes::select((lanes::abs(trial) <= umax) | (trial * e < 0), x.integral_mV_s + e * T_s, x.integral_mV_s);
            return clip(p.kp_per_s * e + p.ki_per_s2 * x.integral_mV_s + p.kd * x.derivative_mV_per_s, umax);
          },
          [&](const SmcParams& p) -> T { return clip(p.law(e), umax); },
          [&](const DosmcParams& p) -> T {
            // The observer is linear with the measurement and u_f held over a period; it is
            // advanced over the last period with the newest sample, then u_f is computed
            // (docs/physics.md, "Discretisation"); it starts at the first measurement.
            auto& x = std::get<DosmcStateT<T>>(state);
            if (!x.started) {
              x.vhat_mV = y;
              x.started = true;
            } else {
              const T wf = p.K1_per_s2 * y, wv = p.model.B * x.u_f_mV_per_s + p.K2_per_s * y;
              const T f = phi_[0][0] * x.fhat_mV_per_s + phi_[0][1] * x.vhat_mV + gam_[0][0] * wf + gam_[0][1] * wv;
              const T v = phi_[1][0] * x.fhat_mV_per_s + phi_[1][1] * x.vhat_mV + gam_[1][0] * wf + gam_[1][1] * wv;
              x.fhat_mV_per_s = f;
              x.vhat_mV = v;
            }
            x.u_f_mV_per_s = clip(p.law(e) - x.fhat_mV_per_s / p.model.B, umax);
            return x.u_f_mV_per_s;
          },
          [&](const SuperTwistingParams& p) -> T {
            auto& x = std::get<SuperTwistingStateT<T>>(state);
            const T s = sgn(e);
            const T u = p.kp_per_s * e + p.k1_sqrt_mV_per_s * lanes::sqrt(lanes::abs(e)) * s + x.w_mV_per_s;
            x.w_mV_per_s = clip(x.w_mV_per_s + p.k2_mV_per_s2 * s * T_s, umax);
            return clip(u, umax);
          },
          [&](const MracParams& p) -> T {
            // Sampled: the reference model is advanced exactly over each period (r held), the
            // parameters by one Euler step of their laws; adaptation pauses while u is clipped.
            auto& x = std::get<MracStateT<T>>(state);
            const double sg = p.model.B > 0 ? 1.0 : -1.0;
            if (!x.started) {
              x.vm_mV = y;
              x.started = true;
            } else {
              x.vm_mV = x.r_prev_mV + (x.vm_mV - x.r_prev_mV) * std::exp(-p.am_per_s * T_s);
              const T em = y - x.vm_mV;
              const double tv0 = -(p.model.A_per_s + p.am_per_s) / p.model.B, tr0 = p.am_per_s / p.model.B;
              const T tv = x.theta_v_per_s + T_s * (-p.gamma_v_per_mV2_s2 * sg * em * y - p.leakage_per_s * (x.theta_v_per_s - tv0));
              const T tr = x.theta_r_per_s + T_s * (-p.gamma_r_per_mV2_s2 * sg * em * x.r_prev_mV - p.leakage_per_s * (x.theta_r_per_s - tr0));
              const T tf = x.theta_f_mV_per_s + T_s * (-p.gamma_f_per_s2 * sg * em - p.leakage_per_s * x.theta_f_mV_per_s);
              x.theta_v_per_s = lanes::select(x.clipped, x.theta_v_per_s, tv);
              x.theta_r_per_s = lanes::select(x.clipped, x.theta_r_per_s, tr);
              x.theta_f_mV_per_s = lanes::select(x.clipped, x.theta_f_mV_per_s, tf);
            }
            const T u = x.theta_v_per_s * y + x.theta_r_per_s * r + x.theta_f_mV_per_s;
            const T uc = clip(u, umax);
            x.clipped = uc != u;
            x.r_prev_mV = r;
            return uc;
          },
          [&](const ConstantParams& p) -> T { return lanes::broadcast<T>(p.u_mV_per_s); }},
      config_.law);
}

template <class T>
void Controller::applied(ControllerStateT<T>& state, T commanded, T delivered) const {
  if (auto* x = std::get_if<DosmcStateT<T>>(&state)) x->u_f_mV_per_s = delivered;
  if (auto* x = std::get_if<MracStateT<T>>(&state)) x->clipped = x->clipped | (delivered != commanded);
}

template <class T>
T Controller::disturbance_estimate(const ControllerStateT<T>& state) const {
  if (const auto* x = std::get_if<DosmcStateT<T>>(&state)) return x->fhat_mV_per_s;
  if (const auto* x = std::get_if<MracStateT<T>>(&state)) return -std::get<MracParams>(config_.law).model.B * x->theta_f_mV_per_s;
  return lanes::broadcast<T>(std::numeric_limits<double>::quiet_NaN());
}

// The scalar instantiations (the simulator's unity build instantiates lanes::vd where it is used).
template double switching_function<double>(Switching, double, double);
template double SlidingLaw::operator()<double>(double) const;
template ControllerStateT<double> Controller::initial_state<double>() const;
template double Controller::update<double>(ControllerStateT<double>&, double, double) const;
template void Controller::applied<double>(ControllerStateT<double>&, double, double) const;
template double Controller::disturbance_estimate<double>(const ControllerStateT<double>&) const;

}  // namespace photocharge::control
