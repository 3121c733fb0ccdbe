#pragma once
// Charge controllers. Each samples the measured TM potential every control period and returns
// the commanded rate u (mV/s), held until the next sample. Tracking error e = reference - measured.
#include <limits>
#include <memory>
#include <string>

namespace photocharge::control {

enum class Switching { sign, saturation, tanh };

struct ControllerConfig {
  std::string name, type;  ///< pid | smc | dosmc | super_twisting | mrac | constant
  // pid
  double kp_per_s = 0, ki_per_s2 = 0, kd = 0, derivative_filter_s = 0;
  double u_max_mV_per_s = std::numeric_limits<double>::infinity();
  // smc / dosmc: u = kp e + rho sw(e), rho = rho_pos for e > 0, rho_neg for e < 0 (seed eq. 30)
  double rho_pos_mV_per_s = 0, rho_neg_mV_per_s = 0;
  Switching switching = Switching::sign;
  double boundary_mV = 0;
  // dosmc observer (seed eq. 43)
  double K1_per_s2 = 10000, K2_per_s = 50;
  double model_A_per_s = 0, model_B = 1;  ///< the model the controller assumes
  // super_twisting: u = kp e + k1 sqrt|e| sgn(e) + w, dw/dt = k2 sgn(e)
  double k1_sqrt_mV_per_s = 0, k2_mV_per_s2 = 0;
  // mrac (direct model-reference adaptive control, first-order plant, sign of B known):
  // reference model dVm/dt = am (r - Vm); u = theta_v V + theta_r r + theta_f; with e = V - Vm,
  // d theta_v/dt = -gamma_v sgn(B) e V, d theta_r/dt = -gamma_r sgn(B) e r,
  // d theta_f/dt = -gamma_f sgn(B) e, each minus leakage (theta - theta_0) (sigma modification).
  double am_per_s = 0.5;
  double gamma_v_per_mV2_s2 = 0, gamma_r_per_mV2_s2 = 0, gamma_f_per_s2 = 0, leakage_per_s = 0;
  // constant
  double u_mV_per_s = 0;
};

class Controller {
 public:
  virtual ~Controller() = default;
  /// One sample at time t: returns u for [t, t + dt).
  virtual double update(double t, double dt_s, double reference_mV, double measured_mV) = 0;
  /// DOSMC: the current disturbance estimate f-hat (mV/s); MRAC: -B_model theta_f, the
  /// disturbance its bias parameter cancels; NaN for the others.
  virtual double disturbance_estimate() const { return std::numeric_limits<double>::quiet_NaN(); }
};

/// Throws InputError for an unknown type or an invalid gain.
std::unique_ptr<Controller> make_controller(const ControllerConfig& config);

/// The switching function: sign(e); sat(e / boundary); tanh(e / boundary).
double switching_function(Switching s, double e_mV, double boundary_mV);

}  // namespace photocharge::control
