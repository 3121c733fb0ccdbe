#include "photocharge/raytrace/optics.hpp"

#include <algorithm>
#include <cmath>

#include "photocharge/common/error.hpp"

namespace photocharge::raytrace {

FresnelAmplitudes fresnel(double cos_i, double n, double k) {
  cos_i = std::clamp(cos_i, 0.0, 1.0);
  const std::complex<double> N(n, k);
  const double sin2 = 1.0 - cos_i * cos_i;
  const std::complex<double> N_cos_t = std::sqrt(N * N - sin2);  // N cos_t
  const std::complex<double> cos_t = N_cos_t / N;
  FresnelAmplitudes f;
  f.rs = (cos_i - N_cos_t) / (cos_i + N_cos_t);
  f.rp = (N * cos_i - cos_t) / (N * cos_i + cos_t);
  return f;
}

IndexOfRefraction interpolate(const OpticalConstants& t, double wavelength_nm) {
  const auto& w = t.wavelength_nm;
  if (w.empty() || wavelength_nm < w.front() || wavelength_nm > w.back())
    throw InputError("optical constants '" + t.name + "' do not cover " + std::to_string(wavelength_nm) + " nm");
  const auto it = std::upper_bound(w.begin(), w.end(), wavelength_nm);
  const std::size_t i = std::min<std::size_t>(static_cast<std::size_t>(it - w.begin()), w.size() - 1);
  const std::size_t j = i - 1;
  const double f = (wavelength_nm - w[j]) / (w[i] - w[j]);
  return {t.n[j] + f * (t.n[i] - t.n[j]), t.k[j] + f * (t.k[i] - t.k[j])};
}

double reflect_stokes(const FresnelAmplitudes& f, Stokes& s) {
  // Mueller matrix of reflection in the (s, p) basis:
  // 1/2 [[Rs+Rp, Rs-Rp, 0, 0], [Rs-Rp, Rs+Rp, 0, 0], [0, 0, 2Re(rs rp*), 2Im(rs rp*)], [0, 0, -2Im, 2Re]].
  const double Rs = f.Rs(), Rp = f.Rp();
  const std::complex<double> c = f.rs * std::conj(f.rp);
  const double I = 0.5 * ((Rs + Rp) * s[0] + (Rs - Rp) * s[1]);
  const double Q = 0.5 * ((Rs - Rp) * s[0] + (Rs + Rp) * s[1]);
  const double U = c.real() * s[2] + c.imag() * s[3];
  const double V = -c.imag() * s[2] + c.real() * s[3];
  if (I > 0) s = {1.0, Q / I, U / I, V / I};
  return I;
}

void rotate_stokes(Stokes& s, double c, double sn) {
  const double c2 = c * c - sn * sn, s2 = 2 * sn * c;
  const double Q = s[1] * c2 + s[2] * s2;
  const double U = -s[1] * s2 + s[2] * c2;
  s[1] = Q;
  s[2] = U;
}

}  // namespace photocharge::raytrace
