#pragma once
// Direction and wavelength samplers (pure functions of uniform numbers in (0, 1)), in a local
// frame where the axis is +z, plus the frame helper. Each has a chi-square test against its pdf.
#include <Eigen/Core>
#include <Eigen/Geometry>

namespace photocharge::raytrace {

/// Orthonormal frame (t, b, n) around a unit vector n.
struct Frame {
  Eigen::Vector3d t, b, n;
  explicit Frame(const Eigen::Vector3d& n);
  Eigen::Vector3d to_world(const Eigen::Vector3d& local) const { return local.x() * t + local.y() * b + local.z() * n; }
  Eigen::Vector3d to_local(const Eigen::Vector3d& w) const { return {w.dot(t), w.dot(b), w.dot(n)}; }
};

/// Uniform over the sphere.
Eigen::Vector3d sample_isotropic(double u1, double u2);
/// Uniform in solid angle within half angle theta_max of +z (theta_max = 0: the +z pencil).
Eigen::Vector3d sample_cone(double u1, double u2, double theta_max_rad);
/// The same with cos(theta_max) given (the tracer computes it once per source).
Eigen::Vector3d sample_cone_cos(double u1, double u2, double cos_theta_max);
/// pdf proportional to cos^m(theta) over the +z hemisphere (m = 1: Lambertian).
Eigen::Vector3d sample_cos_power(double u1, double u2, double m);
/// Gaussian beam: intensity proportional to exp(-2 theta^2 / w^2), w the 1/e^2 half width
/// (small-angle form: a 2D Gaussian of sigma = w/2 in the tangent plane), clamped to 90 deg.
Eigen::Vector3d sample_gaussian_beam(double u1, double u2, double w_rad);
/// GGX (Trowbridge-Reitz) visible-normal sampling (Heitz 2018): a microfacet normal for view
/// direction v (local, v.z > 0) and roughness alpha.
Eigen::Vector3d sample_ggx_vndf(const Eigen::Vector3d& v, double alpha, double u1, double u2);
/// Smith masking G1 for GGX.
double ggx_smith_g1(const Eigen::Vector3d& w, double alpha);

/// Two standard normals from two uniforms (Box-Muller).
std::pair<double, double> box_muller(double u1, double u2);

}  // namespace photocharge::raytrace
