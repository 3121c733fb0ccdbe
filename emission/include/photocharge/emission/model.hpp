#pragma once
// The photoemission model of DESIGN.md (source paper eqs. 1-12 with the spectrum kept): per
// TM-housing pair and per wavelength bin, photoelectrons emitted by the TM and by the housing
// surface cross the gap if they beat the potential barrier; the net flow charges the TM.
//   rate (e/s) = sum_k [N_TM->k - N_k->TM],  dV_TM/dt = e rate / C_T.
// Electrode potentials: bias_pos +bias_V, bias_neg -bias_V, sensing and ground 0, injection
// dc + A sin(phi), the rate averaged exactly over phi.
// The TM's coupling to the electrodes (tm_coupling = capacitive): with charge Q the TM sits at
//   V_TM = Q / C_T + sum_k (C_k / C_T) V_k,
// so the model's potential argument vtm_V is the charge's share Q / C_T (what the controllers
// hold at zero; the TM's potential with every electrode at 0 V) and every pair sees the TM at
// vtm_V + (kappa_pos - kappa_neg) bias + kappa_inj (dc + A sin phi), kappa_x = sum over the
// electrodes of role x of C_k / C_T. tm_coupling = none is the seed's eq. 12 (V_TM = Q / C_T).
#include <array>
#include <map>
#include <optional>
#include <string>
#include <vector>

#include "photocharge/emission/escape.hpp"
#include "photocharge/geometry/absorption_table.hpp"

namespace photocharge::emission {

/// How the quantum yield depends on the photon energy: constant (the seed's), Fowler's
/// Y0 ((h nu - phi) / (h nu_ref - phi))^2 above threshold and 0 below, or a table of relative
/// yields against wavelength scaled so that the yield at the reference is quantum_yield.
enum class YieldModel { constant, fowler, table };

struct SurfaceEmission {
  double quantum_yield = 0;     ///< electrons per absorbed photon (at the reference wavelength)
  double work_function_eV = 4.2;
  YieldModel yield_model = YieldModel::constant;
  /// Where quantum_yield holds; absent: each source's center_nm.
  std::optional<double> yield_reference_nm;
  std::vector<double> yield_table_nm, yield_table_relative;  ///< table: strictly increasing wavelengths, relative yields >= 0
  std::string yield_table_name;                              ///< the table's file, for messages
  /// The electrons' energy and angle distributions (escape.hpp); peak_fraction absent: the
  /// configuration's (EmissionConfig::peak_fraction).
  EnergyDistribution energy_distribution = EnergyDistribution::triangular;
  AngularDistribution angular_distribution = AngularDistribution::normal;
  std::optional<double> peak_fraction;
  double temperature_K = 293.15;

  /// The yield for a photon of wavelength lambda_nm from a source centred at center_nm.
  /// Throws InputError when the model cannot be evaluated there (outside the table, the
  /// reference at or below the work function) or when the yield there exceeds 1 electron per
  /// photon.
  double yield_at(double lambda_nm, double center_nm) const;
  /// The same without the bound of 1.
  double yield_unbounded(double lambda_nm, double center_nm) const;
  bool same_yield(const SurfaceEmission& o) const;
  static SurfaceEmission with_yield(double qy) {
    SurfaceEmission s;
    s.quantum_yield = qy;
    return s;
  }
  /// The escape spec with the configuration's peak fraction where the surface sets none.
  EscapeSpec escape(double default_peak_fraction) const;
};

enum class TmCoupling { none, capacitive };

/// Rates traced through the sensor's field by `photocharge electrons` (its rates.csv and
/// electrons.json), the plant of `transport = "field"`: per source, for the bias at +bias_V and
/// -bias_V, the TM's net rate per watt of the source's light against V_TM on a grid.
struct TracedRates {
  std::string path;                  ///< the rates.csv, for messages
  double bias_V = 0;                 ///< the bias magnitude they were traced at
  std::vector<double> vtm_V;         ///< increasing, at least 2 points
  std::map<std::string, std::array<std::vector<double>, 2>> rate_per_W, stderr_per_W;  ///< source -> {+bias, -bias}
  /// |rate(h) - rate(2h)| per W, the field's two resolutions (empty: rates traced without a coarse field).
  std::map<std::string, std::array<std::vector<double>, 2>> discretisation_per_W;
  std::map<std::string, double> tm_emission_per_W, housing_emission_per_W;             ///< electrons/s per W (every site)
  /// What they were traced from (electrons.json's provenance): the SHA-256 of the absorption
  /// table's numbers, of the emission settings the rates depend on, of FIELD.json's bytes.
  std::string absorption_sha256, emission_sha256, field_sha256;
};

/// The photoelectron tracing of `photocharge electrons` ([electrons]).
/// What a landing electron does at a surface ([electrons.reflection]; photoelectrons/surface.hpp):
/// the law's name (none, constant, furman_pivi, clean, step), the constant law's probabilities per
/// impact and the elastic direction (specular or Lambertian).
struct ElectronReflection {
  std::string model = "none";
  double elastic = 0, rediffused = 0;
  double secondary_yield = 0;  ///< constant: true secondaries per impact above the work function
  bool specular = true;
  bool operator==(const ElectronReflection&) const = default;
};

struct ElectronSettings {
  long long electrons = 200000;       ///< per source
  int phases = 16;                    ///< drive phases averaged (electron i at phase i mod phases)
  double drive_frequency_Hz = 1e5;    ///< the injection drive's (the transit-time check)
  unsigned long long seed = 1;
  /// The emission sites: the absorptions of each source's first site_photons photons (0: all of
  /// the table's), each surface's weight scaled to the table's absorbed power on it.
  long long site_photons = 200000;
  /// The planar model's escape per electron as a control variate of the net rate ("planar"); false: the counts alone ("none").
  bool planar_control = true;
  ElectronReflection reflection;  ///< every surface's, unless it has its own below
  std::vector<std::pair<std::string, ElectronReflection>> reflection_surfaces;  ///< by sensor surface name
  int max_reflections = 100;      ///< reflections followed per electron; the ones still reflecting there are counted
  /// field_in_time = "changing": each electron flies through the injection drive's potentials at
  /// the times it passes (emitted at its phase's time); false ("quasi-static"): through the
  /// static field of its phase.
  bool changing_field = false;
  /// Whether any surface reflects (false: every electron is absorbed where it first lands).
  bool reflects() const;
  bool operator==(const ElectronSettings&) const = default;
};

/// A mode of several sources lit together ([combinations.NAME]): each source's share of the
/// mode's power (fractions summing to 1). The model treats it as one more source (its rate is
/// the sum of its sources' rates at their shares: the model is linear in each source's power).
struct SourceCombination {
  std::string name;
  std::vector<std::pair<std::string, double>> fractions;
};

struct EmissionConfig {
  double peak_fraction = 0.2;   ///< m, in (0, 1)
  bool spectral = true;         ///< false: all absorbed light at the source's center_nm
  SurfaceEmission test_mass = SurfaceEmission::with_yield(3.1e-5);
  SurfaceEmission housing = SurfaceEmission::with_yield(1.3e-5);
  std::map<std::string, SurfaceEmission> surfaces;  ///< per-surface values (already merged with the body's)
  double bias_V = 1.0;
  double injection_amplitude_V = 5.0;
  double injection_dc_V = 0.0;
  TmCoupling tm_coupling = TmCoupling::capacitive;
  std::optional<double> tm_capacitance_F;     ///< configured C_T; default: the sensor's, else the pairs' parallel-plate sum
  std::optional<double> sensor_capacitance_F; ///< the field solution's C_T (CAP.json)
  /// The field solution's C_k per housing surface (CAP.json); empty: each pair's parallel-plate
  /// eps0 A / d, and 0 for surfaces that face no TM area.
  std::map<std::string, double> surface_capacitance_F;
  std::map<std::string, double> source_power_W;
  /// Pulsed sources: lit while the injection drive's phase is in the window (escape.hpp); absent: continuous.
  std::map<std::string, PhaseWindow> source_pulse;
  ElectronSettings electrons;
  /// Modes of several sources (their powers in source_power_W under their names); after the
  /// table's sources in the model's source order.
  std::vector<SourceCombination> combinations;
  /// transport = "field": the rates come from these tables instead of the per-pair model.
  std::optional<TracedRates> traced;
  /// transport = "field" with field = "FIELD.json" and no rates: the FIELD.json the command that
  /// builds the plant flies the photoelectrons of its own table through (into `traced`).
  std::optional<std::string> traced_field;
};

/// Seed eqs. 13-19 quantities and slopes of one (source, bias) mode at an operating point.
struct Linearization {
  double rate_e_per_s = 0, dvdt_V_per_s = 0;
  double A_TM_per_s = 0;        ///< d(dV/dt)/dV_TM, exact
  double k_bias_per_s = 0;      ///< d(dV/dt)/dV_bias, exact
  double A_TM_seed_per_s = 0;   ///< seed eq. 14: (e/C) sum Delta a_i
  double A_bias_per_s = 0;      ///< seed eq. 15
  double B_bias_per_V_s = 0;    ///< seed eq. 16
  double C_V_per_s = 0;         ///< closes eq. 13 at the operating point
};

/// How the TM's potential follows the electrodes (model.hpp, top).
struct CouplingSummary {
  TmCoupling mode = TmCoupling::capacitive;
  std::string capacitance_source;  ///< "configured", "field solution" or "parallel plates"
  std::string coupling_source;     ///< "field solution" or "parallel plates"
  double C_T_F = 0;
  double kappa_pos = 0, kappa_neg = 0, kappa_injection = 0;  ///< sum C_k / C_T per role
  double offset_V_per_bias_V = 0;  ///< dV_TM / d bias_V (0 when decoupled)
  double dc_offset_V = 0;          ///< kappa_inj x injection dc (0 when decoupled)
  double ac_amplitude_V = 0;       ///< kappa_inj x injection amplitude (0 when decoupled)
  struct Electrode {
    std::string surface;
    photocharge::Electrode role = photocharge::Electrode::ground;
    double C_F = 0, fraction = 0;  ///< C_k and C_k / C_T
    double ac_amplitude_V = 0;     ///< this injection electrode's share of the TM's AC, in phase with the drive
  };
  std::vector<Electrode> electrodes;  ///< every housing surface with C_k != 0
};

class PhotoemissionModel {
 public:
  /// Throws InputError on bad parameters (m outside (0, 1), negative QY, ...).
  PhotoemissionModel(const AbsorptionTable& table, const EmissionConfig& config);

  double capacitance_F() const { return capacitance_F_; }
  const CouplingSummary& coupling() const { return coupling_; }
  int source_count() const { return static_cast<int>(sources_.size()); }
  int source_index(const std::string& name) const;  ///< -1 if absent
  const std::string& source_name(int s) const { return sources_[s].name; }

  /// Net electrons leaving the TM per second at LED power power_W.
  double rate_e_per_s(int source, double power_W, double bias_V, double vtm_V) const;
  double dvdt_V_per_s(int source, double power_W, double bias_V, double vtm_V) const;
  /// d rate / d V_TM and d rate / d bias, in e/s per V.
  double rate_slope_vtm(int source, double power_W, double bias_V, double vtm_V) const;
  double rate_slope_bias(int source, double power_W, double bias_V, double vtm_V) const;
  /// The Monte Carlo standard error of rate_e_per_s: transport = "field", the traced rates'
  /// batch-means errors interpolated linearly between the grid's points (the end values outside
  /// it); 0 for the planar model (a function of its table; the table's own error is the trace's).
  double rate_stderr_e_per_s(int source, double power_W, double bias_V, double vtm_V) const;
  /// The Monte Carlo standard error of rate_slope_vtm: transport = "field", the traced points'
  /// errors carried through the interpolant's slope to first order (each point moved by its error,
  /// the slopes recomputed, the changes added in quadrature: the points taken as independent,
  /// which overstates the error of a difference of the same electrons' rates); 0 for the planar model.
  double rate_slope_vtm_stderr(int source, double power_W, double bias_V, double vtm_V) const;
  /// The V_TM grid's error of rate_slope_vtm: transport = "field", the interpolant's slope at
  /// vtm_V against the slopes of the same interpolant through every other traced point (twice the
  /// step; the even and the odd points), the larger |slope(h) - slope(2h)|; 0 for the planar
  /// model or a grid of fewer than 5 points.
  double rate_slope_vtm_grid_error(int source, double power_W, double bias_V, double vtm_V) const;
  /// The discretisation error of rate_e_per_s: transport = "field" with rates traced through the
  /// field's two resolutions, |rate(h) - rate(2h)| interpolated linearly as the standard errors;
  /// 0 otherwise.
  double rate_discretisation_e_per_s(int source, double power_W, double bias_V, double vtm_V) const;
  struct RateAndSlopes {
    double rate_e_per_s = 0, slope_vtm_e_per_s_per_V = 0, slope_bias_e_per_s_per_V = 0;
  };
  /// rate_e_per_s, rate_slope_vtm and (with_bias_slope; else 0) rate_slope_bias in one pass over
  /// the channels: the same numbers as the three calls, bit for bit.
  RateAndSlopes rate_and_slopes(int source, double power_W, double bias_V, double vtm_V, bool with_bias_slope) const;
  Linearization linearize(int source, double power_W, double bias_V, double vtm0_V) const;

  /// Potentials vtm_V at which the rate of (source, bias) is least smooth: where a channel
  /// without oscillation has zero barrier (every bin's escape fraction changes piece at once: a
  /// corner for the cosine and uniform laws, a jump of the summed curvature for the others) or
  /// meets a lit bin's breakpoint (m E_max and E_max of the triangular normal law, E_max of the
  /// uniform ones). Sorted; the photoemission plant's tables call the model there.
  std::vector<double> rate_corners_V(int source, double bias_V) const;

  /// Photoelectrons per second emitted by the TM (all pairs, no barrier) — the saturation scale.
  double tm_emission_e_per_s(int source, double power_W) const;
  double housing_emission_e_per_s(int source, double power_W) const;

 private:
  /// C_T and its source, the couplings C_k / C_T of one field solution per electrode role, and the
  /// TM's offsets per volt of bias and of the injection drive (constructor, once).
  void set_couplings(const AbsorptionTable& t, const EmissionConfig& c);
  struct Channel {
    int bias_sign = 0;       ///< +1 bias_pos, -1 bias_neg, 0 otherwise
    double dc_V = 0;         ///< electrode dc potential besides the bias
    double amplitude_V = 0;  ///< the TM-electrode difference's coefficient of sin(drive phase)
    SurfaceEmission tm, housing;
    EscapeSpec tm_spec, housing_spec;
    // per source, per bin: absorbed photons per second per W of LED power
    std::vector<std::vector<double>> tm_photons_per_J, housing_photons_per_J;
    // per source: electrons per second per W crossing a barrier B, summed over bins and
    // averaged over the drive's phase (the lit window of a pulsed source)
    std::vector<ChannelEscape> tm_escape, housing_escape;
  };
  struct SourceData {
    std::string name;
    double center_nm = 250;
    PhaseWindow pulse;
    std::vector<double> photon_energy_eV;  ///< per bin
    std::vector<double> wavelength_nm;     ///< per bin
  };

  double emission_e_per_s(int source, double power_W, bool housing) const;

  /// transport = "field": per source, {+bias, -bias}: values and monotone cubic Hermite slopes on
  /// the traced grid (Fritsch-Carlson), the end values outside it.
  struct TracedCurve {
    std::vector<double> x, y, d, e, h;  ///< e: the standard errors at x; h: the discretisation errors
    double value(double v) const;
    double slope(double v) const;
    double error(double v) const;
    double discretisation(double v) const;
    /// slope(v)'s error from the points' errors e (see rate_slope_vtm_stderr).
    double slope_error(double v) const;
    /// The larger |slope(v) - the slope at v through every other point| (see rate_slope_vtm_grid_error).
    double slope_grid_error(double v) const;
    /// Values `at` on x, linear between its points (the end values outside them).
    double linear(const std::vector<double>& at, double v) const;
    /// The Fritsch-Carlson slopes d of (x, y).
    void set_slopes();
  };
  std::optional<TracedRates> traced_;
  std::vector<std::array<TracedCurve, 2>> traced_curves_;
  const TracedCurve& traced_curve(int source, double bias_V) const;

  std::vector<Channel> channels_;
  std::vector<SourceData> sources_;
  double capacitance_F_ = 0;
  CouplingSummary coupling_;
  /// The TM's potential minus vtm_V for a bias: offset_per_bias_ x bias + dc_offset_.
  double offset_per_bias_ = 0, dc_offset_ = 0;
  double tm_offset(double bias_V) const { return offset_per_bias_ * bias_V + dc_offset_; }
};

struct Equilibrium {
  double v_V;
  double slope_per_s;  ///< d(dV/dt)/dV at the root
  bool stable;         ///< slope < 0
};

/// Every sign change of f on the grid vmin:step:vmax (inclusive), refined by bisection to
/// machine precision; slope from `slope`.
template <class F, class G>
std::vector<Equilibrium> find_roots(F&& f, G&& slope, double vmin, double step, double vmax);

}  // namespace photocharge::emission

#include "photocharge/emission/roots_impl.hpp"
