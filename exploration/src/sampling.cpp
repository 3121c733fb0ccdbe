// Shifted Sobol points, input distributions and sample intervals (sampling.hpp).
#include "photocharge/exploration/sampling.hpp"

#include <algorithm>
#include <boost/math/distributions/lognormal.hpp>
#include <boost/math/distributions/normal.hpp>
#include <boost/random/sobol.hpp>
#include <cmath>
#include <random>

#include "photocharge/common/error.hpp"

namespace photocharge::exploration {

namespace {
std::uint64_t splitmix64(std::uint64_t& state) {
  std::uint64_t z = (state += 0x9e3779b97f4a7c15ULL);
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}
}  // namespace

struct ShiftedSobol::Engine {
  explicit Engine(int d) : sobol(static_cast<std::size_t>(d)) {}
  boost::random::sobol sobol;
};

ShiftedSobol::ShiftedSobol(int dimension, std::uint64_t seed) : dimension_(dimension), engine_(nullptr) {
  if (dimension < 1 || dimension > 3667) throw InputError("a Sobol sequence has 1 to 3667 dimensions");
  std::uint64_t state = seed;
  for (int i = 0; i < dimension; ++i) shift_.push_back(splitmix64(state));
  engine_ = new Engine(dimension);
}

ShiftedSobol::~ShiftedSobol() { delete engine_; }

std::vector<double> ShiftedSobol::next() {
  std::vector<double> u(static_cast<std::size_t>(dimension_));
  for (int i = 0; i < dimension_; ++i) {
    const std::uint64_t x = static_cast<std::uint64_t>(engine_->sobol()) ^ shift_[static_cast<std::size_t>(i)];
    u[static_cast<std::size_t>(i)] = (static_cast<double>(x >> 11) + 0.5) * 0x1.0p-53;
  }
  return u;
}

void Distribution::check() const {
  if (!std::isfinite(mean) || !std::isfinite(sd) || !std::isfinite(lo) || !std::isfinite(hi)) throw InputError("a distribution's parameters must be finite");
  if (kind != Kind::uniform && !(sd > 0)) throw InputError("a distribution's sd must be positive");
  if ((kind == Kind::uniform || kind == Kind::truncated_normal) && !(lo < hi)) throw InputError("a distribution's lo must be below its hi");
  if (kind == Kind::truncated_normal) {
    const boost::math::normal_distribution<double> n(mean, sd);
    if (boost::math::cdf(n, hi) - boost::math::cdf(n, lo) < 1e-12) throw InputError("a truncated normal must keep some of the normal's mass");
  }
}

double Distribution::quantile(double u) const {
  if (!(u > 0 && u < 1)) throw InputError("a quantile needs u in (0, 1)");
  switch (kind) {
    case Kind::normal: return boost::math::quantile(boost::math::normal_distribution<double>(mean, sd), u);
    case Kind::uniform: return lo + (hi - lo) * u;
    case Kind::log_normal: return boost::math::quantile(boost::math::lognormal_distribution<double>(mean, sd), u);
    case Kind::truncated_normal: {
      const boost::math::normal_distribution<double> n(mean, sd);
      const double a = boost::math::cdf(n, lo), b = boost::math::cdf(n, hi);
      return std::clamp(boost::math::quantile(n, std::clamp(a + u * (b - a), 1e-300, 1 - 1e-16)), lo, hi);
    }
  }
  return 0;
}

bool distribution_kind_from_string(const std::string& s, Distribution::Kind& kind) {
  if (s == "normal") kind = Distribution::Kind::normal;
  else if (s == "uniform") kind = Distribution::Kind::uniform;
  else if (s == "log-normal") kind = Distribution::Kind::log_normal;
  else if (s == "truncated-normal") kind = Distribution::Kind::truncated_normal;
  else return false;
  return true;
}

double sorted_quantile(const std::vector<double>& v, double p) {
  if (v.empty()) throw InputError("a quantile of no values");
  const double h = (static_cast<double>(v.size()) - 1) * p;
  const std::size_t k = static_cast<std::size_t>(std::floor(h));
  if (k + 1 >= v.size()) return v.back();
  return v[k] + (h - static_cast<double>(k)) * (v[k + 1] - v[k]);
}

Interval central_interval(const std::vector<double>& values, double level, int resamples, std::uint64_t seed) {
  if (values.size() < 2) throw InputError("an interval needs at least 2 values");
  if (!(level > 0 && level < 1)) throw InputError("an interval's level must be in (0, 1)");
  if (resamples < 2) throw InputError("an interval's error needs at least 2 resamples");
  for (double x : values)
    if (!std::isfinite(x)) throw InputError("an interval's values must be finite");
  const double pl = (1 - level) / 2, ph = (1 + level) / 2;
  std::vector<double> s = values;
  std::sort(s.begin(), s.end());
  Interval r;
  r.level = level;
  r.median = sorted_quantile(s, 0.5);
  r.lo = sorted_quantile(s, pl);
  r.hi = sorted_quantile(s, ph);
  std::mt19937_64 rng(seed);
  std::uniform_int_distribution<std::size_t> pick(0, values.size() - 1);
  double m1 = 0, m2 = 0, l1 = 0, l2 = 0, h1 = 0, h2 = 0;
  std::vector<double> b(values.size());
  for (int k = 0; k < resamples; ++k) {
    for (double& x : b) x = values[pick(rng)];
    std::sort(b.begin(), b.end());
    const double m = sorted_quantile(b, 0.5), l = sorted_quantile(b, pl), h = sorted_quantile(b, ph);
    m1 += m, m2 += m * m, l1 += l, l2 += l * l, h1 += h, h2 += h * h;
  }
  const double n = resamples;
  auto sd = [&](double a, double q) { return std::sqrt(std::max(0.0, (q - a * a / n) / (n - 1))); };
  r.median_stderr = sd(m1, m2);
  r.lo_stderr = sd(l1, l2);
  r.hi_stderr = sd(h1, h2);
  return r;
}

}  // namespace photocharge::exploration
