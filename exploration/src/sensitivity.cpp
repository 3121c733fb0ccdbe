// The Saltelli design and the Sobol indices' estimators with bootstrap intervals (sensitivity.hpp).
#include "photocharge/exploration/sensitivity.hpp"

#include <algorithm>
#include <cmath>
#include <random>

#include "photocharge/common/error.hpp"
#include "photocharge/exploration/sampling.hpp"

namespace photocharge::exploration {

SaltelliDesign saltelli_design(int d, long long n, std::uint64_t seed) {
  if (d < 1 || 2 * d > 3667) throw InputError("a Saltelli design has 1 to 1833 inputs");
  if (n < 2) throw InputError("a Saltelli design needs at least 2 points a matrix");
  SaltelliDesign s;
  s.dimension = d;
  s.n = n;
  const std::size_t nn = static_cast<std::size_t>(n), dd = static_cast<std::size_t>(d);
  s.points.assign(nn * (dd + 2), std::vector<double>(dd));
  ShiftedSobol q(2 * d, seed);
  for (std::size_t j = 0; j < nn; ++j) {
    const std::vector<double> u = q.next();
    for (std::size_t i = 0; i < dd; ++i) {
      s.points[j][i] = u[i];
      s.points[nn + j][i] = u[dd + i];
    }
    for (std::size_t k = 0; k < dd; ++k) {
      std::vector<double>& ab = s.points[(2 + k) * nn + j];
      ab = s.points[j];
      ab[k] = u[dd + k];
    }
  }
  return s;
}

namespace {
/// The indices over the rows `rows` (a bootstrap resample or every row).
void estimate(const SaltelliDesign& s, const std::vector<double>& f, const std::vector<std::size_t>& rows, std::vector<double>& first,
              std::vector<double>& total, double* variance, double* mean) {
  const std::size_t n = static_cast<std::size_t>(s.n), d = static_cast<std::size_t>(s.dimension);
  // The mean and variance of f over A and B together, from deviations (stable for large means).
  double m = 0;
  for (std::size_t j : rows) m += f[j] + f[n + j];
  m /= 2.0 * static_cast<double>(rows.size());
  double v = 0;
  for (std::size_t j : rows) v += (f[j] - m) * (f[j] - m) + (f[n + j] - m) * (f[n + j] - m);
  v /= 2.0 * static_cast<double>(rows.size()) - 1;
  first.assign(d, 0.0);
  total.assign(d, 0.0);
  for (std::size_t i = 0; i < d; ++i) {
    double a = 0, b = 0;
    for (std::size_t j : rows) {
      const double fa = f[j], fb = f[n + j], fab = f[(2 + i) * n + j];
      a += (fb - m) * (fab - fa);  // centred: the same expectation, without the variance a large mean adds
      b += (fa - fab) * (fa - fab);
    }
    first[i] = v > 0 ? a / static_cast<double>(rows.size()) / v : 0.0;
    total[i] = v > 0 ? b / (2.0 * static_cast<double>(rows.size())) / v : 0.0;
  }
  if (variance) *variance = v;
  if (mean) *mean = m;
}

double percentile(std::vector<double> v, double p) {
  std::sort(v.begin(), v.end());
  return sorted_quantile(v, p);
}
}  // namespace

SobolIndices sobol_indices(const SaltelliDesign& s, const std::vector<double>& f, int resamples, double confidence, std::uint64_t seed) {
  if (static_cast<long long>(f.size()) != s.evaluations()) throw InputError("the Sobol indices need one value per design point");
  for (double x : f)
    if (!std::isfinite(x)) throw InputError("the Sobol indices need finite values");
  if (resamples < 100) throw InputError("the Sobol indices' intervals need at least 100 resamples");
  if (!(confidence > 0 && confidence < 1)) throw InputError("the Sobol indices' confidence must be in (0, 1)");
  const std::size_t n = static_cast<std::size_t>(s.n), d = static_cast<std::size_t>(s.dimension);
  SobolIndices r;
  r.confidence = confidence;
  r.evaluations = s.evaluations();
  std::vector<std::size_t> rows(n);
  for (std::size_t j = 0; j < n; ++j) rows[j] = j;
  estimate(s, f, rows, r.first, r.total, &r.variance, &r.mean);
  // A spread below 1e-10 of the mean is the model's rounding, not its inputs'.
  if (!(r.variance > 0) || std::sqrt(r.variance) <= 1e-10 * std::abs(r.mean)) throw InputError("the model's output does not vary over the design: no indices");
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<std::size_t> pick(0, n - 1);
  std::vector<std::vector<double>> bf(d), bt(d);
  std::vector<double> first, total;
  for (int k = 0; k < resamples; ++k) {
    for (auto& j : rows) j = pick(rng);
    estimate(s, f, rows, first, total, nullptr, nullptr);
    for (std::size_t i = 0; i < d; ++i) {
      bf[i].push_back(first[i]);
      bt[i].push_back(total[i]);
    }
  }
  const double lo = (1 - confidence) / 2, hi = (1 + confidence) / 2;
  for (std::size_t i = 0; i < d; ++i) {
    r.first_lo.push_back(percentile(bf[i], lo));
    r.first_hi.push_back(percentile(bf[i], hi));
    r.total_lo.push_back(percentile(bt[i], lo));
    r.total_hi.push_back(percentile(bt[i], hi));
  }
  return r;
}

}  // namespace photocharge::exploration
