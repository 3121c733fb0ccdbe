#pragma once
// The labelled sensor model every stage reads: a triangle mesh whose triangles carry a surface
// id; surfaces with body, electrode role and material; materials; UV sources. SI units (m).
#include <Eigen/Core>
#include <Eigen/Geometry>
#include <array>
#include <optional>
#include <string>
#include <vector>

namespace photocharge {

enum class Body { test_mass, housing };
enum class Electrode { ground, bias_pos, bias_neg, injection, sensing };
enum class Reflection { fresnel, constant };
enum class Scattering { specular, lambertian, mixed, ggx };
enum class Profile { isotropic, cone, lambertian, gaussian };

std::string_view to_string(Body b);
std::string_view to_string(Electrode e);
std::string_view to_string(Reflection r);
std::string_view to_string(Scattering s);
std::string_view to_string(Profile p);
std::optional<Body> body_from_string(std::string_view s);
std::optional<Electrode> electrode_from_string(std::string_view s);
std::optional<Reflection> reflection_from_string(std::string_view s);
std::optional<Scattering> scattering_from_string(std::string_view s);
std::optional<Profile> profile_from_string(std::string_view s);

/// Tabulated complex refractive index n + i k against vacuum wavelength.
struct OpticalConstants {
  std::string name;                 ///< built-in table name or CSV path
  std::vector<double> wavelength_nm;  ///< strictly increasing
  std::vector<double> n;
  std::vector<double> k;
};

struct Material {
  std::string name;
  Reflection reflection = Reflection::fresnel;
  OpticalConstants optical_constants;  ///< used by fresnel
  double reflectance = 0.0;            ///< used by constant, in [0, 1]
  Scattering scattering = Scattering::specular;
  double specular_fraction = 1.0;      ///< used by mixed, in [0, 1]
  double roughness = 0.0;              ///< GGX alpha, used by ggx, in (0, 1]
};

struct Surface {
  std::string name;
  Body body = Body::housing;
  Electrode electrode = Electrode::ground;
  int material = 0;  ///< index into SensorModel::materials
};

struct Source {
  std::string name;
  Eigen::Vector3d position_m = Eigen::Vector3d::Zero();
  Eigen::Vector3d direction = Eigen::Vector3d::UnitZ();  ///< unit vector
  Profile profile = Profile::cone;
  double half_angle_rad = 0.0;  ///< cone half angle; gaussian: 1/e^2 half width
  double exponent = 1.0;        ///< lambertian: cos^exponent
  double center_nm = 250.0;
  double fwhm_nm = 0.0;  ///< 0 = monochromatic
};

struct SensorModel {
  std::vector<Eigen::Vector3d> vertices_m;
  std::vector<std::array<int, 3>> triangles;
  std::vector<int> triangle_surface;  ///< per triangle, index into surfaces
  std::vector<Surface> surfaces;
  std::vector<Material> materials;
  std::vector<Source> sources;

  int find_surface(std::string_view name) const;  ///< -1 if absent
  int test_mass_surface_count() const;
  double triangle_area_m2(std::size_t t) const;
  Eigen::Vector3d triangle_normal(std::size_t t) const;  ///< unit, from the winding
  Eigen::Vector3d triangle_centroid(std::size_t t) const;
  std::vector<double> surface_areas_m2() const;
};

/// The signed solid angle (sr) the triangle (a, b, c) subtends at p, positive when its winding is
/// counter-clockwise seen from p (van Oosterom & Strackee 1983). Summed over a closed, outward
/// surface it is 4 pi for a point inside, 0 outside.
double signed_solid_angle_sr(const Eigen::Vector3d& p, const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c);

}  // namespace photocharge
