#pragma once
// Quasi-random points and input distributions (docs/physics.md "Design exploration").
//
// Points of [0, 1)^d come from Boost.Random's Sobol sequence (Joe and Kuo's direction numbers,
// up to 3667 dimensions) randomised by a digital shift: every coordinate's 64 bits XORed with a
// word of the seed's own (SplitMix64), which keeps the sequence's net structure and makes its
// estimates unbiased, so that independent shifts give independent replicates. A distribution
// maps a uniform u in (0, 1) to its quantile.
#include <cstdint>
#include <string>
#include <vector>

namespace photocharge::exploration {

/// Boost's Sobol sequence in `dimension` dimensions, digitally shifted by `seed`: point k is the
/// same for a seed whatever else is drawn. Throws InputError for a dimension outside [1, 3667].
class ShiftedSobol {
 public:
  ShiftedSobol(int dimension, std::uint64_t seed);
  ~ShiftedSobol();
  ShiftedSobol(const ShiftedSobol&) = delete;
  ShiftedSobol& operator=(const ShiftedSobol&) = delete;
  int dimension() const { return dimension_; }
  /// The next point, each coordinate in (0, 1) (the centre of its 2^-53 cell).
  std::vector<double> next();

 private:
  int dimension_;
  std::vector<std::uint64_t> shift_;
  struct Engine;
  Engine* engine_;
};

/// An input's distribution: normal (mean, sd), uniform [lo, hi], log-normal (the mean and sd of
/// its logarithm), or normal truncated to [lo, hi].
struct Distribution {
  enum class Kind { normal, uniform, log_normal, truncated_normal };
  Kind kind = Kind::normal;
  double mean = 0, sd = 1;   ///< normal, log-normal (of ln x), truncated normal (before truncation)
  double lo = 0, hi = 1;     ///< uniform; truncated normal's bounds
  /// Throws InputError for a non-finite parameter, sd <= 0, lo >= hi, or a truncation that keeps
  /// less than 1e-12 of the normal's mass.
  void check() const;
  /// The quantile at u in (0, 1).
  double quantile(double u) const;
};

/// "normal", "uniform", "log-normal", "truncated-normal"; false for anything else.
bool distribution_kind_from_string(const std::string& s, Distribution::Kind& kind);

/// The p-quantile of sorted values, linear between order statistics (Hyndman and Fan's type 7).
double sorted_quantile(const std::vector<double>& sorted, double p);

/// A value's sample quantiles: the median and the central interval [q((1 - level) / 2), q((1 +
/// level) / 2)] (linear interpolation between order statistics), each with its bootstrap
/// standard error (`resamples` resamples of the values, drawn from `seed`).
struct Interval {
  double level = 0.9;
  double median = 0, lo = 0, hi = 0;
  double median_stderr = 0, lo_stderr = 0, hi_stderr = 0;
};
/// Throws InputError for fewer than 2 values, a non-finite one, or a level outside (0, 1).
Interval central_interval(const std::vector<double>& values, double level = 0.9, int resamples = 500, std::uint64_t seed = 1);

}  // namespace photocharge::exploration
