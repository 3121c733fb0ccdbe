#pragma once
// Variance-based sensitivity: first-order and total Sobol indices of a model's output with
// respect to its independent inputs (docs/physics.md "Design exploration").
//
// The Saltelli design: two matrices A and B of n points each from one 2d-dimensional shifted
// Sobol sequence (A its first d coordinates, B its last d), and for every input i the matrix
// A_B^(i), A with column i taken from B: n (d + 2) evaluations. The estimators are Saltelli's
// (2010) for the first order, S_i = mean((f(B) - m) (f(A_B^(i)) - f(A))) / V (m the mean: centring
// keeps the expectation and removes the variance a large mean adds), and Jansen's (1999) for
// the total, S_Ti = mean((f(A) - f(A_B^(i)))^2) / (2 V), V the variance of f over A and B
// together. Their intervals: percentile bootstrap over the n rows (the same resampled rows for
// every index).
#include <cstdint>
#include <functional>
#include <vector>

namespace photocharge::exploration {

/// The design's points in [0, 1)^d, row by row: A (rows 0 .. n-1), B (n .. 2n-1), then A_B^(i)
/// for i = 0 .. d-1 (rows (2 + i) n .. (3 + i) n - 1).
struct SaltelliDesign {
  int dimension = 0;
  long long n = 0;
  std::vector<std::vector<double>> points;
  long long evaluations() const { return static_cast<long long>(points.size()); }
};
/// Throws InputError for a dimension outside [1, 1833] or n < 2.
SaltelliDesign saltelli_design(int dimension, long long n, std::uint64_t seed);

struct SobolIndices {
  std::vector<double> first, total;              ///< S_i, S_Ti
  std::vector<double> first_lo, first_hi;        ///< their bootstrap intervals at `confidence`
  std::vector<double> total_lo, total_hi;
  double variance = 0, mean = 0;                 ///< of the output over A and B
  double confidence = 0.95;
  long long evaluations = 0;
};
/// The indices from the model's values at the design's points (in its order). Throws InputError
/// for a value count other than the design's, a non-finite value, no variance (a standard deviation
/// at most 1e-10 of the mean's magnitude: rounding), fewer than 100
/// resamples or a confidence outside (0, 1).
SobolIndices sobol_indices(const SaltelliDesign& design, const std::vector<double>& values, int resamples = 1000, double confidence = 0.95,
                           std::uint64_t seed = 1);

}  // namespace photocharge::exploration
