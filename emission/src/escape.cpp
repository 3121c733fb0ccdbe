#include "photocharge/emission/escape.hpp"

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <numbers>

namespace photocharge::emission {

namespace {
constexpr double kPi = std::numbers::pi;
constexpr double kBoltzmann_eV_per_K = 8.617333262e-5;

struct Piece {
  double lo, hi;
  Quadratic q;
};

/// The four pieces of the triangular F (or of F' when slope is true) as polynomials in B.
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

/// The pieces of a polynomial spec: the triangular four, or the uniform distribution's three
/// (the fourth empty).
std::array<Piece, 4> pieces(double E, const EscapeSpec& s, bool slope) {
  if (s.energy == EnergyDistribution::triangular) return pieces(E, s.peak_fraction, slope);
  const double inf = 1e300;
  if (!slope) return {{{-inf, 0, {1, 0, 0}}, {0, E, {1, -1 / E, 0}}, {E, inf, {0, 0, 0}}, {inf, inf, {}}}};
  return {{{-inf, 0, {0, 0, 0}}, {0, E, {-1 / E, 0, 0}}, {E, inf, {0, 0, 0}}, {inf, inf, {}}}};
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

/// The lit window as intervals of x = a sin(phi) on which sin is monotone: each contributes
/// (1/2pi) Int g(b0 + x) / sqrt(a^2 - x^2) dx. The continuous window is [-|a|, |a|] twice.
struct XInterval {
  double x0, x1;
};
std::vector<XInterval> window_intervals(double a, const PhaseWindow& w) {
  const double A = std::abs(a);
  if (w.continuous()) return {{-A, A}, {-A, A}};
  std::vector<XInterval> out;
  double t = w.phase_deg * kPi / 180;
  const double end = t + 2 * kPi * w.duty;
  while (t < end) {
    double nb = kPi / 2 + kPi * std::floor((t - kPi / 2) / kPi);
    while (nb <= t) nb += kPi;
    const double u = std::min(end, nb);
    double x0 = std::clamp(a * std::sin(t), -A, A), x1 = std::clamp(a * std::sin(u), -A, A);
    if (x0 > x1) std::swap(x0, x1);
    out.push_back({x0, x1});
    t = u;
  }
  return out;
}

/// The window average over precomputed intervals of x (value or slope).
double window_average(double b0, double A, double E, const EscapeSpec& s, const std::vector<XInterval>& ivs, bool slope) {
  double sum = 0;
  const auto ps = pieces(E, s, slope);
  for (const XInterval& iv : ivs)
    for (const Piece& p : ps) {
      const double x0 = std::max(iv.x0, p.lo - b0), x1 = std::min(iv.x1, p.hi - b0);
      if (x1 > x0) sum += 0.5 * arcsine_integral(p.q, b0, A, x0, x1);
    }
  return sum;
}

double window_average(double b0, double a, double E, const EscapeSpec& s, const PhaseWindow& w, bool slope) {
  if (E <= 0) return 0;
  if (w.continuous() && s.energy == EnergyDistribution::triangular) return phase_average(b0, std::abs(a), E, s.peak_fraction, slope);
  if (a == 0) return (w.continuous() ? 1.0 : w.duty) * (slope ? escape_fraction_slope(b0, E, s) : escape_fraction(b0, E, s));
  return window_average(b0, std::abs(a), E, s, window_intervals(a, w), slope);
}

double kT_eV(const EscapeSpec& s) { return kBoltzmann_eV_per_K * s.temperature_K; }
/// ln(1 + e^y) and 1 / (1 + e^-y) without overflow.
double softplus(double y) { return y > 0 ? y + std::log1p(std::exp(-y)) : std::log1p(std::exp(y)); }
double logistic(double y) { return y >= 0 ? 1 / (1 + std::exp(-y)) : std::exp(y) / (1 + std::exp(y)); }
}  // namespace

double fowler_function(double y) {
  if (y > 0) return kPi * kPi / 6 + 0.5 * y * y - fowler_function(-y);
  // -Li_2(z) for z = -e^y in [-1, 0): the Bernoulli series in u = -ln(1 - z), |u| <= ln 2.
  const double u = -std::log1p(std::exp(y));
  static constexpr double B[] = {1.0,          -0.5,         1.0 / 6, 0, -1.0 / 30, 0, 1.0 / 42, 0, -1.0 / 30, 0, 5.0 / 66, 0,
                                 -691.0 / 2730, 0, 7.0 / 6, 0, -3617.0 / 510, 0, 43867.0 / 798, 0, -174611.0 / 330, 0};
  double term = u, sum = 0;  // term = u^(n+1) / (n+1)!
  for (int n = 0; n < 22; ++n) {
    sum += B[n] * term;
    term *= u / (n + 2);
  }
  return -sum;
}

double energy_density(double eps, double E, const EscapeSpec& s) {
  if (E <= 0 || eps < 0) return 0;
  switch (s.energy) {
    case EnergyDistribution::triangular: {
      const double m = s.peak_fraction;
      if (eps > E) return 0;
      return eps <= m * E ? 2 * eps / (m * E * E) : 2 * (E - eps) / ((1 - m) * E * E);
    }
    case EnergyDistribution::uniform: return eps > E ? 0 : 1 / E;
    case EnergyDistribution::fowler_dubridge: {
      const double kT = kT_eV(s), y = eps / kT, eta = E / kT;
      return y * logistic(eta - y) / (kT * fowler_function(eta));
    }
  }
  return 0;
}

double escape_fraction(double B, double E, const EscapeSpec& s) {
  if (E <= 0) return 0;
  if (B <= 0) return 1;
  const bool cosine = s.angle == AngularDistribution::cosine;
  switch (s.energy) {
    case EnergyDistribution::triangular: {
      const double m = s.peak_fraction;
      if (!cosine) return escape_fraction(B, E, m);
      if (B >= E) return 0;
      const double n = 1 - m;
      if (B <= m * E) return (m * E - B) * (m * E - B) / (m * E * E) + n - 2 * B * (std::log(1 / m) - n) / (n * E);
      return 2 / (n * E * E) * (0.5 * (E - B) * (E - B) - B * (E * std::log(E / B) - (E - B)));
    }
    case EnergyDistribution::uniform:
      if (B >= E) return 0;
      return cosine ? (E - B - B * std::log(E / B)) / E : 1 - B / E;
    case EnergyDistribution::fowler_dubridge: {
      const double kT = kT_eV(s), b = B / kT, eta = E / kT;
      const double num = cosine ? fowler_function(eta - b) : b * softplus(eta - b) + fowler_function(eta - b);
      return num / fowler_function(eta);
    }
  }
  return 0;
}

double escape_fraction_slope(double B, double E, const EscapeSpec& s) {
  if (E <= 0 || B <= 0) return 0;
  const bool cosine = s.angle == AngularDistribution::cosine;
  switch (s.energy) {
    case EnergyDistribution::triangular: {
      const double m = s.peak_fraction;
      if (!cosine) return escape_fraction_slope(B, E, m);
      if (B >= E) return 0;
      const double n = 1 - m;
      if (B <= m * E) return -2 * (m * E - B) / (m * E * E) - 2 * (std::log(1 / m) - n) / (n * E);
      return 2 / (n * E * E) * (E - B - E * std::log(E / B));
    }
    case EnergyDistribution::uniform:
      if (B >= E) return 0;
      return cosine ? -std::log(E / B) / E : -1 / E;
    case EnergyDistribution::fowler_dubridge: {
      if (!cosine) return -energy_density(B, E, s);
      const double kT = kT_eV(s);
      return -softplus((E - B) / kT) / (kT * fowler_function(E / kT));
    }
  }
  return 0;
}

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

double escape_fraction_window_average(double b0, double a, double E, const EscapeSpec& s, const PhaseWindow& w) {
  return window_average(b0, a, E, s, w, false);
}

double escape_fraction_slope_window_average(double b0, double a, double E, const EscapeSpec& s, const PhaseWindow& w) {
  return window_average(b0, a, E, s, w, true);
}

EscapeSum::EscapeSum(const std::vector<double>& w, const std::vector<double>& E, double m)
    : EscapeSum(w, E, EscapeSpec{EnergyDistribution::triangular, AngularDistribution::normal, m}) {}

EscapeSum::EscapeSum(const std::vector<double>& w, const std::vector<double>& E, const EscapeSpec& s) {
  const double m = s.peak_fraction;
  const bool tri = s.energy == EnergyDistribution::triangular;
  std::vector<double> xs;
  for (std::size_t b = 0; b < w.size(); ++b)
    if (w[b] != 0 && E[b] > 0) {
      if (tri) xs.insert(xs.end(), {0.0, m * E[b], E[b]});
      else xs.insert(xs.end(), {0.0, E[b]});
    }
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
      Quadratic p;
      if (tri) p = escape_piece(mid, E[b], m);
      else
        for (const Piece& q : pieces(E[b], s, false))
          if (mid > q.lo && mid <= q.hi) p = q.q;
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
  double v, s;
  value_and_slope(B, v, s);
  return v;
}

double EscapeSum::slope(double B) const {
  double v, s;
  value_and_slope(B, v, s);
  return s;
}

void EscapeSum::value_and_slope(double B, double& value, double& slope) const {
  value = slope = 0;
  if (q_.empty()) return;
  const Quadratic& q = q_[locate(B)];
  value = q.c0 + B * (q.c1 + B * q.c2);
  slope = q.c1 + 2 * B * q.c2;
}

Quadratic EscapeSum::piece(double B) const { return q_.empty() ? Quadratic{} : q_[locate(B)]; }

double HermiteNodes::value(double x) const {
  double v, s;
  value_and_slope(x, v, s);
  return v;
}

double HermiteNodes::slope(double x) const {
  double v, s;
  value_and_slope(x, v, s);
  return s;
}

void HermiteNodes::value_and_slope(double x, double& value, double& slope) const {
  value = slope = 0;
  if (g.empty()) return;
  const double t = (x - lo) / h;
  if (t <= 0) {
    value = below;
    return;
  }
  if (t >= static_cast<double>(g.size() - 1)) return;
  const std::size_t i = static_cast<std::size_t>(t);
  const double s = t - static_cast<double>(i);
  const double s2 = s * s, s3 = s2 * s;
  value = (2 * s3 - 3 * s2 + 1) * g[i] + (s3 - 2 * s2 + s) * h * d[i] + (-2 * s3 + 3 * s2) * g[i + 1] + (s3 - s2) * h * d[i + 1];
  slope = ((6 * s2 - 6 * s) * g[i] + (-6 * s2 + 6 * s) * g[i + 1]) / h + (3 * s2 - 4 * s + 1) * d[i] + (3 * s2 - 2 * s) * d[i + 1];
}

double HermiteNodes::curvature(double x) const {
  if (g.empty()) return 0;
  const double t = (x - lo) / h;
  if (t <= 0 || t >= static_cast<double>(g.size() - 1)) return 0;
  const std::size_t i = static_cast<std::size_t>(t);
  const double s = t - static_cast<double>(i);
  return ((12 * s - 6) * (g[i] - g[i + 1]) / h + (6 * s - 4) * d[i] + (6 * s - 2) * d[i + 1]) / h;
}

PhaseAveragedEscapeSum::PhaseAveragedEscapeSum(const std::vector<double>& w, const std::vector<double>& E, double m, double a,
                                               double step)
    : PhaseAveragedEscapeSum(w, E, EscapeSpec{EnergyDistribution::triangular, AngularDistribution::normal, m}, a, PhaseWindow{}, step) {}

PhaseAveragedEscapeSum::PhaseAveragedEscapeSum(const std::vector<double>& w, const std::vector<double>& E, const EscapeSpec& spec,
                                               double a_signed, const PhaseWindow& window, double step, PhaseAverageNodes* nodes) {
  const double a = std::abs(a_signed);
  double emax = 0;
  for (std::size_t b = 0; b < w.size(); ++b) {
    if (w[b] != 0 && E[b] > 0) emax = std::max(emax, E[b]);
    if (w[b] != 0 && E[b] > 0) t_.below += w[b];  // B <= 0 everywhere: every electron escapes
  }
  if (!window.continuous()) t_.below *= window.duty;
  t_.lo = -a;
  const double hi = a + emax;
  // At most kMaxPhaseNodes nodes (a large amplitude coarsens the grid instead of growing the work).
  step = std::max(step, (hi - t_.lo) / static_cast<double>(kMaxPhaseNodes - 1));
  const std::size_t n = static_cast<std::size_t>(std::ceil((hi - t_.lo) / step)) + 1;
  t_.h = n > 1 ? (hi - t_.lo) / static_cast<double>(n - 1) : 1.0;
  t_.g.resize(n);
  t_.d.resize(n);
  const bool seed = window.continuous() && spec.energy == EnergyDistribution::triangular;  // the seed's exact full-cycle formulas
  const std::vector<XInterval> ivs = seed ? std::vector<XInterval>{} : window_intervals(a_signed, window);
  // One bin's averages at every node (depending on a's sign only through the window's intervals).
  const auto bin_values = [&](double e) {
    PhaseAverageNodes::Values f{std::vector<double>(n), std::vector<double>(n)};
    for (std::size_t i = 0; i < n; ++i) {
      const double b0 = t_.lo + t_.h * static_cast<double>(i);
      f.g[i] = seed ? escape_fraction_phase_average(b0, a, e, spec.peak_fraction) : window_average(b0, a, e, spec, ivs, false);
      f.d[i] = seed ? escape_fraction_slope_phase_average(b0, a, e, spec.peak_fraction) : window_average(b0, a, e, spec, ivs, true);
    }
    return f;
  };
  // Each node's sum over the lit bins in their order, as a node-by-node loop would add them.
  std::fill(t_.g.begin(), t_.g.end(), 0.0);
  std::fill(t_.d.begin(), t_.d.end(), 0.0);
  for (std::size_t b = 0; b < w.size(); ++b) {
    if (w[b] == 0 || E[b] <= 0) continue;
    PhaseAverageNodes::Values own;
    const PhaseAverageNodes::Values& f =
        nodes ? nodes->get(E[b], seed ? a : a_signed, spec, window, t_.lo, t_.h, n, [&] { return bin_values(E[b]); })
              : (own = bin_values(E[b]));
    for (std::size_t i = 0; i < n; ++i) {
      t_.g[i] += w[b] * f.g[i];
      t_.d[i] += w[b] * f.d[i];
    }
  }
}

TabulatedEscapeSum::TabulatedEscapeSum(const std::vector<double>& w, const std::vector<double>& E, const EscapeSpec& spec, double a,
                                       const PhaseWindow& window, double h)
    : spec_(spec), duty_(window.continuous() ? 1.0 : window.duty) {
  double emax = 0, total = 0;
  for (std::size_t b = 0; b < w.size(); ++b)
    if (w[b] != 0 && E[b] > 0) {
      w_.push_back(w[b]);
      e_.push_back(E[b]);
      emax = std::max(emax, E[b]);
      total += w[b];
    }
  if (w_.empty()) return;
  // The dc sum at nodes j h, j = 0..J, from B = 0 to where every F has vanished (the
  // Fowler-DuBridge tail: 40 kT past the Fermi edge, below 1e-16 of the emission).
  const double tail = spec.energy == EnergyDistribution::fowler_dubridge ? 40 * kT_eV(spec) : 0.0;
  // At most kMaxPhaseNodes nodes over the averaged range (a large amplitude coarsens the grid
  // instead of growing the work with it).
  if (a != 0) h = std::max(h, (2 * std::abs(a) + emax + tail) / static_cast<double>(kMaxPhaseNodes - 1));
  const std::size_t J = static_cast<std::size_t>(std::ceil((emax + tail) / h));
  dc_.lo = 0;
  dc_.h = h;
  dc_.below = total;
  dc_.g.resize(J + 1);
  dc_.d.resize(J + 1);
  const double right_of_zero = std::numeric_limits<double>::min();
  for (std::size_t j = 0; j <= J; ++j) {
    const double B = j == 0 ? right_of_zero : h * static_cast<double>(j);
    double g = 0, d = 0;
    for (std::size_t b = 0; b < w_.size(); ++b) {
      g += w_[b] * escape_fraction(j == 0 ? 0.0 : B, e_[b], spec);
      d += w_[b] * escape_fraction_slope(B, e_[b], spec);
    }
    dc_.g[j] = g;
    dc_.d[j] = d;
  }
  dc_.g[J] = 0;  // past every F (the FD tail below 1e-16)
  dc_.d[J] = 0;
  if (a == 0) return;
  averaged_ = true;

  // The window's measure of x = a sin(phi) on x-cells [k h, (k+1) h], k = -K..K-1: moments
  // M_p[k] = (1/2pi) Int s^p dtheta (s = (x - k h) / h the cell coordinate), 5-point Gauss in
  // theta = asin(x / |a|) (s is smooth in theta, at most quadratic near the turning points).
  const double A = std::abs(a);
  const long K = static_cast<long>(std::ceil(A / h)) + 1;
  const std::size_t nk = static_cast<std::size_t>(2 * K);
  std::vector<std::array<double, 4>> M(nk, {0, 0, 0, 0});
  static constexpr double gx[] = {-0.9061798459386640, -0.5384693101056831, 0.0, 0.5384693101056831, 0.9061798459386640};
  static constexpr double gw[] = {0.2369268850561891, 0.4786286704993665, 0.5688888888888889, 0.4786286704993665, 0.2369268850561891};
  for (const XInterval& iv : window_intervals(a, window)) {
    const long k0 = std::max(-K, static_cast<long>(std::floor(iv.x0 / h))), k1 = std::min(K - 1, static_cast<long>(std::floor(iv.x1 / h)));
    for (long k = k0; k <= k1; ++k) {
      const double x0 = std::max(iv.x0, h * static_cast<double>(k)), x1 = std::min(iv.x1, h * static_cast<double>(k + 1));
      if (!(x1 > x0)) continue;
      const double t0 = std::asin(std::clamp(x0 / A, -1.0, 1.0)), t1 = std::asin(std::clamp(x1 / A, -1.0, 1.0));
      const double half = 0.5 * (t1 - t0), mid = 0.5 * (t1 + t0);
      auto& m = M[static_cast<std::size_t>(k + K)];
      for (int q = 0; q < 5; ++q) {
        const double s = (A * std::sin(mid + half * gx[q]) - h * static_cast<double>(k)) / h;
        const double wq = gw[q] * half / (2 * kPi);
        m[0] += wq;
        m[1] += wq * s;
        m[2] += wq * s * s;
        m[3] += wq * s * s * s;
      }
    }
  }
  // Mass of the cells below k: below[k + K].
  std::vector<double> below(nk + 1, 0.0);
  for (std::size_t k = 0; k < nk; ++k) below[k + 1] = below[k] + M[k][0];
  // Cubic coefficients of the dc interpolant on each B-cell [j h, (j+1) h]; the first cell of a
  // cosine-uniform sum (infinite slope at 0) linear.
  std::vector<std::array<double, 4>> c(J);
  const bool singular = spec.energy == EnergyDistribution::uniform && spec.angle == AngularDistribution::cosine;
  for (std::size_t j = 0; j < J; ++j) {
    const double g0 = dc_.g[j], g1 = dc_.g[j + 1], d0 = h * dc_.d[j], d1 = h * dc_.d[j + 1];
    if (j == 0 && singular) c[j] = {g0, g1 - g0, 0, 0};
    else c[j] = {g0, d0, 3 * (g1 - g0) - 2 * d0 - d1, 2 * (g0 - g1) + d0 + d1};
  }
  // Nodes b0 = i h: the average = total x mass of b0 + x <= 0 + sum over cells of the cubic
  // against the moments of x-cell j - i.
  const long i_lo = -K - 1, i_hi = static_cast<long>(J) + K + 1;
  ac_.lo = h * static_cast<double>(i_lo);
  ac_.h = h;
  ac_.below = total * below[nk];
  ac_.g.resize(static_cast<std::size_t>(i_hi - i_lo + 1));
  ac_.d.resize(ac_.g.size());
  for (long i = i_lo; i <= i_hi; ++i) {
    const long kb = std::clamp(-i, -K, K);
    double g = total * below[static_cast<std::size_t>(kb + K)], d = 0;
    const long j0 = std::max(0L, i - K), j1 = std::min(static_cast<long>(J) - 1, i + K - 1);
    for (long j = j0; j <= j1; ++j) {
      const auto& m = M[static_cast<std::size_t>(j - i + K)];
      const auto& cj = c[static_cast<std::size_t>(j)];
      g += cj[0] * m[0] + cj[1] * m[1] + cj[2] * m[2] + cj[3] * m[3];
      d += cj[1] * m[0] + 2 * cj[2] * m[1] + 3 * cj[3] * m[2];
    }
    ac_.g[static_cast<std::size_t>(i - i_lo)] = g;
    ac_.d[static_cast<std::size_t>(i - i_lo)] = d / h;
  }
}

double TabulatedEscapeSum::exact(double B, bool slope) const {
  double v = 0;
  for (std::size_t b = 0; b < w_.size(); ++b) v += w_[b] * (slope ? escape_fraction_slope(B, e_[b], spec_) : escape_fraction(B, e_[b], spec_));
  return v;
}

double TabulatedEscapeSum::value(double B) const {
  if (averaged_) return ac_.value(B);
  if (B > 0 && B < dc_.h) return duty_ * exact(B, false);
  return duty_ * dc_.value(B);
}

double TabulatedEscapeSum::slope(double B) const {
  if (averaged_) return ac_.slope(B);
  if (B > 0 && B < dc_.h) return duty_ * exact(B, true);
  return duty_ * dc_.slope(B);
}

Quadratic TabulatedEscapeSum::piece(double B) const {
  const double v = duty_ * (B > 0 && B < dc_.h ? exact(B, false) : dc_.value(B));
  const double s = duty_ * (B > 0 && B < dc_.h ? exact(B, true) : dc_.slope(B));
  const double c2 = 0.5 * duty_ * dc_.curvature(B);
  const double c1 = s - 2 * c2 * B;
  return {v - c1 * B - c2 * B * B, c1, c2};
}

ChannelEscape::ChannelEscape(const std::vector<double>& w, const std::vector<double>& E, const EscapeSpec& spec, double a,
                             const PhaseWindow& window, PhaseAverageNodes* nodes) {
  if (!spec.polynomial()) {
    kind_ = Kind::tabulated;
    tab_ = TabulatedEscapeSum(w, E, spec, a, window);
    return;
  }
  duty_ = window.continuous() ? 1.0 : window.duty;
  dc_ = EscapeSum(w, E, spec);
  if (a != 0) {
    kind_ = Kind::ac;
    ac_ = PhaseAveragedEscapeSum(w, E, spec, a, window, 1e-3, nodes);
  }
}

double ChannelEscape::value(double B) const {
  switch (kind_) {
    case Kind::dc: return duty_ * dc_.value(B);
    case Kind::ac: return ac_.value(B);
    case Kind::tabulated: return tab_.value(B);
  }
  return 0;
}

double ChannelEscape::slope(double B) const {
  switch (kind_) {
    case Kind::dc: return duty_ * dc_.slope(B);
    case Kind::ac: return ac_.slope(B);
    case Kind::tabulated: return tab_.slope(B);
  }
  return 0;
}

void ChannelEscape::value_and_slope(double B, double& value, double& slope) const {
  switch (kind_) {
    case Kind::dc:
      dc_.value_and_slope(B, value, slope);
      value *= duty_;
      slope *= duty_;
      return;
    case Kind::ac: ac_.value_and_slope(B, value, slope); return;
    case Kind::tabulated:
      value = tab_.value(B);
      slope = tab_.slope(B);
      return;
  }
  value = slope = 0;
}

Quadratic ChannelEscape::piece(double B) const {
  if (kind_ == Kind::tabulated) return tab_.piece(B);
  const Quadratic q = dc_.piece(B);
  return {duty_ * q.c0, duty_ * q.c1, duty_ * q.c2};
}

}  // namespace photocharge::emission
