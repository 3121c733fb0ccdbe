#pragma once
// Closed-loop simulation: fixed-step RK4 of the plant, controllers sampling the measured potential
// and holding their output for the control period, one noise realisation shared by all controllers
// (each runs its own loop on its own copy of the plant state), decimated time series, metrics.
#include <atomic>
#include <limits>
#include <string>
#include <vector>

#include "photocharge/control/controllers.hpp"
#include "photocharge/control/plant.hpp"
#include "photocharge/control/signals.hpp"

namespace photocharge::control {

struct SimulationConfig {
  double duration_s = 9000, step_s = 1e-3, control_period_s = 1e-3, record_period_s = 1.0;
  uint64_t seed = 1;
  Reference reference;
  double settle_band_mV = 0.1;
  /// A loop whose |V_TM| exceeds this (or turns non-finite) has diverged: it is stopped there,
  /// recorded as NaN from then on and its error metrics are NaN; the other loops run on.
  double divergence_limit_mV = 1e6;
  double shot_noise_e_per_s_rtHz = 0;   ///< charging-rate noise, one-sided ASD
  double charge_noise_fC_rtHz = 0;      ///< charge-measurement noise
  double voltage_noise_uV_rtHz = 0;     ///< electrode-voltage fluctuation
};

struct ControllerMetrics {
  std::string name, type;
  double steady_error_max_mV = 0, steady_error_rms_mV = 0;  ///< true potential, 2nd half of every hold
  double steady_error_mean_mV = 0;
  double settling_time_s = std::numeric_limits<double>::quiet_NaN();  ///< mean over steps that settle
  int steps = 0, settled_steps = 0;
  /// Step response of each hold whose level differs from the previous one (true potential):
  /// 10-90 % rise time (mean over the steps that reach 90 %) and overshoot beyond the new level
  /// in % of the step (mean and maximum over the steps).
  double rise_time_s = std::numeric_limits<double>::quiet_NaN();
  double overshoot_percent = std::numeric_limits<double>::quiet_NaN(), overshoot_max_percent = 0;
  double iae_mV_s = 0, ise_mV2_s = 0, control_effort_mV = 0, switches_per_s = 0;
  /// Fraction of the control samples whose command the actuator could not deliver (power cap,
  /// u_max, or no mode pushing that way) or that sat at the controller's own u_max.
  double saturated_fraction = 0;
  double observer_error_rms_mV_per_s = std::numeric_limits<double>::quiet_NaN();  ///< DOSMC, MRAC: f - f^
  double diverged_at_s = std::numeric_limits<double>::quiet_NaN();  ///< NaN: did not diverge
  bool diverged() const { return diverged_at_s == diverged_at_s; }
};

struct ControllerSeries {
  std::vector<double> vtm_mV, u_mV_per_s, error_mV, fhat_mV_per_s;
};

struct SimulationResult {
  std::vector<double> t_s, reference_mV, charging_e_per_s, uv_power, quantum_yield;
  std::vector<ControllerSeries> series;
  std::vector<ControllerMetrics> metrics;
};

/// Validates the configuration (positive steps, control period a whole number of steps, ...)
/// and throws InputError; a loop that diverges is stopped and flagged (ControllerMetrics::
/// diverged_at_s); throws Interrupted when *stop is set.
SimulationResult simulate(const Plant& plant, const SimulationConfig& config, const std::vector<ControllerConfig>& controllers,
                          const std::atomic<bool>* stop = nullptr);

/// The instructions simulate_lanes runs its lanes on: AVX2 where the CPU has it (automatic), or
/// SSE2 pairs (any x86-64). Both give the same numbers.
enum class LaneInstructions { automatic, sse2 };

/// The realisations of an ensemble: result i is simulate() with config.seed = seeds[i], bit for
/// bit. The linear and the photoemission plant run four seeds at a time in lock-step, one per
/// SIMD lane (AVX2 where the CPU has it, SSE2 otherwise: lanes::vd), sharing the time terms, the
/// reference schedule and the step bookkeeping, the four seeds' noise drawn together (the
/// photoemission plant's mode tables read for the four lanes at once, a lane outside the tables
/// or in a cell that holds a corner of the rate from the model); a seed in which a loop diverges
/// is run again alone (a scalar run stops a diverged loop where it diverged). A plant of the
/// caller's own runs one seed at a time. Throws as simulate() does.
std::vector<SimulationResult> simulate_lanes(const Plant& plant, const SimulationConfig& config,
                                             const std::vector<ControllerConfig>& controllers, const std::vector<uint64_t>& seeds,
                                             const std::atomic<bool>* stop = nullptr,
                                             LaneInstructions instructions = LaneInstructions::automatic);

/// The instruction set simulate_lanes uses on this CPU for that choice: "avx2" or "sse2".
const char* lanes_instruction_set(LaneInstructions instructions = LaneInstructions::automatic);

}  // namespace photocharge::control
