#include "photocharge/control/controllers.hpp"

#include <algorithm>
#include <cmath>

#include "photocharge/common/error.hpp"

namespace photocharge::control {

double switching_function(Switching s, double e, double phi) {
  switch (s) {
    case Switching::sign: return e > 0 ? 1.0 : e < 0 ? -1.0 : 0.0;
    case Switching::saturation: return phi > 0 ? std::clamp(e / phi, -1.0, 1.0) : (e > 0 ? 1.0 : e < 0 ? -1.0 : 0.0);
    case Switching::tanh: return phi > 0 ? std::tanh(e / phi) : (e > 0 ? 1.0 : e < 0 ? -1.0 : 0.0);
  }
  return 0.0;
}

namespace {

double clip(double u, double umax) { return std::clamp(u, -umax, umax); }

/// PID with a first-order filtered derivative and conditional-integration anti-windup.
class Pid : public Controller {
 public:
  explicit Pid(const ControllerConfig& c) : c_(c) {}
  double update(double, double dt, double r, double y) override {
    const double e = r - y;
    if (first_) {
      e_prev_ = e;
      first_ = false;
    }
    const double raw_d = (e - e_prev_) / dt;
    const double a = c_.derivative_filter_s > 0 ? dt / (c_.derivative_filter_s + dt) : 1.0;
    d_ += a * (raw_d - d_);
    e_prev_ = e;
    const double trial = c_.kp_per_s * e + c_.ki_per_s2 * (integral_ + e * dt) + c_.kd * d_;
    // Integrate only while not pushing further into saturation.
    if (std::abs(trial) <= c_.u_max_mV_per_s || trial * e < 0) integral_ += e * dt;
    return clip(c_.kp_per_s * e + c_.ki_per_s2 * integral_ + c_.kd * d_, c_.u_max_mV_per_s);
  }

 private:
  ControllerConfig c_;
  double integral_ = 0, d_ = 0, e_prev_ = 0;
  bool first_ = true;
};

/// Seed eq. 29-30: u = kp e + rho(e) sw(e).
class Smc : public Controller {
 public:
  explicit Smc(const ControllerConfig& c) : c_(c) {}
  double update(double, double, double r, double y) override { return clip(law(r - y), c_.u_max_mV_per_s); }

 protected:
  double law(double e) const {
    const double rho = e >= 0 ? c_.rho_pos_mV_per_s : c_.rho_neg_mV_per_s;
    return c_.kp_per_s * e + rho * switching_function(c_.switching, e, c_.boundary_mV);
  }
  ControllerConfig c_;
};

/// Seed eqs. 43-44: SMC plus a disturbance observer
///   d f^/dt = K1 (V - V^),  d V^/dt = A V^ + B u_f + f^ + K2 (V - V^),  u_f = u - f^ / B.
class Dosmc : public Smc {
 public:
  explicit Dosmc(const ControllerConfig& c)
      : Smc(c), rate_(std::max({c.K2_per_s, std::sqrt(std::max(0.0, c.K1_per_s2)), std::abs(c.model_A_per_s), 1e-12})) {}
  double update(double, double dt, double r, double y) override {
    if (first_) {
      vhat_ = y;
      first_ = false;
    } else {
      propagate(dt_prev_, y);
    }
    u_f_ = clip(law(r - y) - fhat_ / c_.model_B, c_.u_max_mV_per_s);
    dt_prev_ = dt;
    return u_f_;
  }
  double disturbance_estimate() const override { return fhat_; }

 private:
  /// The observer is linear with the measurement and u_f held over a control period:
  /// x = (f^, V^), dx/dt = M x + w, M = [[0, -K1], [1, A - K2]], w = (K1 y, B u_f + K2 y).
  /// RK4 substeps keeping h * max(K2, sqrt(K1)) <= 0.2, written as x' = Phi x + Gamma w with
  /// Phi, Gamma the RK4 polynomials of M, composed over the substeps once per period length.
  void propagate(double dt, double y) {
    if (dt != map_dt_) build_map(dt);
    const double wf = c_.K1_per_s2 * y, wv = c_.model_B * u_f_ + c_.K2_per_s * y;
    const double f = phi_[0][0] * fhat_ + phi_[0][1] * vhat_ + gam_[0][0] * wf + gam_[0][1] * wv;
    const double v = phi_[1][0] * fhat_ + phi_[1][1] * vhat_ + gam_[1][0] * wf + gam_[1][1] * wv;
    fhat_ = f;
    vhat_ = v;
  }
  /// n classical RK4 steps of dx/dt = M x + w from x = (f, v), w held.
  void rk4(double& f, double& v, double wf, double wv, double dt) const {
    const int n = static_cast<int>(std::clamp(std::ceil(dt * rate_ / 0.2), 1.0, 1e6));  // gains are validated by simulate()
    const double h = dt / n;
    const double a = c_.model_A_per_s - c_.K2_per_s, K1 = c_.K1_per_s2;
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
  /// Columns of Phi and Gamma: the RK4 steps of the unit states and unit inputs.
  void build_map(double dt) {
    for (int j = 0; j < 2; ++j) {
      double f = j == 0, v = j == 1;
      rk4(f, v, 0, 0, dt);
      phi_[0][j] = f;
      phi_[1][j] = v;
      f = v = 0;
      rk4(f, v, j == 0, j == 1, dt);
      gam_[0][j] = f;
      gam_[1][j] = v;
    }
    map_dt_ = dt;
  }
  double rate_;  // fastest observer rate, 1/s
  double fhat_ = 0, vhat_ = 0, u_f_ = 0, dt_prev_ = 0;
  double phi_[2][2] = {}, gam_[2][2] = {}, map_dt_ = -1;
  bool first_ = true;
};

/// Super-twisting (second-order sliding mode): continuous u, no chattering of the command.
class SuperTwisting : public Controller {
 public:
  explicit SuperTwisting(const ControllerConfig& c) : c_(c) {}
  double update(double, double dt, double r, double y) override {
    const double e = r - y;
    const double s = e > 0 ? 1.0 : e < 0 ? -1.0 : 0.0;
    const double u = c_.kp_per_s * e + c_.k1_sqrt_mV_per_s * std::sqrt(std::abs(e)) * s + w_;
    w_ = clip(w_ + c_.k2_mV_per_s2 * s * dt, c_.u_max_mV_per_s);
    return clip(u, c_.u_max_mV_per_s);
  }

 private:
  ControllerConfig c_;
  double w_ = 0;
};

/// Direct MRAC for dV/dt = A V + B u + f with A, B, f unknown and sgn(B) known (Ioannou & Sun,
/// ch. 6; the scheme the seed's reference [Yang2023] applies to charge management). Matching
/// parameters theta_v* = -(A + am) / B, theta_r* = am / B, theta_f* = -f / B make the loop the
/// reference model; the Lyapunov-based laws drive e = V - Vm to zero. The parameters start at
/// the values matching the assumed model (model_A_per_s, model_B, f = 0). Sampled: the
/// reference model is advanced exactly over each control period (r held), the parameters by one
/// Euler step of their laws; adaptation pauses while u is clipped at u_max (no windup).
class Mrac : public Controller {
 public:
  explicit Mrac(const ControllerConfig& c)
      : c_(c),
        sgn_(c.model_B > 0 ? 1.0 : -1.0),
        tv0_(-(c.model_A_per_s + c.am_per_s) / c.model_B),
        tr0_(c.am_per_s / c.model_B),
        tv_(tv0_),
        tr_(tr0_) {}
  double update(double, double dt, double r, double y) override {
    if (first_) {
      vm_ = y;
      first_ = false;
    } else {
      vm_ = r_prev_ + (vm_ - r_prev_) * std::exp(-c_.am_per_s * dt_prev_);
      if (!clipped_) {
        const double e = y - vm_, g = dt_prev_;
        tv_ += g * (-c_.gamma_v_per_mV2_s2 * sgn_ * e * y - c_.leakage_per_s * (tv_ - tv0_));
        tr_ += g * (-c_.gamma_r_per_mV2_s2 * sgn_ * e * r_prev_ - c_.leakage_per_s * (tr_ - tr0_));
        tf_ += g * (-c_.gamma_f_per_s2 * sgn_ * e - c_.leakage_per_s * tf_);
      }
    }
    const double u = tv_ * y + tr_ * r + tf_;
    const double uc = clip(u, c_.u_max_mV_per_s);
    clipped_ = uc != u;
    r_prev_ = r;
    dt_prev_ = dt;
    return uc;
  }
  double disturbance_estimate() const override { return -c_.model_B * tf_; }

 private:
  ControllerConfig c_;
  double sgn_, tv0_, tr0_, tv_, tr_, tf_ = 0;
  double vm_ = 0, r_prev_ = 0, dt_prev_ = 0;
  bool first_ = true, clipped_ = false;
};

class Constant : public Controller {
 public:
  explicit Constant(double u) : u_(u) {}
  double update(double, double, double, double) override { return u_; }

 private:
  double u_;
};

}  // namespace

std::unique_ptr<Controller> make_controller(const ControllerConfig& c) {
  auto nonneg = [&](double v, const char* key) {
    if (!(v >= 0)) throw InputError("controller '" + c.name + "': " + key + " must be >= 0");
  };
  nonneg(c.kp_per_s, "kp_per_s");
  nonneg(c.ki_per_s2, "ki_per_s2");
  nonneg(c.derivative_filter_s, "derivative_filter_s");
  nonneg(c.rho_pos_mV_per_s, "rho_mV_per_s");
  nonneg(c.rho_neg_mV_per_s, "rho_mV_per_s");
  nonneg(c.boundary_mV, "boundary_mV");
  if (!(c.u_max_mV_per_s > 0)) throw InputError("controller '" + c.name + "': u_max_mV_per_s must be positive");
  if (c.type == "pid") return std::make_unique<Pid>(c);
  if (c.type == "smc") return std::make_unique<Smc>(c);
  if (c.type == "dosmc") {
    if (!(c.K1_per_s2 > 0)) throw InputError("controller '" + c.name + "': K1_per_s2 must be positive");
    if (!(c.K2_per_s > c.model_A_per_s)) throw InputError("controller '" + c.name + "': K2_per_s must exceed the model's A_per_s");
    if (c.model_B == 0) throw InputError("controller '" + c.name + "': model_B must be non-zero");
    return std::make_unique<Dosmc>(c);
  }
  if (c.type == "super_twisting") {
    nonneg(c.k1_sqrt_mV_per_s, "k1_sqrt_mV_per_s");
    nonneg(c.k2_mV_per_s2, "k2_mV_per_s2");
    return std::make_unique<SuperTwisting>(c);
  }
  if (c.type == "mrac") {
    if (!(c.am_per_s > 0)) throw InputError("controller '" + c.name + "': am_per_s must be positive");
    nonneg(c.gamma_v_per_mV2_s2, "gamma_v_per_mV2_s2");
    nonneg(c.gamma_r_per_mV2_s2, "gamma_r_per_mV2_s2");
    nonneg(c.gamma_f_per_s2, "gamma_f_per_s2");
    nonneg(c.leakage_per_s, "leakage_per_s");
    if (c.model_B == 0) throw InputError("controller '" + c.name + "': model_B must be non-zero");
    return std::make_unique<Mrac>(c);
  }
  if (c.type == "constant") return std::make_unique<Constant>(c.u_mV_per_s);
  throw InputError("controller '" + c.name + "': unknown type '" + c.type + "' (pid | smc | dosmc | super_twisting | mrac | constant)");
}

}  // namespace photocharge::control
