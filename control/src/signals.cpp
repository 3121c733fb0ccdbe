#include "photocharge/control/signals.hpp"

#include <Random123/philox.h>

#include <algorithm>
#include <cmath>
#include <numbers>

namespace photocharge::control {

double Schedule::operator()(double t) const {
  switch (kind) {
    case Kind::constant: return 1.0;
    case Kind::exponential: return final_fraction + (1.0 - final_fraction) * std::exp(-t / tau_s);
    case Kind::table: {
      if (t_s.empty()) return 1.0;
      if (t <= t_s.front()) return value.front();
      if (t >= t_s.back()) return value.back();
      const auto it = std::upper_bound(t_s.begin(), t_s.end(), t);
      const std::size_t i = static_cast<std::size_t>(it - t_s.begin());
      const double f = (t - t_s[i - 1]) / (t_s[i] - t_s[i - 1]);
      return value[i - 1] + f * (value[i] - value[i - 1]);
    }
  }
  return 1.0;
}

void Schedule::fill(double t0, double dt, std::size_t n, double* out) const {
  if (kind != Kind::exponential) {
    for (std::size_t j = 0; j < n; ++j) out[j] = (*this)(t0 + static_cast<double>(j) * dt);
    return;
  }
  double e = std::exp(-t0 / tau_s);
  const double q = std::exp(-dt / tau_s);
  for (std::size_t j = 0; j < n; ++j) {
    out[j] = final_fraction + (1.0 - final_fraction) * e;
    e *= q;
  }
}

double Reference::operator()(double t) const {
  if (levels_mV.empty()) return initial_mV;
  const double n = static_cast<double>(levels_mV.size());
  if (t >= end_s()) return levels_mV.back();
  const long k = static_cast<long>(std::floor(t / hold_s));
  return levels_mV[static_cast<std::size_t>(k % static_cast<long>(n))];
}

double Stairs::operator()(double t) const {
  if (values.empty()) return 0.0;
  const long k = static_cast<long>(std::floor(t / stair_s));
  return values[static_cast<std::size_t>(std::clamp<long>(k, 0, static_cast<long>(values.size()) - 1))];
}

double Stairs::left(double t) const { return (*this)(t - 1e-9 * std::max(1.0, std::abs(t))); }

double Sinusoid::operator()(double t) const {
  return amplitude == 0 ? bias : bias + amplitude * std::sin(2.0 * std::numbers::pi * t / period_s);
}

WhiteNoise::WhiteNoise(double asd, double dt, uint64_t seed, uint32_t stream)
    : sigma_(asd * std::sqrt(1.0 / (2.0 * dt))), seed_(seed), stream_(stream) {}

namespace {
/// Four standard normals from one Philox4x32-10 call: two Box-Muller pairs (cos and sin of
/// each angle).
void four_normals(uint64_t block, uint64_t seed, uint32_t stream, double out[4]) {
  r123::Philox4x32 rng;
  const r123::Philox4x32::key_type key = {{static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32)}};
  const auto r = rng({{static_cast<uint32_t>(block), static_cast<uint32_t>(block >> 32), stream, 0x9e3779b9u}}, key);
  constexpr double kTwoPi = 2.0 * std::numbers::pi, k32 = 1.0 / 4294967296.0;
  for (int p = 0; p < 2; ++p) {
    const double u1 = (r[2 * p] + 0.5) * k32, u2 = (r[2 * p + 1] + 0.5) * k32;
    const double rad = std::sqrt(-2.0 * std::log(u1)), phi = kTwoPi * u2;
    out[2 * p] = rad * std::cos(phi);
    out[2 * p + 1] = rad * std::sin(phi);
  }
}
}  // namespace

double WhiteNoise::operator()(uint64_t k) const {
  if (sigma_ == 0) return 0.0;
  double z[4];
  four_normals(k / 4, seed_, stream_, z);
  return sigma_ * z[k % 4];
}

void WhiteNoise::fill(uint64_t k0, std::size_t n, double* out) const {
  if (sigma_ == 0) {
    std::fill(out, out + n, 0.0);
    return;
  }
  double z[4];
  uint64_t block = ~uint64_t{0};
  for (std::size_t i = 0; i < n; ++i) {
    const uint64_t k = k0 + i;
    if (k / 4 != block) {
      block = k / 4;
      four_normals(block, seed_, stream_, z);
    }
    out[i] = sigma_ * z[k % 4];
  }
}

}  // namespace photocharge::control
