#pragma once
// Time signals of a closed-loop scenario: schedules (UV power, quantum yield), the stepped
// reference, piecewise-constant charging stairs, the sinusoidal disturbance, and white noise.
#include <cstddef>
#include <cstdint>
#include <vector>

namespace photocharge::control {

/// A multiplicative schedule s(t) with s(0) = 1: constant; exponential 1 -> final_fraction with
/// time constant tau_s; or a table (t_s, value) linearly interpolated (held outside).
struct Schedule {
  enum class Kind { constant, exponential, table } kind = Kind::constant;
  double final_fraction = 1.0, tau_s = 1.0;
  std::vector<double> t_s, value;
  double operator()(double t) const;
  /// out[j] = s(t0 + j dt) for j < n. The exponential is exact at t0 and advanced by one
  /// multiplication a point (relative error below n ulp): no exp() per point.
  void fill(double t0, double dt, std::size_t n, double* out) const;
};

/// Steps through `levels_mV` (each held `hold_s`), the whole sequence `repeat` times; holds the
/// last level afterwards.
struct Reference {
  std::vector<double> levels_mV;
  double hold_s = 500.0;
  int repeat = 1;
  double initial_mV = 0.0;
  double operator()(double t) const;
  double end_s() const { return hold_s * static_cast<double>(levels_mV.size()) * repeat; }
};

/// Piecewise constant: values[k] on [k stair_s, (k+1) stair_s), the last value afterwards.
struct Stairs {
  std::vector<double> values;
  double stair_s = 1e300;
  double operator()(double t) const;
  /// The left limit at t: the value of the stair that ends at t when t is a stair boundary (to
  /// within 1e-9 relative, so that a boundary reached by summing steps still counts). An
  /// integration step ending on a boundary takes this value at its end point.
  double left(double t) const;
  /// out[j] = (*this)(t0 + j dt), or left(t0 + j dt) with left_limit, for j < n: one value for
  /// the whole range when its two ends sit on the same stair (the index is monotone in t).
  void fill(double t0, double dt, std::size_t n, bool left_limit, double* out) const;

 private:
  long index(double t) const;
  static double left_time(double t);
};

/// bias + amplitude sin(2 pi t / period).
struct Sinusoid {
  double bias = 0, amplitude = 0, period_s = 100;
  double operator()(double t) const;
};

/// White Gaussian noise with one-sided amplitude spectral density `asd` (units/sqrt(Hz)) sampled
/// every dt: standard deviation asd * sqrt(1 / (2 dt)). Sample k is a pure function of (seed,
/// stream, k) (Philox), so every controller of a scenario sees the same realisation.
class WhiteNoise {
 public:
  WhiteNoise(double asd, double dt_s, uint64_t seed, uint32_t stream);
  double operator()(uint64_t k) const;
  /// out[i] = (*this)(k0 + i) for i < n; samples come four to a Philox call, so this is about
  /// four times cheaper than calling operator() n times.
  void fill(uint64_t k0, std::size_t n, double* out) const;
  /// Four generators of one amplitude and stream (their seeds differ) at once: out[stride i + l]
  /// = (*w[l])(k0 + i). With avx2 (the caller has checked the CPU) the four keys' Philox rounds run
  /// side by side in one AVX2 register, 2.5 times the throughput of four scalar calls; the
  /// numbers are the same either way.
  static void fill_four(const WhiteNoise* const w[4], uint64_t k0, std::size_t n, double* out, std::size_t stride, bool avx2);
  double sigma() const { return sigma_; }

 private:
  double sigma_;
  uint64_t seed_;
  uint32_t stream_;
};

}  // namespace photocharge::control
