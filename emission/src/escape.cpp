#include "photocharge/emission/escape.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <numbers>

namespace photocharge::emission {

namespace {
constexpr double kPi = std::numbers::pi;

struct Piece {
  double lo, hi;
  Quadratic q;
};

/// The four pieces of F (or of F' when slope is true) as polynomials in B.
std::array<Piece, 4> pieces(double E, double m, bool slope) {
  const double inf = 1e300;
  const double mE2 = m * E * E, nE2 = (1 - m) * E * E;
  if (!slope)
    return {{{-inf, 0, {1, 0, 0}},
             {0, m * E, {1, 0, -1 / mE2}},
             {m * E, E, {E * E / nE2, -2 * E / nE2, 1 / nE2}},
             {E, inf, {0, 0, 0}}}};
  return {{{-inf, 0, {0, 0, 0}}, {0, m * E, {0, -2 / mE2, 0}}, {m * E, E, {-2 * E / nE2, 2 / nE2, 0}}, {E, inf, {0, 0, 0}}}};
}

/// (1/pi) Int_{x0}^{x1} P(b0 + x) / sqrt(a^2 - x^2) dx for a quadratic P, -a <= x0 <= x1 <= a.
double arcsine_integral(const Quadratic& q, double b0, double a, double x0, double x1) {
  // P(b0 + x) = al + be x + ga x^2.
  const double al = q.c0 + q.c1 * b0 + q.c2 * b0 * b0;
  const double be = q.c1 + 2 * q.c2 * b0;
  const double ga = q.c2;
  auto F = [&](double x) {
    const double t = std::asin(std::clamp(x / a, -1.0, 1.0));
    const double r = std::sqrt(std::max(0.0, a * a - x * x));
    return al * t - be * r + ga * (0.5 * a * a * t - 0.5 * x * r);
  };
  return (F(x1) - F(x0)) / kPi;
}

double phase_average(double b0, double a, double E, double m, bool slope) {
  if (a <= 0) return slope ? escape_fraction_slope(b0, E, m) : escape_fraction(b0, E, m);
  double sum = 0;
  for (const Piece& p : pieces(E, m, slope)) {
    const double x0 = std::max(-a, p.lo - b0), x1 = std::min(a, p.hi - b0);
    if (x1 > x0) sum += arcsine_integral(p.q, b0, a, x0, x1);
  }
  return sum;
}
}  // namespace

double escape_fraction(double B, double E, double m) {
  if (E <= 0) return 0;
  if (B <= 0) return 1;
  if (B <= m * E) return 1 - B * B / (m * E * E);
  if (B <= E) return (E - B) * (E - B) / ((1 - m) * E * E);
  return 0;
}

double escape_fraction_slope(double B, double E, double m) {
  if (E <= 0 || B <= 0 || B > E) return 0;
  if (B <= m * E) return -2 * B / (m * E * E);
  return -2 * (E - B) / ((1 - m) * E * E);
}

Quadratic escape_piece(double B, double E, double m) {
  if (E <= 0) return {};
  for (const Piece& p : pieces(E, m, false))
    if (B > p.lo && B <= p.hi) return p.q;
  return {};
}

double escape_fraction_phase_average(double b0, double a, double E, double m) {
  return E <= 0 ? 0 : phase_average(b0, a, E, m, false);
}

double escape_fraction_slope_phase_average(double b0, double a, double E, double m) {
  return E <= 0 ? 0 : phase_average(b0, a, E, m, true);
}

EscapeSum::EscapeSum(const std::vector<double>& w, const std::vector<double>& E, double m) {
  std::vector<double> xs;
  for (std::size_t b = 0; b < w.size(); ++b)
    if (w[b] != 0 && E[b] > 0) xs.insert(xs.end(), {0.0, m * E[b], E[b]});
  std::sort(xs.begin(), xs.end());
  xs.erase(std::unique(xs.begin(), xs.end()), xs.end());
  x_ = xs;
  q_.assign(xs.size() + 1, Quadratic{});
  for (std::size_t i = 0; i <= xs.size(); ++i) {
    // A point inside piece i: between x_[i-1] and x_[i].
    const double lo = i == 0 ? (xs.empty() ? 0.0 : xs[0] - 1.0) : xs[i - 1];
    const double hi = i == xs.size() ? (xs.empty() ? 0.0 : xs.back() + 1.0) : xs[i];
    const double mid = 0.5 * (lo + hi);
    for (std::size_t b = 0; b < w.size(); ++b) {
      if (w[b] == 0 || E[b] <= 0) continue;
      const Quadratic p = escape_piece(mid, E[b], m);
      q_[i].c0 += w[b] * p.c0;
      q_[i].c1 += w[b] * p.c1;
      q_[i].c2 += w[b] * p.c2;
    }
  }
}

std::size_t EscapeSum::locate(double B) const {
  // Piece i covers (x_[i-1], x_[i]]: the first breakpoint >= B.
  return static_cast<std::size_t>(std::lower_bound(x_.begin(), x_.end(), B) - x_.begin());
}

double EscapeSum::value(double B) const {
  if (q_.empty()) return 0;
  const Quadratic& q = q_[locate(B)];
  return q.c0 + B * (q.c1 + B * q.c2);
}

double EscapeSum::slope(double B) const {
  if (q_.empty()) return 0;
  const Quadratic& q = q_[locate(B)];
  return q.c1 + 2 * B * q.c2;
}

Quadratic EscapeSum::piece(double B) const { return q_.empty() ? Quadratic{} : q_[locate(B)]; }

PhaseAveragedEscapeSum::PhaseAveragedEscapeSum(const std::vector<double>& w, const std::vector<double>& E, double m, double a,
                                               double step) {
  double emax = 0;
  for (std::size_t b = 0; b < w.size(); ++b) {
    if (w[b] != 0 && E[b] > 0) emax = std::max(emax, E[b]);
    if (w[b] != 0 && E[b] > 0) below_ += w[b];  // B <= 0 everywhere: every electron escapes
  }
  lo_ = -a;
  const double hi = a + emax;
  const std::size_t n = static_cast<std::size_t>(std::ceil((hi - lo_) / step)) + 1;
  h_ = n > 1 ? (hi - lo_) / static_cast<double>(n - 1) : 1.0;
  g_.resize(n);
  d_.resize(n);
  for (std::size_t i = 0; i < n; ++i) {
    const double b0 = lo_ + h_ * static_cast<double>(i);
    double g = 0, d = 0;
    for (std::size_t b = 0; b < w.size(); ++b) {
      if (w[b] == 0 || E[b] <= 0) continue;
      g += w[b] * escape_fraction_phase_average(b0, a, E[b], m);
      d += w[b] * escape_fraction_slope_phase_average(b0, a, E[b], m);
    }
    g_[i] = g;
    d_[i] = d;
  }
}

double PhaseAveragedEscapeSum::value(double b0) const {
  if (g_.empty()) return 0;
  const double t = (b0 - lo_) / h_;
  if (t <= 0) return below_;
  if (t >= static_cast<double>(g_.size() - 1)) return 0;
  const std::size_t i = static_cast<std::size_t>(t);
  const double s = t - static_cast<double>(i);
  const double s2 = s * s, s3 = s2 * s;
  return (2 * s3 - 3 * s2 + 1) * g_[i] + (s3 - 2 * s2 + s) * h_ * d_[i] + (-2 * s3 + 3 * s2) * g_[i + 1] + (s3 - s2) * h_ * d_[i + 1];
}

double PhaseAveragedEscapeSum::slope(double b0) const {
  if (g_.empty()) return 0;
  const double t = (b0 - lo_) / h_;
  if (t <= 0 || t >= static_cast<double>(g_.size() - 1)) return 0;
  const std::size_t i = static_cast<std::size_t>(t);
  const double s = t - static_cast<double>(i);
  const double s2 = s * s;
  return ((6 * s2 - 6 * s) * g_[i] + (-6 * s2 + 6 * s) * g_[i + 1]) / h_ + (3 * s2 - 4 * s + 1) * d_[i] + (3 * s2 - 2 * s) * d_[i + 1];
}

}  // namespace photocharge::emission
