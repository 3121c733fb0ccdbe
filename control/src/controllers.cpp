#include "photocharge/control/controllers.hpp"

#include <algorithm>
#include <cmath>

#include "photocharge/common/error.hpp"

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
double sgn(double e) { return static_cast<double>(static_cast<int>(e > 0) - static_cast<int>(e < 0)); }
double clip(double u, double umax) { return std::clamp(u, -umax, umax); }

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

double switching_function(Switching s, double e, double phi) {
  switch (s) {
    case Switching::sign: return sgn(e);
    case Switching::saturation: return phi > 0 ? std::clamp(e / phi, -1.0, 1.0) : sgn(e);
    case Switching::tanh: return phi > 0 ? std::tanh(e / phi) : sgn(e);
  }
  return 0.0;
}

double SlidingLaw::operator()(double e) const {
  const double rhos[2] = {rho_neg_mV_per_s, rho_pos_mV_per_s};
  const double rho = rhos[e >= 0];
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

ControllerState Controller::initial_state() const {
  return std::visit(Overloaded{[](const PidParams&) -> ControllerState { return PidState{}; },
                               [](const SmcParams&) -> ControllerState { return StatelessState{}; },
                               [](const DosmcParams&) -> ControllerState { return DosmcState{}; },
                               [](const SuperTwistingParams&) -> ControllerState { return SuperTwistingState{}; },
                               [](const MracParams& p) -> ControllerState {
                                 // The parameters start at the values matching the assumed model
                                 // (f = 0): theta_v* = -(A + am) / B, theta_r* = am / B.
                                 MracState x;
                                 x.theta_v_per_s = -(p.model.A_per_s + p.am_per_s) / p.model.B;
                                 x.theta_r_per_s = p.am_per_s / p.model.B;
                                 return x;
                               },
                               [](const ConstantParams&) -> ControllerState { return StatelessState{}; }},
                    config_.law);
}

double Controller::update(ControllerState& state, double r, double y) const {
  const double T = period_s_, umax = config_.u_max_mV_per_s;
  const double e = r - y;
  return std::visit(
      Overloaded{
          [&](const PidParams& p) {
            // PID with a first-order filtered derivative and conditional-integration anti-windup;
            // the integral includes the current error (docs/physics.md, "Discretisation").
            auto& x = std::get<PidState>(state);
            if (!x.started) {
              x.e_prev_mV = e;
              x.started = true;
            }
            const double raw_d = (e - x.e_prev_mV) / T;
            const double a = p.derivative_filter_s > 0 ? T / (p.derivative_filter_s + T) : 1.0;
            x.derivative_mV_per_s += a * (raw_d - x.derivative_mV_per_s);
            x.e_prev_mV = e;
            const double trial = p.kp_per_s * e + p.ki_per_s2 * (x.integral_mV_s + e * T) + p.kd * x.derivative_mV_per_s;
            // Integrate only while not pushing further into saturation.
            if (std::abs(trial) <= umax || trial * e < 0) x.integral_mV_s += e * T;
            return clip(p.kp_per_s * e + p.ki_per_s2 * x.integral_mV_s + p.kd * x.derivative_mV_per_s, umax);
          },
          [&](const SmcParams& p) { return clip(p.law(e), umax); },
          [&](const DosmcParams& p) {
            // The observer is linear with the measurement and u_f held over a period; it is
            // advanced over the last period with the newest sample, then u_f is computed
            // (docs/physics.md, "Discretisation"); it starts at the first measurement.
            auto& x = std::get<DosmcState>(state);
            if (!x.started) {
              x.vhat_mV = y;
              x.started = true;
            } else {
              const double wf = p.K1_per_s2 * y, wv = p.model.B * x.u_f_mV_per_s + p.K2_per_s * y;
              const double f = phi_[0][0] * x.fhat_mV_per_s + phi_[0][1] * x.vhat_mV + gam_[0][0] * wf + gam_[0][1] * wv;
              const double v = phi_[1][0] * x.fhat_mV_per_s + phi_[1][1] * x.vhat_mV + gam_[1][0] * wf + gam_[1][1] * wv;
              x.fhat_mV_per_s = f;
              x.vhat_mV = v;
            }
            x.u_f_mV_per_s = clip(p.law(e) - x.fhat_mV_per_s / p.model.B, umax);
            return x.u_f_mV_per_s;
          },
          [&](const SuperTwistingParams& p) {
            auto& x = std::get<SuperTwistingState>(state);
            const double s = sgn(e);
            const double u = p.kp_per_s * e + p.k1_sqrt_mV_per_s * std::sqrt(std::abs(e)) * s + x.w_mV_per_s;
            x.w_mV_per_s = clip(x.w_mV_per_s + p.k2_mV_per_s2 * s * T, umax);
            return clip(u, umax);
          },
          [&](const MracParams& p) {
            // Sampled: the reference model is advanced exactly over each period (r held), the
            // parameters by one Euler step of their laws; adaptation pauses while u is clipped.
            auto& x = std::get<MracState>(state);
            const double sg = p.model.B > 0 ? 1.0 : -1.0;
            if (!x.started) {
              x.vm_mV = y;
              x.started = true;
            } else {
              x.vm_mV = x.r_prev_mV + (x.vm_mV - x.r_prev_mV) * std::exp(-p.am_per_s * T);
              if (!x.clipped) {
                const double em = y - x.vm_mV;
                const double tv0 = -(p.model.A_per_s + p.am_per_s) / p.model.B, tr0 = p.am_per_s / p.model.B;
                x.theta_v_per_s += T * (-p.gamma_v_per_mV2_s2 * sg * em * y - p.leakage_per_s * (x.theta_v_per_s - tv0));
                x.theta_r_per_s += T * (-p.gamma_r_per_mV2_s2 * sg * em * x.r_prev_mV - p.leakage_per_s * (x.theta_r_per_s - tr0));
                x.theta_f_mV_per_s += T * (-p.gamma_f_per_s2 * sg * em - p.leakage_per_s * x.theta_f_mV_per_s);
              }
            }
            const double u = x.theta_v_per_s * y + x.theta_r_per_s * r + x.theta_f_mV_per_s;
            const double uc = clip(u, umax);
            x.clipped = uc != u;
            x.r_prev_mV = r;
            return uc;
          },
          [&](const ConstantParams& p) { return p.u_mV_per_s; }},
      config_.law);
}

void Controller::applied(ControllerState& state, double commanded, double delivered) const {
  if (auto* x = std::get_if<DosmcState>(&state)) x->u_f_mV_per_s = delivered;
  if (auto* x = std::get_if<MracState>(&state)) x->clipped = x->clipped || delivered != commanded;
}

double Controller::disturbance_estimate(const ControllerState& state) const {
  if (const auto* x = std::get_if<DosmcState>(&state)) return x->fhat_mV_per_s;
  if (const auto* x = std::get_if<MracState>(&state)) return -std::get<MracParams>(config_.law).model.B * x->theta_f_mV_per_s;
  return std::numeric_limits<double>::quiet_NaN();
}

}  // namespace photocharge::control
