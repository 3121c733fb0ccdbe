#pragma once
// Physical constants (CODATA 2018 exact values; eps0 CODATA 2018 recommended) and unit scales.
#include <numbers>
#include <string_view>

namespace photocharge::units {

inline constexpr double planck_J_s = 6.62607015e-34;
inline constexpr double speed_of_light_m_per_s = 299792458.0;
inline constexpr double elementary_charge_C = 1.602176634e-19;
inline constexpr double epsilon0_F_per_m = 8.8541878128e-12;
inline constexpr double pi = std::numbers::pi;

inline constexpr double mm = 1e-3;
inline constexpr double nm = 1e-9;
inline constexpr double pF = 1e-12;
inline constexpr double nW = 1e-9;
inline constexpr double mV = 1e-3;

/// Photon energy in J at a vacuum wavelength in nm.
inline constexpr double photon_energy_J(double wavelength_nm) {
  return planck_J_s * speed_of_light_m_per_s / (wavelength_nm * nm);
}

/// Length unit name ("m", "cm", "mm", "um") to metres; returns 0 for an unknown name.
inline constexpr double length_unit_m(std::string_view name) {
  if (name == "m") return 1.0;
  if (name == "cm") return 1e-2;
  if (name == "mm") return 1e-3;
  if (name == "um") return 1e-6;
  return 0.0;
}

}  // namespace photocharge::units
