#include "photocharge/control/signals.hpp"

#include <Random123/philox.h>
#include <immintrin.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <vector>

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

long Stairs::index(double t) const {
  const long k = static_cast<long>(std::floor(t / stair_s));
  return std::clamp<long>(k, 0, static_cast<long>(values.size()) - 1);
}

double Stairs::operator()(double t) const { return values.empty() ? 0.0 : values[static_cast<std::size_t>(index(t))]; }

double Stairs::left_time(double t) { return t - 1e-9 * std::max(1.0, std::abs(t)); }

double Stairs::left(double t) const { return (*this)(left_time(t)); }

void Stairs::fill(double t0, double dt, std::size_t n, bool left_limit, double* out) const {
  if (n == 0) return;
  auto at = [&](std::size_t j) {
    const double t = t0 + static_cast<double>(j) * dt;
    return left_limit ? left_time(t) : t;
  };
  if (values.empty() || index(at(0)) == index(at(n - 1))) {
    std::fill(out, out + n, (*this)(at(0)));
    return;
  }
  for (std::size_t j = 0; j < n; ++j) out[j] = (*this)(at(j));
}

double Sinusoid::operator()(double t) const {
  return amplitude == 0 ? bias : bias + amplitude * std::sin(2.0 * std::numbers::pi * t / period_s);
}

WhiteNoise::WhiteNoise(double asd, double dt, uint64_t seed, uint32_t stream)
    : sigma_(asd * std::sqrt(1.0 / (2.0 * dt))), seed_(seed), stream_(stream) {}

namespace {
/// Standard normals by the ziggurat method (Marsaglia & Tsang 2000) with 128 layers of equal
/// area under f(x) = exp(-x^2/2): layer 0 is the base strip with the tail beyond r, layer i >= 1
/// the rectangle [0, x_i] x [f(x_i), f(x_{i+1})] (x_1 = r > x_2 > ... > x_128 = 0). One 32-bit
/// word per sample: 7 bits pick the layer, 1 bit the sign, 24 bits the abscissa; a sample in a
/// layer's core (x < x_{i+1}; 98.8 % of them) is accepted at once. Wedges and the tail draw
/// further words from Philox at counters of their own, so sample k stays a pure function of
/// (seed, stream, k). Exact in distribution up to the 24-bit abscissa.
struct Ziggurat {
  static constexpr double r = 3.442619855899, area = 9.91256303526217e-3;
  double x[129], f[129];  ///< x[1] = r ... x[128] = 0; x[0] = area / f(r), the base strip's width
  Ziggurat() {
    x[1] = r;
    f[1] = std::exp(-0.5 * r * r);
    x[0] = area / f[1];
    f[0] = 0;
    for (int i = 1; i < 127; ++i) {
      f[i + 1] = f[i] + area / x[i];
      x[i + 1] = std::sqrt(-2 * std::log(f[i + 1]));
    }
    x[128] = 0;
    f[128] = 1;
  }
};
const Ziggurat& ziggurat() {
  static const Ziggurat z;
  return z;
}

using Philox = r123::Philox4x32;
[[gnu::always_inline]] inline Philox::ctr_type philox(uint32_t c0, uint32_t c1, uint32_t c2, uint32_t c3, uint64_t seed) {
  Philox rng;
  const Philox::key_type key = {{static_cast<uint32_t>(seed), static_cast<uint32_t>(seed >> 32)}};
  return rng({{c0, c1, c2, c3}}, key);
}
constexpr double k24 = 1.0 / 16777216.0, k32 = 1.0 / 4294967296.0;

/// A rejected first try (a wedge or the tail, 1.2 % of the samples): the remaining attempts of
/// sample k, at counters (k, stream, 0x7f4a7c15 + attempt).
[[gnu::noinline]] double ziggurat_slow(uint32_t w, uint64_t k, uint64_t seed, uint32_t stream);

/// One normal from word w of sample k: the core accepted inline, the rest in ziggurat_slow.
inline double ziggurat_normal(const Ziggurat& z, uint32_t w, uint64_t k, uint64_t seed, uint32_t stream) {
  const unsigned i = w & 127u;
  const double xv = (static_cast<double>(w >> 8) + 0.5) * k24 * z.x[i];
  // The sign as a factor of +-1 (exact): a branch on a random bit would be mispredicted half
  // the time.
  if (xv < z.x[i + 1]) return xv * (1.0 - static_cast<double>((w >> 6) & 2u));
  return ziggurat_slow(w, k, seed, stream);
}

double ziggurat_slow(uint32_t w, uint64_t k, uint64_t seed, uint32_t stream) {
  const Ziggurat& z = ziggurat();
  for (uint32_t attempt = 0;; ++attempt) {
    const int i = static_cast<int>(w & 127u);
    const double sign = (w & 128u) ? -1.0 : 1.0;
    const double u = (static_cast<double>(w >> 8) + 0.5) * k24;
    const double xv = u * z.x[i];
    if (xv < z.x[i + 1]) return sign * xv;  // the core: under the curve whatever the height
    const auto e = philox(static_cast<uint32_t>(k), static_cast<uint32_t>(k >> 32), stream, 0x7f4a7c15u + attempt, seed);
    if (i == 0) {  // the tail beyond r (Marsaglia): x = r + a, a ~ exp(r) accepted when 2 b > a^2
      const double a = -std::log((e[0] + 0.5) * k32) / z.r, b = -std::log((e[1] + 0.5) * k32);
      if (2 * b > a * a) return sign * (z.r + a);
    } else {  // the wedge between x_{i+1} and x_i: a uniform height in the layer under f(x)?
      const double y = z.f[i] + (e[0] + 0.5) * k32 * (z.f[i + 1] - z.f[i]);
      if (y < std::exp(-0.5 * xv * xv)) return sign * xv;
    }
    w = e[2];  // rejected: a fresh sample from the retry's remaining words
  }
}

/// Four standard normals of samples 4 block .. 4 block + 3 from one Philox4x32-10 call.
void four_normals(uint64_t block, uint64_t seed, uint32_t stream, double out[4]) {
  const auto r = philox(static_cast<uint32_t>(block), static_cast<uint32_t>(block >> 32), stream, 0x9e3779b9u, seed);
  const Ziggurat& z = ziggurat();
  for (int q = 0; q < 4; ++q) out[q] = ziggurat_normal(z, r[q], 4 * block + static_cast<uint64_t>(q), seed, stream);
}

/// Philox4x32-10 of four keys at one counter (Random123's rounds, multipliers and key schedule),
/// each 32-bit word in a 64-bit lane: word q of key l in lane l of out[q]. The 32 x 32 -> 64 bit
/// products are one vpmuludq each.
[[gnu::target("avx2")]] inline void philox_four(uint64_t block, uint32_t stream, uint32_t c3, __m256i k0, __m256i k1, __m256i out[4]) {
  const __m256i m32 = _mm256_set1_epi64x(0xffffffffLL), M0 = _mm256_set1_epi64x(0xD2511F53LL), M1 = _mm256_set1_epi64x(0xCD9E8D57LL);
  const __m256i W0 = _mm256_set1_epi64x(0x9E3779B9LL), W1 = _mm256_set1_epi64x(0xBB67AE85LL);
  __m256i x0 = _mm256_set1_epi64x(static_cast<uint32_t>(block)), x1 = _mm256_set1_epi64x(static_cast<uint32_t>(block >> 32));
  __m256i x2 = _mm256_set1_epi64x(stream), x3 = _mm256_set1_epi64x(c3);
  for (int r = 0; r < 10; ++r) {
    if (r > 0) {
      k0 = _mm256_and_si256(_mm256_add_epi64(k0, W0), m32);
      k1 = _mm256_and_si256(_mm256_add_epi64(k1, W1), m32);
    }
    const __m256i p0 = _mm256_mul_epu32(x0, M0), p1 = _mm256_mul_epu32(x2, M1);
    const __m256i n0 = _mm256_xor_si256(_mm256_xor_si256(_mm256_srli_epi64(p1, 32), x1), k0);
    const __m256i n2 = _mm256_xor_si256(_mm256_xor_si256(_mm256_srli_epi64(p0, 32), x3), k1);
    x1 = _mm256_and_si256(p1, m32);
    x3 = _mm256_and_si256(p0, m32);
    x0 = n0;
    x2 = n2;
  }
  out[0] = x0;
  out[1] = x1;
  out[2] = x2;
  out[3] = x3;
}

[[gnu::target("avx2")]] void fill_four_avx2(const uint64_t seeds[4], double sigma, uint32_t stream, uint64_t k0, std::size_t n, double* out,
                                           std::size_t stride) {
  const Ziggurat& z = ziggurat();
  const __m256i key0 = _mm256_set_epi64x(static_cast<uint32_t>(seeds[3]), static_cast<uint32_t>(seeds[2]), static_cast<uint32_t>(seeds[1]),
                                         static_cast<uint32_t>(seeds[0]));
  const __m256i key1 = _mm256_set_epi64x(static_cast<uint32_t>(seeds[3] >> 32), static_cast<uint32_t>(seeds[2] >> 32),
                                         static_cast<uint32_t>(seeds[1] >> 32), static_cast<uint32_t>(seeds[0] >> 32));
  const uint64_t b0 = k0 / 4, b1 = (k0 + n + 3) / 4;
  constexpr std::size_t kBatch = 64;
  alignas(32) uint64_t words[4 * kBatch][4];  // words[4 q + i][l]: word i of block bb + q for key l
  for (uint64_t bb = b0; bb < b1; bb += kBatch) {
    const std::size_t nb = static_cast<std::size_t>(std::min<uint64_t>(kBatch, b1 - bb));
    for (std::size_t q = 0; q < nb; ++q) {
      __m256i r[4];
      philox_four(bb + q, stream, 0x9e3779b9u, key0, key1, r);
      for (std::size_t i = 0; i < 4; ++i) _mm256_store_si256(reinterpret_cast<__m256i*>(words[4 * q + i]), r[i]);
    }
    const uint64_t first = std::max(k0, 4 * bb), last = std::min(k0 + n, 4 * (bb + nb));
    for (uint64_t k = first; k < last; ++k) {
      const uint64_t* w = words[k - 4 * bb];
      double* o = out + stride * (k - k0);
      for (int l = 0; l < 4; ++l) o[l] = sigma * ziggurat_normal(z, static_cast<uint32_t>(w[l]), k, seeds[l], stream);
    }
  }
}
}  // namespace

void WhiteNoise::fill_four(const WhiteNoise* const w[4], uint64_t k0, std::size_t n, double* out, std::size_t stride, bool avx2) {
  if (w[0]->sigma_ == 0) {
    for (std::size_t i = 0; i < n; ++i) std::fill(out + stride * i, out + stride * i + 4, 0.0);
    return;
  }
  if (avx2) {
    const uint64_t seeds[4] = {w[0]->seed_, w[1]->seed_, w[2]->seed_, w[3]->seed_};
    fill_four_avx2(seeds, w[0]->sigma_, w[0]->stream_, k0, n, out, stride);
    return;
  }
  std::vector<double> one(n);
  for (std::size_t l = 0; l < 4; ++l) {
    w[l]->fill(k0, n, one.data());
    for (std::size_t i = 0; i < n; ++i) out[stride * i + l] = one[i];
  }
}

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
  // The Philox words of whole blocks first (independent calls in one loop), then the ziggurat.
  const Ziggurat& z = ziggurat();
  const uint64_t b0 = k0 / 4, b1 = (k0 + n + 3) / 4;
  constexpr std::size_t kBatch = 64;
  uint32_t words[4 * kBatch];
  for (uint64_t bb = b0; bb < b1; bb += kBatch) {
    const std::size_t nb = static_cast<std::size_t>(std::min<uint64_t>(kBatch, b1 - bb));
    for (std::size_t q = 0; q < nb; ++q) {
      const uint64_t block = bb + q;
      const auto r = philox(static_cast<uint32_t>(block), static_cast<uint32_t>(block >> 32), stream_, 0x9e3779b9u, seed_);
      for (int w = 0; w < 4; ++w) words[4 * q + static_cast<std::size_t>(w)] = r[w];
    }
    const uint64_t first = std::max(k0, 4 * bb), last = std::min(k0 + n, 4 * (bb + nb));
    for (uint64_t k = first; k < last; ++k)
      out[k - k0] = sigma_ * ziggurat_normal(z, words[k - 4 * bb], k, seed_, stream_);
  }
}

}  // namespace photocharge::control
