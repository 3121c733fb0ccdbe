#pragma once
// The triangular photoelectron energy distribution (source paper eq. 3, corrected: the first
// branch's denominator is m E_max^2) and the fraction of electrons that cross a barrier B:
//   F(B) = 1                          B <= 0
//        = 1 - B^2 / (m E^2)          0 < B <= m E
//        = (E - B)^2 / ((1 - m) E^2)  m E < B <= E
//        = 0                          B > E
// (E = E_max = E_ph - phi, energies in eV). F is C^1; its phase average over B = b0 + a sin(phi)
// (an electrode carrying a sinusoid) is computed exactly from the arcsine distribution.
#include <cstddef>
#include <vector>

namespace photocharge::emission {

/// F(B) for E_max = e_max_eV > 0 and peak fraction m in (0, 1).
double escape_fraction(double barrier_eV, double e_max_eV, double m);
/// dF/dB in 1/eV.
double escape_fraction_slope(double barrier_eV, double e_max_eV, double m);

/// The local quadratic F(B) = c0 + c1 B + c2 B^2 of the piece that contains B (coefficients of
/// the source paper's eqs. 4-7 in units of eV).
struct Quadratic {
  double c0 = 0, c1 = 0, c2 = 0;
};
Quadratic escape_piece(double barrier_eV, double e_max_eV, double m);

/// (1/2pi) Int F(b0 + a sin phi) dphi, exactly; a >= 0.
double escape_fraction_phase_average(double b0_eV, double a_eV, double e_max_eV, double m);
/// (1/2pi) Int F'(b0 + a sin phi) dphi, exactly.
double escape_fraction_slope_phase_average(double b0_eV, double a_eV, double e_max_eV, double m);

/// A sum of weighted escape fractions over wavelength bins, as one exact piecewise quadratic in
/// the barrier B: G(B) = sum_b w_b F(B; E_b, m).
class EscapeSum {
 public:
  EscapeSum() = default;
  EscapeSum(const std::vector<double>& weights, const std::vector<double>& e_max_eV, double m);
  double value(double B) const;
  double slope(double B) const;
  Quadratic piece(double B) const;  ///< the summed local quadratic at B
  bool empty() const { return q_.empty(); }

 private:
  std::vector<double> x_;     ///< interior breakpoints, sorted
  std::vector<Quadratic> q_;  ///< x_.size() + 1 pieces
  std::size_t locate(double B) const;
};

/// The same sum phase-averaged over B = b0 + a sin(phi): exact values and slopes at nodes every
/// `step_eV` over the range where it varies, cubic Hermite in between (relative error ~1e-7 at
/// 1 meV; constant and exact outside the range).
class PhaseAveragedEscapeSum {
 public:
  PhaseAveragedEscapeSum() = default;
  PhaseAveragedEscapeSum(const std::vector<double>& weights, const std::vector<double>& e_max_eV, double m, double a_eV,
                         double step_eV = 1e-3);
  double value(double b0) const;
  double slope(double b0) const;

 private:
  double lo_ = 0, h_ = 1, below_ = 0;
  std::vector<double> g_, d_;
};

}  // namespace photocharge::emission
