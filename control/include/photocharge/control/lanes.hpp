#pragma once
// The value types the closed-loop arithmetic is written for: `double` (one realisation) and
// `lanes::vd` (four realisations of an ensemble side by side, a GCC vector of four doubles: AVX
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

constexpr int kWidth = 4;  // AVX2's four doubles (a wider GCC vector is split element by element without AVX-512)
using vd = double __attribute__((vector_size(8 * kWidth)));
using vm = int64_t __attribute__((vector_size(8 * kWidth)));  ///< a comparison of two vd: -1 (true) or 0 per lane

template <class T>
struct Traits;
template <>
struct Traits<double> {
  using mask = bool;
  using count = long;  ///< a per-lane event counter
  using sign = int;
};
template <>
struct Traits<vd> {
  using mask = vm;
  using count = vm;
  using sign = vm;
};
template <class T>
using mask_t = typename Traits<T>::mask;
template <class T>
using count_t = typename Traits<T>::count;

template <class T>
inline constexpr bool is_lanes = std::is_same_v<T, vd>;

/// Storage for vd values. Code compiled for AVX moves them with 32-byte aligned instructions,
/// but outside AVX code GCC reports alignof(vd) = 16, so operator new and std::allocator would
/// give 16: every vd in memory comes from here (or from a struct declared alignas(32)).
constexpr std::size_t kAlign = 8 * kWidth;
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
/// std::vector<T>, 32-byte aligned for vd.
template <class T>
using vector = std::conditional_t<is_lanes<T>, std::vector<T, AlignedAllocator<T>>, std::vector<T>>;

/// b where m, a elsewhere (m ? b : a lane by lane).
inline double select(bool m, double b, double a) { return m ? b : a; }
inline vd select(vm m, vd b, vd a) { return m ? b : a; }

inline double abs(double x) { return std::abs(x); }
inline vd abs(vd x) {
  // Clears the sign bit, as fabs does (also for -0 and NaN).
  vm bits;
  __builtin_memcpy(&bits, &x, sizeof bits);
  bits &= INT64_MAX;
  vd out;
  __builtin_memcpy(&out, &bits, sizeof out);
  return out;
}
/// std::max(a, b): a < b ? b : a.
inline double max(double a, double b) { return std::max(a, b); }
inline vd max(vd a, vd b) { return a < b ? b : a; }
/// std::clamp(v, lo, hi): v < lo ? lo : hi < v ? hi : v.
inline double clamp(double v, double lo, double hi) { return std::clamp(v, lo, hi); }
inline vd clamp(vd v, vd lo, vd hi) { return v < lo ? lo : (hi < v ? hi : v); }
/// The sign as (e > 0) - (e < 0) in integers: +1, -1 or 0 (NaN: 0).
inline int sign_int(double e) { return static_cast<int>(e > 0) - static_cast<int>(e < 0); }
inline vm sign_int(vd e) { return (e < 0) - (e > 0); }  // comparisons give -1 where true
inline double sign_real(double e) { return static_cast<double>(sign_int(e)); }
inline vd sign_real(vd e) { return __builtin_convertvector(sign_int(e), vd); }
/// count + 1 where m.
inline long add_if(long count, bool m) { return count + static_cast<long>(m); }
inline vm add_if(vm count, vm m) { return count - m; }
/// A sign counter: last non-zero sign, a switch when the new sign opposes it.
inline bool opposes(int a, int b) { return a * b < 0; }
inline vm opposes(vm a, vm b) { return (a ^ b) == -2; }  // a, b in {-1, 0, 1}: only 1 ^ -1 is -2
inline int keep_nonzero(int s, int last) { return s != 0 ? s : last; }
inline vm keep_nonzero(vm s, vm last) { return s != 0 ? s : last; }
inline bool is_finite(double x) { return std::isfinite(x); }
inline vm is_finite(vd x) { return (x - x) == 0; }  // inf - inf and NaN - NaN are NaN

/// A scalar function applied lane by lane (libm's own results: the same as a scalar call).
template <class F>
inline double each(double x, F f) {
  return f(x);
}
template <class F>
inline vd each(vd x, F f) {
  vd out;
  for (int i = 0; i < kWidth; ++i) out[i] = f(x[i]);
  return out;
}
inline double sqrt(double x) { return std::sqrt(x); }
inline vd sqrt(vd x) {
  return each(x, [](double v) { return std::sqrt(v); });
}

/// The same value in every lane (a scalar stays a scalar).
template <class T>
inline T broadcast(double x) {
  static_assert(kWidth == 4, "one initialiser per lane");
  if constexpr (is_lanes<T>) return vd{x, x, x, x};
  else return x;
}

}  // namespace photocharge::control::lanes

#pragma GCC diagnostic pop
