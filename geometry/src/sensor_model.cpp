#include "photocharge/geometry/sensor_model.hpp"

#include <cmath>

#include <Eigen/Geometry>

#include "photocharge/geometry/absorption_table.hpp"

namespace photocharge {

namespace {
template <class E, std::size_t N>
std::optional<E> lookup(std::string_view s, const std::array<std::pair<std::string_view, E>, N>& table) {
  for (const auto& [name, value] : table)
    if (name == s) return value;
  return std::nullopt;
}
template <class E, std::size_t N>
std::string_view name_of(E v, const std::array<std::pair<std::string_view, E>, N>& table) {
  for (const auto& [name, value] : table)
    if (value == v) return name;
  return "?";
}
constexpr std::array<std::pair<std::string_view, Body>, 2> kBody{
    {{"test_mass", Body::test_mass}, {"housing", Body::housing}}};
constexpr std::array<std::pair<std::string_view, Electrode>, 5> kElectrode{{{"ground", Electrode::ground},
                                                                            {"bias_pos", Electrode::bias_pos},
                                                                            {"bias_neg", Electrode::bias_neg},
                                                                            {"injection", Electrode::injection},
                                                                            {"sensing", Electrode::sensing}}};
constexpr std::array<std::pair<std::string_view, Reflection>, 2> kReflection{
    {{"fresnel", Reflection::fresnel}, {"constant", Reflection::constant}}};
constexpr std::array<std::pair<std::string_view, Scattering>, 4> kScattering{{{"specular", Scattering::specular},
                                                                              {"lambertian", Scattering::lambertian},
                                                                              {"mixed", Scattering::mixed},
                                                                              {"ggx", Scattering::ggx}}};
constexpr std::array<std::pair<std::string_view, Profile>, 4> kProfile{{{"isotropic", Profile::isotropic},
                                                                        {"cone", Profile::cone},
                                                                        {"lambertian", Profile::lambertian},
                                                                        {"gaussian", Profile::gaussian}}};
}  // namespace

std::string_view to_string(Body b) { return name_of(b, kBody); }
std::string_view to_string(Electrode e) { return name_of(e, kElectrode); }
std::string_view to_string(Reflection r) { return name_of(r, kReflection); }
std::string_view to_string(Scattering s) { return name_of(s, kScattering); }
std::string_view to_string(Profile p) { return name_of(p, kProfile); }
std::optional<Body> body_from_string(std::string_view s) { return lookup(s, kBody); }
std::optional<Electrode> electrode_from_string(std::string_view s) { return lookup(s, kElectrode); }
std::optional<Reflection> reflection_from_string(std::string_view s) { return lookup(s, kReflection); }
std::optional<Scattering> scattering_from_string(std::string_view s) { return lookup(s, kScattering); }
std::optional<Profile> profile_from_string(std::string_view s) { return lookup(s, kProfile); }

int SensorModel::find_surface(std::string_view name) const {
  for (std::size_t i = 0; i < surfaces.size(); ++i)
    if (surfaces[i].name == name) return static_cast<int>(i);
  return -1;
}

int SensorModel::test_mass_surface_count() const {
  int n = 0;
  for (const auto& s : surfaces) n += s.body == Body::test_mass;
  return n;
}

double SensorModel::triangle_area_m2(std::size_t t) const {
  const auto& tri = triangles[t];
  const Eigen::Vector3d e1 = vertices_m[tri[1]] - vertices_m[tri[0]];
  const Eigen::Vector3d e2 = vertices_m[tri[2]] - vertices_m[tri[0]];
  return 0.5 * e1.cross(e2).norm();
}

Eigen::Vector3d SensorModel::triangle_normal(std::size_t t) const {
  const auto& tri = triangles[t];
  const Eigen::Vector3d e1 = vertices_m[tri[1]] - vertices_m[tri[0]];
  const Eigen::Vector3d e2 = vertices_m[tri[2]] - vertices_m[tri[0]];
  const Eigen::Vector3d n = e1.cross(e2);
  const double len = n.norm();
  return len > 0 ? Eigen::Vector3d(n / len) : Eigen::Vector3d::Zero();
}

Eigen::Vector3d SensorModel::triangle_centroid(std::size_t t) const {
  const auto& tri = triangles[t];
  return (vertices_m[tri[0]] + vertices_m[tri[1]] + vertices_m[tri[2]]) / 3.0;
}

std::vector<double> SensorModel::surface_areas_m2() const {
  std::vector<double> a(surfaces.size(), 0.0);
  for (std::size_t t = 0; t < triangles.size(); ++t) a[triangle_surface[t]] += triangle_area_m2(t);
  return a;
}

const SourceAbsorption* AbsorptionTable::find_source(const std::string& name) const {
  for (const auto& s : sources)
    if (s.name == name) return &s;
  return nullptr;
}

const GroupAbsorption* SourceAbsorption::find_group(const std::string& name) const {
  for (const auto& g : groups)
    if (g.name == name) return &g;
  return nullptr;
}

const AbsorptionSurface* AbsorptionTable::find_surface(const std::string& name) const {
  for (const auto& s : surfaces)
    if (s.name == name) return &s;
  return nullptr;
}

double signed_solid_angle_sr(const Eigen::Vector3d& p, const Eigen::Vector3d& a0, const Eigen::Vector3d& b0, const Eigen::Vector3d& c0) {
  const Eigen::Vector3d a = a0 - p, b = b0 - p, c = c0 - p;
  const double la = a.norm(), lb = b.norm(), lc = c.norm();
  return 2 * std::atan2(a.dot(b.cross(c)), la * lb * lc + a.dot(b) * lc + a.dot(c) * lb + b.dot(c) * la);
}

}  // namespace photocharge
