#pragma once
// Plants of the closed-loop simulator. State: the true TM potential V in mV; input: the commanded
// rate u in mV/s. A plant turns u into an actuation at each control sample (held until the next)
// and gives dV/dt for the integrator.
#include <limits>
#include <memory>

#include "photocharge/control/lanes.hpp"
#include "photocharge/control/signals.hpp"
#include "photocharge/emission/model.hpp"

namespace photocharge::control {

/// Charging by the space environment and the unknown disturbance, common to every plant:
/// f(t) = e / C (lambda(t) + k_V V) + bias + amplitude sin(2 pi t / period)   [mV/s].
struct Environment {
  Stairs charging_e_per_s;           ///< lambda(t), e/s (cosmic rays, solar particles)
  double charging_slope_e_per_s_per_V = 0;  ///< k_V (LPF measured -30 ... -40 e s^-1 V^-1)
  Sinusoid disturbance_mV_per_s;
  Schedule uv_power, quantum_yield;  ///< scale the actuator: B(t) = B uv(t) qy(t)
  double u_max_mV_per_s = 0;         ///< > 0: |u| delivered at most this (linear plant)
};

struct Actuation {
  double u_mV_per_s = 0;  ///< linear plant: the (clipped) command
  int mode = -1;          ///< photoemission plant: index of the (source, bias) mode, -1 = LED off
  double power_W = 0;
  /// The command the actuator delivers, in the command's units (mV/s): the command itself, or
  /// what the power cap / u_max / a mode that cannot push that way leaves of it.
  double applied_mV_per_s = 0;
  bool saturated = false;  ///< the actuator could not deliver the command
  /// Photoemission plant: the mode's rate per W and its V_TM slope at the measured potential
  /// (V); the step reuses them when the plant's state is that potential (no measurement noise).
  double at_V = std::numeric_limits<double>::quiet_NaN(), rate_per_W = 0, slope_per_W = 0;
};

/// The time-dependent, state-independent terms of dV/dt at one instant, shared by every
/// controller's loop: the actuator's scale uv(t) qy(t) and the environment's rate in mV/s
/// (charging stairs and disturbance).
struct TimeTerms {
  double actuator_scale = 1;
  double environment_mV_per_s = 0;
  /// The environment's left limit at t (differs from environment_mV_per_s only on a charging
  /// stair boundary): the value an integration step that ends at t uses at its end point.
  double environment_left_mV_per_s = 0;
  /// These terms as the end point of a step: the left limits.
  TimeTerms as_step_end() const { return {actuator_scale, environment_left_mV_per_s, environment_left_mV_per_s}; }
};

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"  // vd arguments only inside the simulator's inlined lane kernels
/// The actuation of four realisations (simulate_lanes), lane by lane the fields of Actuation
/// that the step reads: the delivered command and the saturation flag (both plants), the mode
/// (-1: LED off) and the LED power (the photoemission plant).
struct LaneActuation {
  lanes::vd u_mV_per_s{}, applied_mV_per_s{}, power_W{};
  lanes::vm saturated{}, mode{};
};
#pragma GCC diagnostic pop

/// Noise entering the plant during one integration step (held over the step).
struct PlantNoise {
  double charging_e_per_s = 0;
  double bias_V = 0;  ///< electrode-voltage fluctuation
};

/// One RK4 step of a plant whose dV/dt is affine in V and in the command, as the map
/// V(t + h) = P V(t) + G_u u + G_0: the same polynomial in h as the four RK4 stages, its
/// coefficients computed once a step and shared by every controller's loop.
struct AffineStep {
  double P = 1, G_u = 0, G_0 = 0;
  double apply(double v_mV, double u_mV_per_s) const { return P * v_mV + G_u * u_mV_per_s + G_0; }
};

class Plant {
 public:
  virtual ~Plant() = default;
  /// The actuation for command u at a control sample, written into `out` (in place: the
  /// simulator's hot loop reads it back field by field).
  virtual void actuate_into(double t, double u_mV_per_s, double measured_mV, Actuation& out) const = 0;
  Actuation actuate(double t, double u_mV_per_s, double measured_mV) const {
    Actuation a;
    actuate_into(t, u_mV_per_s, measured_mV, a);
    return a;
  }
  /// dV/dt in mV/s, with the time terms evaluated at the same instant.
  virtual double derivative(const TimeTerms& tt, double v_mV, const Actuation& a, const PlantNoise& n) const = 0;
  double derivative(double t, double v_mV, const Actuation& a, const PlantNoise& n) const { return derivative(time_terms(t), v_mV, a, n); }
  TimeTerms time_terms(double t) const;
  /// out[j] = time_terms(t0 + j dt) for j < n, the exponential schedules advanced by
  /// multiplication (Schedule::fill).
  void time_terms_grid(double t0, double dt, std::size_t n, TimeTerms* out) const;
  /// One classical RK4 step of length h with the actuation and noise held, time terms at t,
  /// t + h/2 and t + h. Plants whose dV/dt is affine in V override it with the same arithmetic
  /// done inline.
  virtual double rk4_step(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double v_mV, double h_s, const Actuation& a,
                          const PlantNoise& n) const;
  /// Plants whose RK4 step is an affine map of (V, Actuation::u_mV_per_s) fill `step` for
  /// these time terms and noise and return true; the others return false.
  virtual bool affine_rk4(const TimeTerms&, const TimeTerms&, const TimeTerms&, double, const PlantNoise&, AffineStep&) const {
    return false;
  }
  virtual double capacitance_F() const = 0;
  virtual double nominal_A_per_s() const = 0;  ///< the model a controller assumes by default
  virtual double nominal_B() const = 0;
  /// The part of dV/dt the actuator produced (mV/s), for the observer-error metric.
  virtual double actuator_rate(const TimeTerms& tt, double v_mV, const Actuation& a) const = 0;
  const Environment& environment() const { return env_; }

  /// Environment, disturbance and charging-noise terms of dV/dt, mV/s.
  double environment_rate(const TimeTerms& tt, double v_mV, const PlantNoise& n) const;

 protected:
  explicit Plant(Environment env) : env_(std::move(env)) {}
  /// Call once the capacitance is known: caches e / C in mV/s per (e/s).
  void set_capacitance(double C_F);
  double mV_per_s_per_e_per_s() const { return mV_per_s_per_e_per_s_; }
  Environment env_;
  double mV_per_s_per_e_per_s_ = 0;
};

/// Seed eq. 31: dV/dt = A V + B uv(t) qy(t) u + f(t) (+ k_bias dV_bias for voltage noise).
class LinearPlant final : public Plant {
 public:
  LinearPlant(double A_per_s, double B, double capacitance_F, double bias_sensitivity_mV_per_s_per_V, Environment env);
  void actuate_into(double t, double u, double measured_mV, Actuation& out) const override;
  using Plant::derivative;
  double derivative(const TimeTerms& tt, double v_mV, const Actuation& a, const PlantNoise& n) const override;
  double capacitance_F() const override { return C_; }
  double nominal_A_per_s() const override { return A_; }
  double nominal_B() const override { return B_; }
  double actuator_rate(const TimeTerms& tt, double v_mV, const Actuation& a) const override;
  double rk4_step(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double v_mV, double h_s, const Actuation& a,
                  const PlantNoise& n) const override;
  bool affine_rk4(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double h_s, const PlantNoise& n,
                  AffineStep& step) const override;
  /// The step's polynomial coefficients in z = h alpha, which depend on h only: V' = P V + c0 b0
  /// + ch bh + c1 b1 for the stage inputs b at t, t + h/2, t + h. Computed once a run; the
  /// affine_rk4 overload taking them is the same arithmetic as the one taking h.
  struct Rk4Coefficients {
    double P, c0, ch, c1;
  };
  Rk4Coefficients rk4_coefficients(double h_s) const;
  void affine_rk4(const Rk4Coefficients& k, const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, const PlantNoise& n,
                  AffineStep& step) const;

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"  // vd arguments only inside the simulator's inlined lane kernels
  // The arithmetic of the members above for T = double or lanes::vd (four realisations, each
  // lane the same operations in the same order as a scalar call).
  /// dV/dt for the delivered command u and the noise (charging e/s, bias V).
  template <class T>
  T derivative_of(const TimeTerms& tt, T v_mV, T u_mV_per_s, T charging_e_per_s, T bias_V) const {
    const T environment = tt.environment_mV_per_s + mV_per_s_per_e_per_s_ * (env_.charging_slope_e_per_s_per_V * v_mV / 1e3 + charging_e_per_s);
    return A_ * v_mV + B_ * tt.actuator_scale * u_mV_per_s + environment + k_bias_ * bias_V;
  }
  /// The affine step's G_0 (its P and G_u do not depend on the noise).
  template <class T>
  T affine_G0(const Rk4Coefficients& k, const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, T charging_e_per_s, T bias_V) const {
    const T common = mV_per_s_per_e_per_s_ * charging_e_per_s + k_bias_ * bias_V;
    return k.c0 * t0.environment_mV_per_s + k.ch * th.environment_mV_per_s + k.c1 * t1.environment_mV_per_s + (k.c0 + k.ch + k.c1) * common;
  }
  /// The delivered command for u: clipped to the environment's u_max when it has one.
  template <class T>
  T delivered(T u_mV_per_s) const {
    const double m = env_.u_max_mV_per_s;
    if (m > 0) return lanes::clamp(u_mV_per_s, lanes::broadcast<T>(-m), lanes::broadcast<T>(m));
    return u_mV_per_s;
  }
#pragma GCC diagnostic pop

 private:
  double A_, B_, C_, k_bias_;
};

/// The nonlinear photoemission plant: a commanded rate picks the charging or the discharging
/// mode (seed switching principle: the (source, +-bias) mode with the largest positive, resp.
/// negative, dV/dt at 0 V) and the LED power that gives u at the measured potential, clipped to
/// [0, max_power]; UV ageing and quantum-yield schedules scale the photocurrents.
class PhotoemissionPlant final : public Plant {
 public:
  /// tabulate: the two modes' rates per W tabulated against V_TM (below); false: the model at
  /// every call (the reference the tables are tested against).
  PhotoemissionPlant(std::shared_ptr<const emission::PhotoemissionModel> model, double bias_V, double max_power_W, Environment env,
                     bool tabulate = true);
  /// The same model, bias, power cap, modes and tables as `same` under another environment (no
  /// tabulation: the tables do not depend on the environment).
  PhotoemissionPlant(const PhotoemissionPlant& same, Environment env);
  void actuate_into(double t, double u, double measured_mV, Actuation& out) const override;
  using Plant::derivative;
  double derivative(const TimeTerms& tt, double v_mV, const Actuation& a, const PlantNoise& n) const override;
  double capacitance_F() const override { return model_->capacitance_F(); }
  double nominal_A_per_s() const override { return 0.0; }  // the actuator inverts the photocurrent's V dependence
  double nominal_B() const override { return 1.0; }
  double actuator_rate(const TimeTerms& tt, double v_mV, const Actuation& a) const override;
  /// RK4 with the photocurrent expanded to first order about the step's start (value and exact
  /// slope): within one step V moves by ~h |dV/dt| (micro-volts), so the neglected curvature
  /// term is ~1e-10 of the rate; two model evaluations per step instead of four.
  double rk4_step(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, double v_mV, double h_s, const Actuation& a,
                  const PlantNoise& n) const override;
  /// Largest rates the modes reach at 0 V and full power, mV/s (positive numbers).
  double rho_pos_mV_per_s() const { return rho_pos_; }
  double max_power_W() const { return max_power_W_; }
  /// The charging (> 0) and discharging (< 0) modes' rates in e/s at the power cap, at potential
  /// vtm_V, before ageing and QY drift (multiply by uv(t) qy(t)).
  double charging_mode_rate_at_cap_e_per_s(double vtm_V) const;
  double discharging_mode_rate_at_cap_e_per_s(double vtm_V) const;
  double rho_neg_mV_per_s() const { return rho_neg_; }

  /// The rate per W of LED power of mode 0 (charging) or 1 (discharging) at V_TM, e/s per W, its
  /// slope in V_TM and in the bias (e/s per W per V): from the tables inside their range, else
  /// from the model.
  struct ModeRate {
    double rate, slope, bias_slope;
  };
  ModeRate mode_rate_per_W(int mode, double vtm_V, bool with_bias_slope) const;
  /// Range and node spacing of the tables, V: the rate is linear in the power, so per mode it is
  /// one function of V_TM (and of the bias, fixed per mode); cubic Hermite on exact values and
  /// slopes every 0.25 mV over +-5 V, the bias slope linear (outside, and in the cells that hold a
  /// corner of the rate: the model). Tested against the model (Control.PhotoemissionPlantTables…):
  /// the rate to 1e-10 of the mode's largest rate, the V_TM and bias slopes to 1e-6 of theirs
  /// (measured 3e-12 and 2e-7; the slopes enter only the within-step linearisation and the
  /// bias-noise term).
  static constexpr double kTableHalfRange_V = 5.0, kTableStep_V = 2.5e-4;

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"  // vd arguments only inside the simulator's inlined lane kernels
  // actuate_into, rk4_step and derivative for four realisations (lanes::vd): each lane the
  // scalar member's operations in the same order, its branches taken as selects, so a lane's
  // numbers equal a scalar call's bit for bit (Control.EnsemblesEqualScalarRuns…).
  /// The actuation for the commands u at the measured potentials.
  void actuate_lanes(lanes::vd u_mV_per_s, lanes::vd measured_mV, LaneActuation& out) const;
  /// One step of rk4_step per lane, with the charging and bias noise of each lane.
  lanes::vd rk4_lanes(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, lanes::vd v_mV, double h_s, const LaneActuation& a,
                      lanes::vd charging_e_per_s, lanes::vd bias_V) const;
  /// derivative() per lane.
  lanes::vd derivative_lanes(const TimeTerms& tt, lanes::vd v_mV, const LaneActuation& a, lanes::vd charging_e_per_s, lanes::vd bias_V) const;
#pragma GCC diagnostic pop

 private:
  struct Mode {
    int source;
    double bias_V;
  };
  /// One cell of a table: the cubic Hermite interpolant of the rate in the cell's local
  /// coordinate u in [0, 1), rate = c0 + u (c1 + u (c2 + u c3)), the bias slope sb0 + u dsb; a
  /// cell holding a corner of the rate has exact = 1 (the model there). 64 bytes: one cache line
  /// a lookup.
  struct alignas(64) Cell {
    double c0, c1, c2, c3, sb0, dsb;
    long exact;
  };
  struct ModeTable {
    double lo = 0, h = 1, inv_h = 1;
    std::vector<Cell> cells;
  };
  ModeTable tab_[2];
  bool tabulated_ = false;
#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"
  struct LaneRate {
    lanes::vd rate, slope, bias_slope;
  };
  /// mode_rate_per_W per lane for the lanes in `active` (mode 0 or 1 there; any value in the
  /// others, whose results are unspecified): the table cells of the four lanes loaded and
  /// transposed, the lanes outside the tables or in an exact cell from the scalar member.
  LaneRate mode_rate_lanes(lanes::vm mode, lanes::vd v_V, lanes::vm with_bias_slope, lanes::vm active) const;
  /// environment_rate per lane.
  lanes::vd environment_rate_lanes(const TimeTerms& tt, lanes::vd v_mV, lanes::vd charging_e_per_s) const {
    return tt.environment_mV_per_s + mV_per_s_per_e_per_s_ * (env_.charging_slope_e_per_s_per_V * v_mV / 1e3 + charging_e_per_s);
  }
  /// rk4_step's step with the LED on, for T = double or lanes::vd: the photocurrent r0 (mV/s), its
  /// V_TM slope s0 (1/s) and bias-noise term b0 (mV/s) at the step's start, the charging noise in e/s.
  template <class T>
  T linearised_rk4(const TimeTerms& t0, const TimeTerms& th, const TimeTerms& t1, T v_mV, double h_s, T r0, T s0, T b0,
                   T charging_e_per_s) const;
#pragma GCC diagnostic pop
  /// mode_rate_per_W for a step's actuation, reusing the actuation's own lookup where it applies.
  ModeRate step_rate(const Actuation& a, double v_V, bool with_bias_slope) const;
  std::shared_ptr<const emission::PhotoemissionModel> model_;
  double bias_V_, max_power_W_;
  Mode pos_{-1, 0}, neg_{-1, 0};
  double rho_pos_ = 0, rho_neg_ = 0;
  double g_per_s_ = 0;  ///< e / C k_V in 1/s: dV/dt's V_TM slope from the environment's charging
};

}  // namespace photocharge::control
