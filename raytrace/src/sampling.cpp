#include "photocharge/raytrace/sampling.hpp"

#include <algorithm>
#include <cmath>
#include <numbers>

namespace photocharge::raytrace {

namespace {
constexpr double kPi = std::numbers::pi;
Eigen::Vector3d spherical(double cos_t, double phi) {
  const double sin_t = std::sqrt(std::max(0.0, 1.0 - cos_t * cos_t));
  return {sin_t * std::cos(phi), sin_t * std::sin(phi), cos_t};
}
}  // namespace

Frame::Frame(const Eigen::Vector3d& normal) : n(normal) {
  // Duff et al. 2017 branchless orthonormal basis.
  const double sign = std::copysign(1.0, n.z());
  const double a = -1.0 / (sign + n.z());
  const double b = n.x() * n.y() * a;
  t = Eigen::Vector3d(1.0 + sign * n.x() * n.x() * a, sign * b, -sign * n.x());
  this->b = Eigen::Vector3d(b, sign + n.y() * n.y() * a, -n.y());
}

Eigen::Vector3d sample_isotropic(double u1, double u2) { return spherical(1.0 - 2.0 * u1, 2 * kPi * u2); }

Eigen::Vector3d sample_cone(double u1, double u2, double theta_max) { return sample_cone_cos(u1, u2, std::cos(theta_max)); }

Eigen::Vector3d sample_cone_cos(double u1, double u2, double cos_max) { return spherical(1.0 - u1 * (1.0 - cos_max), 2 * kPi * u2); }

Eigen::Vector3d sample_cos_power(double u1, double u2, double m) {
  return spherical(m == 1.0 ? std::sqrt(u1) : std::pow(u1, 1.0 / (m + 1.0)), 2 * kPi * u2);
}

Eigen::Vector3d sample_gaussian_beam(double u1, double u2, double w) {
  const double theta = std::min(0.5 * w * std::sqrt(-2.0 * std::log(u1)), kPi / 2);
  return spherical(std::cos(theta), 2 * kPi * u2);
}

Eigen::Vector3d sample_ggx_vndf(const Eigen::Vector3d& v, double alpha, double u1, double u2) {
  const Eigen::Vector3d vh = Eigen::Vector3d(alpha * v.x(), alpha * v.y(), v.z()).normalized();
  const double len2 = vh.x() * vh.x() + vh.y() * vh.y();
  const Eigen::Vector3d T1 = len2 > 0 ? Eigen::Vector3d(-vh.y(), vh.x(), 0) / std::sqrt(len2) : Eigen::Vector3d(1, 0, 0);
  const Eigen::Vector3d T2 = vh.cross(T1);
  const double r = std::sqrt(u1), phi = 2 * kPi * u2;
  const double t1 = r * std::cos(phi);
  double t2 = r * std::sin(phi);
  const double s = 0.5 * (1.0 + vh.z());
  t2 = (1.0 - s) * std::sqrt(std::max(0.0, 1.0 - t1 * t1)) + s * t2;
  const Eigen::Vector3d nh = t1 * T1 + t2 * T2 + std::sqrt(std::max(0.0, 1.0 - t1 * t1 - t2 * t2)) * vh;
  return Eigen::Vector3d(alpha * nh.x(), alpha * nh.y(), std::max(1e-12, nh.z())).normalized();
}

double ggx_smith_g1(const Eigen::Vector3d& w, double alpha) {
  if (w.z() <= 0) return 0;
  const double tan2 = (1.0 - w.z() * w.z()) / (w.z() * w.z());
  return 2.0 / (1.0 + std::sqrt(1.0 + alpha * alpha * tan2));
}

std::pair<double, double> box_muller(double u1, double u2) {
  const double r = std::sqrt(-2.0 * std::log(u1));
  return {r * std::cos(2 * kPi * u2), r * std::sin(2 * kPi * u2)};
}

}  // namespace photocharge::raytrace
