#pragma once
#include <cmath>

namespace photocharge::emission {

template <class F, class G>
std::vector<Equilibrium> find_roots(F&& f, G&& slope, double vmin, double step, double vmax) {
  std::vector<Equilibrium> roots;
  if (!(step > 0) || vmax < vmin) return roots;
  const long n = static_cast<long>(std::floor((vmax - vmin) / step + 1e-9));
  double a = vmin, fa = f(a);
  auto add = [&](double v) {
    const double s = slope(v);
    roots.push_back({v, s, s < 0});
  };
  if (fa == 0) add(a);
  for (long i = 1; i <= n; ++i) {
    const double b = i == n ? std::min(vmax, vmin + i * step) : vmin + i * step;
    const double fb = f(b);
    if (fb == 0) {
      add(b);
    } else if ((fa < 0 && fb > 0) || (fa > 0 && fb < 0)) {
      double lo = a, hi = b, flo = fa;
      for (int it = 0; it < 200 && hi - lo > 1e-15 * std::max(1.0, std::abs(lo)); ++it) {
        const double mid = 0.5 * (lo + hi);
        const double fm = f(mid);
        if (fm == 0) {
          lo = hi = mid;
          break;
        }
        if ((fm < 0) == (flo < 0)) {
          lo = mid;
          flo = fm;
        } else {
          hi = mid;
        }
      }
      add(0.5 * (lo + hi));
    }
    a = b;
    fa = fb;
  }
  return roots;
}

}  // namespace photocharge::emission
