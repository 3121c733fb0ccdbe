#pragma once
// The value types the closed-loop arithmetic is written for: `double` (one realisation) and
// `lanes::d4` (four realisations of an ensemble side by side, a GCC vector of four doubles: AVX
// registers where the CPU has them, SSE2 pairs otherwise). Every operation below is the scalar
// operation applied lane by lane, with the scalar code's exact semantics (std::clamp, std::max,
// std::abs, the sign as a difference of comparisons), so a lane's numbers equal a scalar run's
// bit for bit when the same expressions are evaluated in the same order.
#include <algorithm>
#include <cmath>
#include <cstddef>
#include <cstdint>
#include <new>
#include <type_traits>
#include <vector>

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"  // vector arguments are only passed inside inlined code

namespace photocharge::control::lanes {

constexpr int kWidth = 4;
using d4 = double __attribute__((vector_size(32)));
using m4 = int64_t __attribute__((vector_size(32)));  ///< a comparison of two d4: -1 (true) or 0 per lane

template <class T>
struct Traits;
template <>
struct Traits<double> {
  using mask = bool;
  using count = long;  ///< a per-lane event counter
  using sign = int;
};
template <>
struct Traits<d4> {
  using mask = m4;
  using count = m4;
  using sign = m4;
};
template <class T>
using mask_t = typename Traits<T>::mask;
template <class T>
using count_t = typename Traits<T>::count;

template <class T>
inline constexpr bool is_lanes = std::is_same_v<T, d4>;

/// Storage for d4 values. Code compiled for AVX moves them with 32-byte aligned instructions,
/// but outside AVX code GCC reports alignof(d4) = 16, so operator new and std::allocator would
/// give 16: every d4 in memory comes from here (or from a struct declared alignas(32)).
constexpr std::size_t kAlign = 32;
template <class T>
struct AlignedAllocator {
  using value_type = T;
  AlignedAllocator() = default;
  template <class U>
  AlignedAllocator(const AlignedAllocator<U>&) {}
  T* allocate(std::size_t n) { return static_cast<T*>(::operator new(n * sizeof(T), std::align_val_t{kAlign})); }
  void deallocate(T* p, std::size_t) { ::operator delete(p, std::align_val_t{kAlign}); }
  template <class U>
  bool operator==(const AlignedAllocator<U>&) const {
    return true;
  }
};
/// std::vector<T>, 32-byte aligned for d4.
template <class T>
using vector = std::conditional_t<is_lanes<T>, std::vector<T, AlignedAllocator<T>>, std::vector<T>>;

/// b where m, a elsewhere (m ? b : a lane by lane).
inline double select(bool m, double b, double a) { return m ? b : a; }
inline d4 select(m4 m, d4 b, d4 a) { return m ? b : a; }

inline double abs(double x) { return std::abs(x); }
inline d4 abs(d4 x) {
  // Clears the sign bit, as fabs does (also for -0 and NaN).
  m4 bits;
  __builtin_memcpy(&bits, &x, sizeof bits);
  bits &= INT64_MAX;
  d4 out;
  __builtin_memcpy(&out, &bits, sizeof out);
  return out;
}
/// std::max(a, b): a < b ? b : a.
inline double max(double a, double b) { return std::max(a, b); }
inline d4 max(d4 a, d4 b) { return a < b ? b : a; }
/// std::clamp(v, lo, hi): v < lo ? lo : hi < v ? hi : v.
inline double clamp(double v, double lo, double hi) { return std::clamp(v, lo, hi); }
inline d4 clamp(d4 v, d4 lo, d4 hi) { return v < lo ? lo : (hi < v ? hi : v); }
/// The sign as (e > 0) - (e < 0) in integers: +1, -1 or 0 (NaN: 0).
inline int sign_int(double e) { return static_cast<int>(e > 0) - static_cast<int>(e < 0); }
inline m4 sign_int(d4 e) { return (e < 0) - (e > 0); }  // comparisons give -1 where true
inline double sign_real(double e) { return static_cast<double>(sign_int(e)); }
inline d4 sign_real(d4 e) { return __builtin_convertvector(sign_int(e), d4); }
/// count + 1 where m.
inline long add_if(long count, bool m) { return count + static_cast<long>(m); }
inline m4 add_if(m4 count, m4 m) { return count - m; }
/// A sign counter: last non-zero sign, a switch when the new sign opposes it.
inline bool opposes(int a, int b) { return a * b < 0; }
inline m4 opposes(m4 a, m4 b) { return (a * b) < 0; }
inline int keep_nonzero(int s, int last) { return s != 0 ? s : last; }
inline m4 keep_nonzero(m4 s, m4 last) { return s != 0 ? s : last; }
inline bool is_finite(double x) { return std::isfinite(x); }
inline m4 is_finite(d4 x) { return (x - x) == 0; }  // inf - inf and NaN - NaN are NaN

/// A scalar function applied lane by lane (libm's own results: the same as a scalar call).
template <class F>
inline double each(double x, F f) {
  return f(x);
}
template <class F>
inline d4 each(d4 x, F f) {
  d4 out;
  for (int i = 0; i < kWidth; ++i) out[i] = f(x[i]);
  return out;
}
inline double sqrt(double x) { return std::sqrt(x); }
inline d4 sqrt(d4 x) {
  return each(x, [](double v) { return std::sqrt(v); });
}

/// The same value in every lane (a scalar stays a scalar).
template <class T>
inline T broadcast(double x) {
  if constexpr (is_lanes<T>) return d4{x, x, x, x};
  else return x;
}
/// True in any lane.
inline bool any(bool m) { return m; }
inline bool any(m4 m) { return (m[0] | m[1] | m[2] | m[3]) != 0; }
/// Lane i of a value (a scalar is its own lane 0).
inline double lane(double x, int) { return x; }
inline double lane(d4 x, int i) { return x[i]; }
inline long lane(long x, int) { return x; }
inline long lane(m4 x, int i) { return static_cast<long>(x[i]); }

}  // namespace photocharge::control::lanes

#pragma GCC diagnostic pop
