#pragma once
// Reflection at gold (or any conductor/dielectric) surfaces: exact complex-index Fresnel
// amplitudes, wavelength interpolation of tabulated n, k, and the Mueller matrix of a specular
// reflection for polarisation tracking.
#include <array>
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
double fresnel_unpolarized(double cos_i, double n, double k);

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
