#pragma once
// Reflection at gold (or any conductor/dielectric) surfaces: exact complex-index Fresnel
// amplitudes, wavelength interpolation of tabulated n, k, and the Mueller matrix of a specular
// reflection for polarisation tracking.
#include <algorithm>
#include <array>
#include <cmath>
#include <complex>

#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge::raytrace {

struct FresnelAmplitudes {
  std::complex<double> rs, rp;
  double Rs() const { return std::norm(rs); }
  double Rp() const { return std::norm(rp); }
  double R() const { return 0.5 * (Rs() + Rp()); }  ///< unpolarised
};

/// Fresnel amplitude reflection coefficients for light from vacuum onto a medium of complex index
/// n + i k, at incidence cosine cos_i in [0, 1] (exact, no approximation):
/// rs = (cos_i - N cos_t) / (cos_i + N cos_t), rp = (N cos_i - cos_t) / (N cos_i + cos_t),
/// N cos_t = sqrt(N^2 - sin^2_i).
FresnelAmplitudes fresnel(double cos_i, double n, double k);

/// Unpolarised Fresnel reflectance in real arithmetic (the same exact result as fresnel().R(),
/// several times faster): with (a + ib)^2 = N^2 - sin^2,
/// Rs = ((a - cos)^2 + b^2) / ((a + cos)^2 + b^2), Rp = Rs ((a - sin tan)^2 + b^2) / ((a + sin tan)^2 + b^2).
inline double fresnel_unpolarized(double c, double n, double k) {
  c = std::clamp(c, 0.0, 1.0);
  if (c <= 0) return 1.0;
  const double s2 = 1.0 - c * c;
  const double d = n * n - k * k - s2;
  const double root = std::sqrt(d * d + 4.0 * n * n * k * k);
  const double a = std::sqrt(std::max(0.0, 0.5 * (root + d)));
  const double b2 = std::max(0.0, 0.5 * (root - d));
  // Rs = Ns / Ds; Rp / Rs = Np / Dp with sin tan = s2 / c multiplied through by c^2, so that
  // R = (Rs + Rp) / 2 = Ns (Dp + Np) / (2 Ds Dp) takes a single division.
  const double Ns = (a - c) * (a - c) + b2, Ds = (a + c) * (a + c) + b2;
  const double ac = a * c, b2c2 = b2 * c * c;
  const double Np = (ac - s2) * (ac - s2) + b2c2, Dp = (ac + s2) * (ac + s2) + b2c2;
  return 0.5 * Ns * (Dp + Np) / (Ds * Dp);
}

/// Linear interpolation of n and k at a wavelength; throws InputError outside the table.
struct IndexOfRefraction {
  double n, k;
};
IndexOfRefraction interpolate(const OpticalConstants& table, double wavelength_nm);

/// Stokes vector (I, Q, U, V) normalised to I = 1, in the ray's (s, p) basis.
using Stokes = std::array<double, 4>;

/// Applies the specular-reflection Mueller matrix to a normalised Stokes vector: returns the
/// reflectance for this polarisation state and replaces `s` by the normalised reflected state.
double reflect_stokes(const FresnelAmplitudes& f, Stokes& s);

/// Rotates a Stokes vector's basis by angle phi (new a-axis = cos phi a + sin phi b).
void rotate_stokes(Stokes& s, double cos_phi, double sin_phi);

}  // namespace photocharge::raytrace
