#pragma once
// The seed's switching principle (Figs. 3-4), in one place: of the (source, +bias / -bias) modes,
// the one with the largest positive dV/dt charges the TM, the one with the most negative dV/dt
// discharges it, both evaluated at the same operating point and at the power each source would
// run at. PLANT.json (configured LED powers at the operating point) and the photoemission plant
// (the power cap at 0 V) call it with their own powers and potential.
#include <optional>
#include <string>
#include <vector>

#include "photocharge/emission/model.hpp"

namespace photocharge::emission {

struct ModeChoice {
  int source = -1;            ///< -1: no mode pushes this way
  double bias_V = 0;
  double dvdt_V_per_s = 0;    ///< at the operating point and the given power
};

struct SwitchingModes {
  ModeChoice charging;     ///< largest dV/dt > 0
  ModeChoice discharging;  ///< most negative dV/dt < 0
};

/// `power_W[s]` is the power source s would run at; a negative power leaves the source out.
/// Modes are tried source by source, +bias before -bias; the first of equal rates wins.
SwitchingModes choose_switching_modes(const PhotoemissionModel& model, const std::vector<double>& power_W, double bias_V, double vtm_V);

/// One (source, bias) mode at the operating point: its linearisation (seed eqs. 13-19) and the
/// stable equilibrium nearest the operating point within +-20 V (none if there is none).
struct ActuatorMode {
  std::string source;
  double bias_V = 0, power_nW = 0;
  Linearization lin;
  std::optional<double> equilibrium_V;
  double rate_e_per_s_per_nW = 0;
};

/// The actuator a controller sees (PLANT.json's content): every mode of every configured
/// source at +-bias_V, the switching principle's choice among them at the configured powers,
/// rho+- (the chosen modes' |dV/dt|, mV/s) and k_p (the mean of -A_TM over the chosen modes).
struct ActuatorSummary {
  double capacitance_pF = 0;
  double operating_point_V = 0;
  std::vector<ActuatorMode> modes;
  int positive_mode = -1, negative_mode = -1;  ///< indices into modes (-1: none)
  double rho_pos_mV_per_s = 0, rho_neg_mV_per_s = 0, k_p_per_s = 0;
  CouplingSummary coupling;  ///< how the TM's potential follows the electrodes in this model
};

/// The actuator summary at the operating point vtm0_V, for the sources config.source_power_W names.
ActuatorSummary summarize_actuator(const PhotoemissionModel& model, const EmissionConfig& config, double vtm0_V);

}  // namespace photocharge::emission
