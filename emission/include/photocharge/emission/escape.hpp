#pragma once
// The fraction of photoelectrons that cross a barrier B (eV) between two surfaces, for the
// energy and angular distributions of docs/physics.md "Electron energy and angle", and its
// average over the injection drive's phase (the whole cycle or the window in which a pulsed LED
// is lit).
//
// The seed's triangular distribution (source paper eq. 3, corrected: the first branch's
// denominator is m E_max^2) with the whole energy against the barrier:
//   F(B) = 1                          B <= 0
//        = 1 - B^2 / (m E^2)          0 < B <= m E
//        = (E - B)^2 / ((1 - m) E^2)  m E < B <= E
//        = 0                          B > E
// (E = E_max = E_ph - phi, energies in eV). F is C^1; its phase average over B = b0 + a sin(phi)
// (an electrode carrying a sinusoid) is computed exactly from the arcsine distribution.
#include <cstddef>
#include <map>
#include <tuple>
#include <vector>

namespace photocharge::emission {

/// The electrons' total (kinetic) energy just outside the surface, on [0, E_max] (E_max = E_ph - phi):
/// triangular (seed eqs. 1-3, peak at m E_max), uniform, or Fowler-DuBridge (free electrons at a
/// temperature: density proportional to eps / (1 + exp((eps - E_max) / kT)), the Fermi edge at E_max).
enum class EnergyDistribution { triangular, uniform, fowler_dubridge };
/// normal: the whole energy counts against the barrier (the seed); cosine: Lambertian emission,
/// only the normal energy eps cos^2(theta) counts against a parallel gap's barrier.
enum class AngularDistribution { normal, cosine };

struct EscapeSpec {
  EnergyDistribution energy = EnergyDistribution::triangular;
  AngularDistribution angle = AngularDistribution::normal;
  double peak_fraction = 0.2;     ///< triangular: m in (0, 1)
  double temperature_K = 293.15;  ///< fowler_dubridge: the electrons' temperature
  /// triangular or uniform with the normal angle: F is a piecewise quadratic in B (exact sums).
  bool polynomial() const { return angle == AngularDistribution::normal && energy != EnergyDistribution::fowler_dubridge; }
  bool operator==(const EscapeSpec&) const = default;
};

/// The energy density f(eps) in 1/eV for E_max = e_max_eV > 0 (integrates to 1 over eps >= 0).
double energy_density(double eps_eV, double e_max_eV, const EscapeSpec& spec);
/// F(B) for E_max = e_max_eV (0 when e_max_eV <= 0: no electron leaves below threshold).
double escape_fraction(double barrier_eV, double e_max_eV, const EscapeSpec& spec);
/// dF/dB in 1/eV (0 for B <= 0; F has a corner at B = 0 for some distributions).
double escape_fraction_slope(double barrier_eV, double e_max_eV, const EscapeSpec& spec);

/// The triangular, normal-angle case of the seed (the functions above with that spec).
double escape_fraction(double barrier_eV, double e_max_eV, double m);
/// dF/dB in 1/eV.
double escape_fraction_slope(double barrier_eV, double e_max_eV, double m);

/// Fowler's function -Li_2(-e^y) = Int_0^inf ln(1 + e^(y - x)) dx (to machine precision).
double fowler_function(double y);

/// The local quadratic F(B) = c0 + c1 B + c2 B^2 of the piece that contains B (coefficients of
/// the source paper's eqs. 4-7 in units of eV).
struct Quadratic {
  double c0 = 0, c1 = 0, c2 = 0;
};
Quadratic escape_piece(double barrier_eV, double e_max_eV, double m);

/// The part of the injection drive's cycle in which a pulsed LED is lit: the drive's phase (the
/// argument of its sine) in [phase_deg, phase_deg + 360 duty). duty 1 (or more) is continuous light.
struct PhaseWindow {
  double phase_deg = 0;
  double duty = 1;
  bool continuous() const { return duty >= 1; }
  bool operator==(const PhaseWindow&) const = default;
};

/// (1/2pi) Int F(b0 + a sin phi) dphi, exactly; a >= 0.
double escape_fraction_phase_average(double b0_eV, double a_eV, double e_max_eV, double m);
/// (1/2pi) Int F'(b0 + a sin phi) dphi, exactly.
double escape_fraction_slope_phase_average(double b0_eV, double a_eV, double e_max_eV, double m);
/// (1/2pi) Int over the lit window of F(b0 + a sin phi) dphi, exactly, for a polynomial spec; a
/// may be negative (the potential moves against the drive). A continuous window is the full cycle.
double escape_fraction_window_average(double b0_eV, double a_eV, double e_max_eV, const EscapeSpec& spec, const PhaseWindow& w);
double escape_fraction_slope_window_average(double b0_eV, double a_eV, double e_max_eV, const EscapeSpec& spec, const PhaseWindow& w);

/// A sum of weighted escape fractions over wavelength bins, as one exact piecewise quadratic in
/// the barrier B: G(B) = sum_b w_b F(B; E_b) for a polynomial spec.
class EscapeSum {
 public:
  EscapeSum() = default;
  EscapeSum(const std::vector<double>& weights, const std::vector<double>& e_max_eV, double m);
  EscapeSum(const std::vector<double>& weights, const std::vector<double>& e_max_eV, const EscapeSpec& spec);
  double value(double B) const;
  double slope(double B) const;
  /// value(B) and slope(B) from one search (value() and slope() are its parts).
  void value_and_slope(double B, double& value, double& slope) const;
  Quadratic piece(double B) const;  ///< the summed local quadratic at B
  bool empty() const { return q_.empty(); }

 private:
  std::vector<double> x_;     ///< interior breakpoints, sorted
  std::vector<Quadratic> q_;  ///< x_.size() + 1 pieces
  std::size_t locate(double B) const;
};

/// Values and slopes at equally spaced nodes, cubic Hermite in between; `below` left of the
/// first node, 0 right of the last.
struct HermiteNodes {
  double lo = 0, h = 1, below = 0;
  std::vector<double> g, d;
  double value(double x) const;
  double slope(double x) const;
  /// value(x) and slope(x) from one cell look-up (value() and slope() are its parts).
  void value_and_slope(double x, double& value, double& slope) const;
  double curvature(double x) const;
};

/// One bin's phase-averaged escape fraction and its slope at the nodes of a PhaseAveragedEscapeSum,
/// kept for the other sums of one model that share the bin's E_max, the amplitude, the spec, the
/// window and the node grid (a model's channels and sides mostly do): each sum then adds the same
/// numbers, so its nodes are bit for bit those computed alone. Not thread-safe: one per build.
class PhaseAverageNodes {
 public:
  struct Values {
    std::vector<double> g, d;
  };
  /// The values at b0_i = lo + h i, i < n, of the bin E_max = e_max_eV under amplitude a_eV (as the
  /// sum passes it) and the window, computed by `fill` the first time.
  template <class Fill>
  const Values& get(double e_max_eV, double a_eV, const EscapeSpec& spec, const PhaseWindow& window, double lo, double h, std::size_t n,
                    Fill&& fill) {
    const Key key{e_max_eV, a_eV, static_cast<int>(spec.energy), static_cast<int>(spec.angle), spec.peak_fraction, spec.temperature_K,
                  window.phase_deg, window.duty, lo, h, n};
    auto it = cache_.find(key);
    if (it == cache_.end()) it = cache_.emplace(key, fill()).first;
    return it->second;
  }

 private:
  using Key = std::tuple<double, double, int, int, double, double, double, double, double, double, std::size_t>;
  std::map<Key, Values> cache_;
};

/// The most nodes a phase-averaged sum tabulates over its range [-|a|, |a| + E_max]: the grid's
/// step is step_eV or the range over this many nodes, whichever is larger (1 meV up to
/// |a| = 32 V; the work and memory of a sum bounded whatever the amplitude).
inline constexpr std::size_t kMaxPhaseNodes = 65537;

/// The sum phase-averaged over B = b0 + a sin(phi) (over the lit window of a pulsed LED): exact
/// values and slopes at nodes every `step_eV` over the range where it varies, cubic Hermite in
/// between (relative error ~1e-7 at 1 meV; constant and exact outside the range). Polynomial specs.
class PhaseAveragedEscapeSum {
 public:
  PhaseAveragedEscapeSum() = default;
  PhaseAveragedEscapeSum(const std::vector<double>& weights, const std::vector<double>& e_max_eV, double m, double a_eV,
                         double step_eV = 1e-3);
  /// nodes: the bins' node values shared with the model's other sums (null: computed here).
  PhaseAveragedEscapeSum(const std::vector<double>& weights, const std::vector<double>& e_max_eV, const EscapeSpec& spec, double a_eV,
                         const PhaseWindow& window, double step_eV = 1e-3, PhaseAverageNodes* nodes = nullptr);
  double value(double b0) const { return t_.value(b0); }
  double slope(double b0) const { return t_.slope(b0); }
  void value_and_slope(double b0, double& value, double& slope) const { t_.value_and_slope(b0, value, slope); }

 private:
  HermiteNodes t_;
};

/// G(B) = sum_b w_b F(B; E_b) for any spec, and its average over B = b0 + a sin(phi) on a window:
/// exact values and slopes of G at nodes every step_eV from B = 0 (cubic Hermite between them,
/// the exact sum in the first interval, where a cosine-uniform F has an infinite slope); with an
/// oscillation (a != 0) or a pulse, the window average of that interpolant, integrated exactly
/// against the window's distribution of a sin(phi) at nodes of b0 and again Hermite in between.
class TabulatedEscapeSum {
 public:
  TabulatedEscapeSum() = default;
  TabulatedEscapeSum(const std::vector<double>& weights, const std::vector<double>& e_max_eV, const EscapeSpec& spec, double a_eV,
                     const PhaseWindow& window, double step_eV = 1e-3);
  double value(double b0) const;
  double slope(double b0) const;
  Quadratic piece(double B) const;  ///< the osculating quadratic of the duty times the dc sum at B

 private:
  std::vector<double> w_, e_;
  EscapeSpec spec_;
  double duty_ = 1;       ///< scales the dc sum for a pulse without oscillation
  bool averaged_ = false;
  HermiteNodes dc_, ac_;
  double exact(double B, bool slope) const;
};

/// One channel side's escape: the exact structures above chosen by spec, oscillation and pulse.
class ChannelEscape {
 public:
  ChannelEscape() = default;
  ChannelEscape(const std::vector<double>& weights, const std::vector<double>& e_max_eV, const EscapeSpec& spec, double a_eV,
                const PhaseWindow& window, PhaseAverageNodes* nodes = nullptr);
  double value(double B) const;
  double slope(double B) const;
  /// value(B) and slope(B) from one search, the same numbers.
  void value_and_slope(double B, double& value, double& slope) const;
  /// The local quadratic of the dc escape (the seed's eqs. 4-7; the duty times the pieces for a pulse).
  Quadratic piece(double B) const;

 private:
  enum class Kind { dc, ac, tabulated } kind_ = Kind::dc;
  double duty_ = 1;  ///< scales the dc sum for a pulse without oscillation (1 exactly otherwise)
  EscapeSum dc_;
  PhaseAveragedEscapeSum ac_;
  TabulatedEscapeSum tab_;
};

}  // namespace photocharge::emission
