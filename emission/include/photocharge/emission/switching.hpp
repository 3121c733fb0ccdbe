#pragma once
// The seed's switching principle (Figs. 3-4), in one place: of the (source, +bias / -bias) modes,
// the one with the largest positive dV/dt charges the TM, the one with the most negative dV/dt
// discharges it, both evaluated at the same operating point and at the power each source would
// run at. PLANT.json (configured LED powers at the operating point) and the photoemission plant
// (the power cap at 0 V) call it with their own powers and potential.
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

}  // namespace photocharge::emission
