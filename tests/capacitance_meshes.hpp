#pragma once
// Test meshes: the unit icosphere (also the ray-trace validation's), and meshes with closed-form
// capacitances for the electrostatics tests: icospheres,
// concentric and split spheres, a cube in a box.
#include <algorithm>
#include <array>
#include <cmath>
#include <map>
#include <utility>
#include <vector>

#include "photocharge/common/units.hpp"
#include "photocharge/geometry/sensor_model.hpp"

namespace photocharge::test {

inline constexpr double kEps0 = units::epsilon0_F_per_m;

/// The unit icosphere: an icosahedron subdivided `levels` times, vertices on the unit sphere,
/// triangles wound outward.
inline std::pair<std::vector<Eigen::Vector3d>, std::vector<std::array<int, 3>>> unit_icosphere(int levels) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  std::vector<Eigen::Vector3d> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<std::array<int, 3>> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                                       {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                                       {3, 8, 9},  {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int k = 0; k < levels; ++k) {
    std::map<std::pair<int, int>, int> mid;
    auto midpoint = [&](int a, int b) {
      auto key = std::minmax(a, b);
      auto it = mid.find(key);
      if (it != mid.end()) return it->second;
      v.push_back((v[a] + v[b]).normalized());
      return mid[key] = static_cast<int>(v.size()) - 1;
    };
    std::vector<std::array<int, 3>> g;
    for (const auto& tri : f) {
      const int a = midpoint(tri[0], tri[1]), b = midpoint(tri[1], tri[2]), c = midpoint(tri[2], tri[0]);
      g.push_back({tri[0], a, c});
      g.push_back({tri[1], b, a});
      g.push_back({tri[2], c, b});
      g.push_back({a, b, c});
    }
    f = g;
  }
  return {v, f};
}

/// Icosphere of radius r (subdivided n times), its triangles appended to the model as `surface`
/// (or, with split, z >= 0 to `surface` and z < 0 to `surface + 1`); outward normals unless inward.
inline void add_sphere(SensorModel& m, double r, int n, int surface, bool inward, bool split = false) {
  const auto [v, f] = unit_icosphere(n);
  const int base = static_cast<int>(m.vertices_m.size());
  for (const auto& p : v) m.vertices_m.push_back(r * p);
  for (const auto& tri : f) {
    m.triangles.push_back(inward ? std::array<int, 3>{base + tri[0], base + tri[2], base + tri[1]}
                                 : std::array<int, 3>{base + tri[0], base + tri[1], base + tri[2]});
    const double zc = v[tri[0]].z() + v[tri[1]].z() + v[tri[2]].z();
    m.triangle_surface.push_back(split && zc < 0 ? surface + 1 : surface);
  }
}

/// The inscribed radius of the unit icosphere's faces (the smallest face-plane distance).
inline double inscribed_fraction(const SensorModel& m, std::size_t first, std::size_t last, double r) {
  double in = r;
  for (std::size_t t = first; t < last; ++t) in = std::min(in, std::abs(m.triangle_normal(t).dot(m.triangle_centroid(t))));
  return in / r;
}

inline double spheres(double a, double b) { return 4 * units::pi * kEps0 * a * b / (b - a); }

inline SensorModel concentric(double r1, double r2, int n, bool split) {
  SensorModel m;
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  m.surfaces.push_back({"outer_n", Body::housing, Electrode::ground, 0});
  if (split) m.surfaces.push_back({"outer_s", Body::housing, Electrode::ground, 0});
  add_sphere(m, r1, n, 0, false);
  add_sphere(m, r2, n, 1, true, split);
  return m;
}

/// An icosphere TM inside a latitude-longitude sphere of 2 x 12 bands and 48 meridians, its
/// northern half surface 1 and its southern half surface 2 (normals into the cavity).
inline SensorModel split_spheres(double r1, double r2) {
  SensorModel m;
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  m.surfaces.push_back({"north", Body::housing, Electrode::ground, 0});
  m.surfaces.push_back({"south", Body::housing, Electrode::ground, 0});
  add_sphere(m, r1, 3, 0, false);
  const int bands = 24, meridians = 48;
  const int base = static_cast<int>(m.vertices_m.size());
  m.vertices_m.push_back({0, 0, r2});
  for (int i = 1; i < bands; ++i)
    for (int j = 0; j < meridians; ++j) {
      const double th = units::pi * i / bands, ph = 2 * units::pi * j / meridians;
      m.vertices_m.push_back({r2 * std::sin(th) * std::cos(ph), r2 * std::sin(th) * std::sin(ph), r2 * std::cos(th)});
    }
  m.vertices_m.push_back({0, 0, -r2});
  auto ring = [&](int i, int j) { return base + 1 + (i - 1) * meridians + (j % meridians); };
  const int south_pole = base + 1 + (bands - 1) * meridians;
  auto add = [&](int a, int b, int c, int band) {  // outward winding given; stored inward
    m.triangles.push_back({a, c, b});
    m.triangle_surface.push_back(band < bands / 2 ? 1 : 2);
  };
  for (int j = 0; j < meridians; ++j) {
    add(base, ring(1, j), ring(1, j + 1), 0);
    for (int i = 1; i + 1 < bands; ++i) {
      add(ring(i, j), ring(i + 1, j), ring(i + 1, j + 1), i);
      add(ring(i, j), ring(i + 1, j + 1), ring(i, j + 1), i);
    }
    add(south_pole, ring(bands - 1, j + 1), ring(bands - 1, j), bands - 1);
  }
  return m;
}

/// A box of half sizes h (centred), each face an n x n grid; triangles of the +z face whose
/// centroid lies within |x|, |y| < patch go to `patch_surface`.
inline void add_box(SensorModel& m, const Eigen::Vector3d& h, int surface, bool inward, int n, double patch = 0, int patch_surface = -1) {
  for (int axis = 0; axis < 3; ++axis)
    for (int sign : {-1, 1}) {
      const int u = (axis + 1) % 3, w = (axis + 2) % 3;
      const int base = static_cast<int>(m.vertices_m.size());
      for (int i = 0; i <= n; ++i)
        for (int j = 0; j <= n; ++j) {
          Eigen::Vector3d p;
          p[axis] = sign * h[axis];
          p[u] = i == n ? h[u] : -h[u] + 2 * h[u] * i / n;  // the corners exactly, as the other faces have them
          p[w] = j == n ? h[w] : -h[w] + 2 * h[w] * j / n;
          m.vertices_m.push_back(p);
        }
      auto id = [&](int i, int j) { return base + i * (n + 1) + j; };
      const bool flip = (sign < 0) != inward;
      for (int i = 0; i < n; ++i)
        for (int j = 0; j < n; ++j)
          for (auto t : {std::array<int, 3>{id(i, j), id(i + 1, j), id(i + 1, j + 1)}, std::array<int, 3>{id(i, j), id(i + 1, j + 1), id(i, j + 1)}}) {
            if (flip) std::swap(t[1], t[2]);
            const Eigen::Vector3d c = (m.vertices_m[static_cast<std::size_t>(t[0])] + m.vertices_m[static_cast<std::size_t>(t[1])] +
                                       m.vertices_m[static_cast<std::size_t>(t[2])]) /
                                      3;
            m.triangles.push_back(t);
            const bool in_patch = patch_surface >= 0 && axis == 2 && sign > 0 && std::abs(c.x()) < patch && std::abs(c.y()) < patch;
            m.triangle_surface.push_back(in_patch ? patch_surface : surface);
          }
    }
}

/// A cube TM of side a centred in a cubic box of inner side a + 2 g (normals TM out, box in).
inline SensorModel cube_in_box(double a, double g) {
  SensorModel m;
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  m.surfaces.push_back({"box", Body::housing, Electrode::ground, 0});
  add_box(m, Eigen::Vector3d::Constant(a / 2), 0, false, 4);
  add_box(m, Eigen::Vector3d::Constant(a / 2 + g), 1, true, 4);
  return m;
}

}  // namespace photocharge::test
