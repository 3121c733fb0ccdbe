#pragma once
// Charge controllers. Each samples the measured TM potential every control period T and returns
// the commanded rate u (mV/s), held until the next sample. Tracking error e = reference - measured.
//
// Drake's rule (STYLE.md): a controller's parameters are one typed struct per law, its state is
// an explicit value, and the step is a const function of (parameters, state, sample). A
// Controller owns no mutable state; the simulator keeps one ControllerState per loop.
#include <limits>
#include <optional>
#include <string>
#include <string_view>
#include <variant>

#include "photocharge/control/lanes.hpp"

namespace photocharge::control {

enum class Switching { sign, saturation, tanh };

/// The switching function: sign(e); sat(e / boundary); tanh(e / boundary). T: double, or
/// lanes::vd for four realisations at once (lane by lane the same arithmetic).
template <class T>
T switching_function(Switching s, T e_mV, double boundary_mV);

/// Seed eqs. 29-30: u = kp e + rho(e) sw(e), rho = rho_pos for e > 0, rho_neg for e < 0.
struct SlidingLaw {
  double kp_per_s = 0, rho_pos_mV_per_s = 0, rho_neg_mV_per_s = 0;
  Switching switching = Switching::sign;
  double boundary_mV = 0;  ///< boundary layer of saturation / tanh switching
  template <class T>
  T operator()(T e_mV) const;
};

/// The first-order model dV/dt = A V + B u + f a controller assumes.
struct AssumedModel {
  double A_per_s = 0, B = 1;
};

/// u = kp e + ki ∫e + kd de/dt, derivative through a first-order filter of time constant
/// derivative_filter_s, conditional-integration anti-windup at u_max.
struct PidParams {
  double kp_per_s = 0, ki_per_s2 = 0, kd = 0, derivative_filter_s = 0;
};
struct SmcParams {
  SlidingLaw law;
};
/// Seed eqs. 43-44: the sliding law plus the disturbance observer
///   d f^/dt = K1 (V - V^),  d V^/dt = A V^ + B u_f + f^ + K2 (V - V^),  u_f = u - f^ / B.
struct DosmcParams {
  SlidingLaw law;
  AssumedModel model;
  double K1_per_s2 = 10000, K2_per_s = 50;
};
/// Second-order sliding mode: u = kp e + k1 sqrt|e| sgn(e) + w, dw/dt = k2 sgn(e).
struct SuperTwistingParams {
  double kp_per_s = 0, k1_sqrt_mV_per_s = 0, k2_mV_per_s2 = 0;
};
/// Direct model-reference adaptive control of a first-order plant with sgn(B) known: reference
/// model dVm/dt = am (r - Vm); u = theta_v V + theta_r r + theta_f; with e = V - Vm,
/// d theta_v/dt = -gamma_v sgn(B) e V, d theta_r/dt = -gamma_r sgn(B) e r,
/// d theta_f/dt = -gamma_f sgn(B) e, each minus leakage (theta - theta_0) (sigma modification).
struct MracParams {
  AssumedModel model;
  double am_per_s = 0.5;
  double gamma_v_per_mV2_s2 = 0, gamma_r_per_mV2_s2 = 0, gamma_f_per_s2 = 0, leakage_per_s = 0;
};
/// Open loop: u constant.
struct ConstantParams {
  double u_mV_per_s = 0;
};

using ControlLaw = std::variant<PidParams, SmcParams, DosmcParams, SuperTwistingParams, MracParams, ConstantParams>;

struct ControllerConfig {
  std::string name;
  ControlLaw law;
  double u_max_mV_per_s = std::numeric_limits<double>::infinity();  ///< |u| is clipped to this
};

/// "pid" | "smc" | "dosmc" | "super_twisting" | "mrac" | "constant".
std::string_view type_name(const ControlLaw& law);
/// The model the controller assumes (dosmc, mrac), whose disturbance it estimates; none otherwise.
std::optional<AssumedModel> assumed_model(const ControlLaw& law);

// The state of each law, explicit. `started` is false until the first sample (every lane of an
// ensemble starts at the same sample). T: double, or lanes::vd (four realisations).
template <class T = double>
struct PidStateT {
  T integral_mV_s{}, derivative_mV_per_s{}, e_prev_mV{};
  bool started = false;
};
template <class T = double>
struct DosmcStateT {
  T fhat_mV_per_s{}, vhat_mV{}, u_f_mV_per_s{};
  bool started = false;
};
template <class T = double>
struct SuperTwistingStateT {
  T w_mV_per_s{};
};
template <class T = double>
struct MracStateT {
  T theta_v_per_s{}, theta_r_per_s{}, theta_f_mV_per_s{}, vm_mV{}, r_prev_mV{};
  bool started = false;
  lanes::mask_t<T> clipped{};
};
struct StatelessState {};
template <class T = double>
using ControllerStateT = std::variant<StatelessState, PidStateT<T>, DosmcStateT<T>, SuperTwistingStateT<T>, MracStateT<T>>;
using PidState = PidStateT<double>;
using DosmcState = DosmcStateT<double>;
using SuperTwistingState = SuperTwistingStateT<double>;
using MracState = MracStateT<double>;
using ControllerState = ControllerStateT<double>;

class Controller {
 public:
  /// Validates the parameters for the control period (throws InputError naming the parameter,
  /// e.g. "K1_per_s2 must be positive") and precomputes the DOSMC observer's one-period map.
  Controller(ControllerConfig config, double control_period_s);
  const ControllerConfig& config() const { return config_; }
  double control_period_s() const { return period_s_; }
  template <class T = double>
  ControllerStateT<T> initial_state() const;
  /// One sample: returns u for [t, t + T) and advances `state` (the only thing that changes).
  /// T = lanes::vd: four realisations' samples, each lane the arithmetic of a scalar call.
  template <class T = double>
  T update(ControllerStateT<T>& state, T reference_mV, T measured_mV) const;
  /// After the plant has acted on the sample's command: what it delivered (mV/s). Anti-windup:
  /// the DOSMC observer is driven by the delivered input instead of the command (a command the
  /// actuator cannot deliver would otherwise be read as a disturbance, and f^ would wind up);
  /// MRAC pauses its adaptation over the period as it does at its own u_max. No-op otherwise.
  template <class T = double>
  void applied(ControllerStateT<T>& state, T commanded_mV_per_s, T delivered_mV_per_s) const;
  /// DOSMC: the disturbance estimate f^ (mV/s); MRAC: -B_model theta_f, the disturbance its
  /// bias parameter cancels; NaN for the others.
  template <class T = double>
  T disturbance_estimate(const ControllerStateT<T>& state) const;

 private:
  ControllerConfig config_;
  double period_s_;
  double phi_[2][2] = {}, gam_[2][2] = {};  // DOSMC observer over one period: x' = Phi x + Gamma w
};

}  // namespace photocharge::control
