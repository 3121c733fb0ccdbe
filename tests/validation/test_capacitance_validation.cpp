// Walk-on-spheres capacitance against closed forms. Every tolerance is the statistical error
// (3 sigma of the run's own standard error) plus the mesh's own, stated bound: for a faceted
// sphere the polyhedron lies between its inscribed and circumscribed spheres, and the
// capacitance is monotone in the conductors (a larger TM or a smaller cavity raises it), so the
// exact capacitance of the meshes lies between the closed forms at those radii.
#include <gtest/gtest.h>

#include <cmath>
#include <map>

#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/electrostatics/capacitance.hpp"

using namespace photocharge;
using namespace photocharge::electrostatics;

namespace {

constexpr double kEps0 = units::epsilon0_F_per_m;

/// Icosphere of radius r (subdivided n times), its triangles appended to the model as `surface`
/// (or, with split, z >= 0 to `surface` and z < 0 to `surface + 1`); outward normals unless inward.
void add_sphere(SensorModel& m, double r, int n, int surface, bool inward, bool split = false) {
  const double t = (1 + std::sqrt(5.0)) / 2;
  std::vector<Eigen::Vector3d> v = {{-1, t, 0}, {1, t, 0}, {-1, -t, 0}, {1, -t, 0}, {0, -1, t}, {0, 1, t},
                                    {0, -1, -t}, {0, 1, -t}, {t, 0, -1}, {t, 0, 1}, {-t, 0, -1}, {-t, 0, 1}};
  std::vector<std::array<int, 3>> f = {{0, 11, 5}, {0, 5, 1},  {0, 1, 7},   {0, 7, 10}, {0, 10, 11}, {1, 5, 9}, {5, 11, 4},
                                       {11, 10, 2}, {10, 7, 6}, {7, 1, 8},  {3, 9, 4},  {3, 4, 2},   {3, 2, 6}, {3, 6, 8},
                                       {3, 8, 9},  {4, 9, 5},  {2, 4, 11}, {6, 2, 10}, {8, 6, 7},   {9, 8, 1}};
  for (auto& p : v) p.normalize();
  for (int k = 0; k < n; ++k) {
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
double inscribed_fraction(const SensorModel& m, std::size_t first, std::size_t last, double r) {
  double in = r;
  for (std::size_t t = first; t < last; ++t) in = std::min(in, std::abs(m.triangle_normal(t).dot(m.triangle_centroid(t))));
  return in / r;
}

double spheres(double a, double b) { return 4 * units::pi * kEps0 * a * b / (b - a); }

SensorModel concentric(double r1, double r2, int n, bool split) {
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
SensorModel split_spheres(double r1, double r2) {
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

/// A cube TM of side a centred in a cubic box of inner side a + 2 g (normals TM out, box in).
SensorModel cube_in_box(double a, double g) {
  SensorModel m;
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  m.surfaces.push_back({"box", Body::housing, Electrode::ground, 0});
  auto add_cube = [&](double h, int surface, bool inward, int cells) {
    // Each face an n x n grid, normals outward (or inward).
    for (int axis = 0; axis < 3; ++axis)
      for (int sign : {-1, 1}) {
        const int u = (axis + 1) % 3, w = (axis + 2) % 3;
        const int base = static_cast<int>(m.vertices_m.size());
        for (int i = 0; i <= cells; ++i)
          for (int j = 0; j <= cells; ++j) {
            Eigen::Vector3d p;
            p[axis] = sign * h;
            p[u] = -h + 2 * h * i / cells;
            p[w] = -h + 2 * h * j / cells;
            m.vertices_m.push_back(p);
          }
        auto id = [&](int i, int j) { return base + i * (cells + 1) + j; };
        const bool flip = (sign < 0) != inward;  // (u, w, axis) is right-handed: u x w = +axis
        for (int i = 0; i < cells; ++i)
          for (int j = 0; j < cells; ++j) {
            std::array<int, 3> t1{id(i, j), id(i + 1, j), id(i + 1, j + 1)}, t2{id(i, j), id(i + 1, j + 1), id(i, j + 1)};
            if (flip) {
              std::swap(t1[1], t1[2]);
              std::swap(t2[1], t2[2]);
            }
            m.triangles.push_back(t1);
            m.triangles.push_back(t2);
            m.triangle_surface.push_back(surface);
            m.triangle_surface.push_back(surface);
          }
      }
  };
  add_cube(a / 2, 0, false, 4);
  add_cube(a / 2 + g, 1, true, 4);
  return m;
}

CapacitanceOptions options(double target, int threads = 2, unsigned long long seed = 1) {
  CapacitanceOptions o;
  o.target_rel_stderr = target;
  o.threads = threads;
  o.seed = seed;
  return o;
}

}  // namespace

TEST(Capacitance, ConcentricSpheresMatchTheClosedFormWithinTheMeshBracket) {
  const double r1 = 0.01, r2 = 0.02;
  const SensorModel m = concentric(r1, r2, 4, false);
  const std::size_t n_inner = m.triangles.size() / 2;
  const double in1 = inscribed_fraction(m, 0, n_inner, r1), in2 = inscribed_fraction(m, n_inner, m.triangles.size(), r2);
  const double lo = spheres(in1 * r1, r2), hi = spheres(r1, in2 * r2), exact = spheres(r1, r2);
  // The mesh's own error: the bracket is within 0.5 % of the closed form.
  ASSERT_LT((exact - lo) / exact, 5e-3);
  ASSERT_LT((hi - exact) / exact, 5e-3);
  // 0.15 % standard error: the 0.5 % window is the mesh bracket (< 0.25 %) plus 1.7 sigma; the
  // seed is fixed, so the run is the same every time.
  const CapacitanceResult r = tm_capacitance(m, options(1.5e-3));
  EXPECT_LT(r.C_T_stderr_F / r.C_T_F, 1.5e-3);
  EXPECT_GT(r.C_T_F, lo - 3 * r.C_T_stderr_F) << r.C_T_F / exact;
  EXPECT_LT(r.C_T_F, hi + 3 * r.C_T_stderr_F) << r.C_T_F / exact;
  EXPECT_NEAR(r.C_T_F, exact, 5e-3 * exact);
  // Enclosed: nothing couples outside, and the housing's coupling is all of C_T.
  EXPECT_EQ(r.escaped_walks, 0);
  EXPECT_EQ(r.outside_F, 0.0);
  ASSERT_EQ(r.housing.size(), 1u);
  EXPECT_NEAR(r.housing[0].C_F, r.C_T_F, 3 * std::hypot(r.housing[0].stderr_F, r.C_T_stderr_F));
}

TEST(Capacitance, EachHemisphereOfTheOuterSphereTakesHalf) {
  // The outer sphere as a latitude-longitude mesh whose equator is a ring of edges, split there
  // into two surfaces; the inner icosphere and the outer mesh are both symmetric under z -> -z,
  // so each hemisphere carries exactly half of C_T.
  const SensorModel m = split_spheres(0.01, 0.02);
  const CapacitanceResult r = tm_capacitance(m, options(2e-3));
  ASSERT_EQ(r.housing.size(), 2u);
  for (const auto& h : r.housing) EXPECT_NEAR(h.C_F, 0.5 * r.C_T_F, 3 * std::hypot(h.stderr_F, 0.5 * r.C_T_stderr_F)) << h.surface;
  EXPECT_NEAR(r.housing[0].C_F, r.housing[1].C_F, 3 * std::hypot(r.housing[0].stderr_F, r.housing[1].stderr_F));
  // The sum rule: the housing surfaces together carry C_T (the TM is enclosed).
  EXPECT_NEAR(r.housing[0].C_F + r.housing[1].C_F, r.C_T_F, 3 * std::hypot(r.housing_sum_stderr_F, r.C_T_stderr_F));
  EXPECT_NEAR(r.housing_sum_F, r.housing[0].C_F + r.housing[1].C_F, 1e-9 * r.C_T_F);
  EXPECT_EQ(r.escaped_walks, 0);
}

TEST(Capacitance, AnIsolatedSphereHasFourPiEps0R) {
  // No housing: the open-domain mode, every walk ends at infinity (0 V) or on the TM.
  SensorModel m;
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  add_sphere(m, 0.01, 4, 0, false);
  const double in = inscribed_fraction(m, 0, m.triangles.size(), 0.01);
  const CapacitanceResult r = tm_capacitance(m, options(4e-3));
  const double lo = 4 * units::pi * kEps0 * in * 0.01, hi = 4 * units::pi * kEps0 * 0.01;
  EXPECT_GT(r.C_T_F, lo - 3 * r.C_T_stderr_F);
  EXPECT_LT(r.C_T_F, hi + 3 * r.C_T_stderr_F);
  EXPECT_TRUE(r.housing.empty());
  EXPECT_NEAR(r.outside_F, r.C_T_F, 3 * std::hypot(r.outside_stderr_F, r.C_T_stderr_F));
}

TEST(Capacitance, ACubeInABoxExceedsTheParallelPlateSumAndTendsToItAsTheGapCloses) {
  const double a = 0.02;
  double previous_excess = 1e9;
  for (double g : {0.004, 0.001}) {
    const CapacitanceResult r = tm_capacitance(cube_in_box(a, g), options(2e-3));
    const double plates = 6 * kEps0 * a * a / g;
    const double excess = r.C_T_F / plates - 1;
    // Fringe fields at the edges and corners add capacitance.
    EXPECT_GT(excess, 3 * r.C_T_stderr_F / plates) << g;
    EXPECT_LT(excess, previous_excess) << g;
    previous_excess = excess;
  }
  // At g / a = 0.05 the edges add about g / a of the parallel-plate value (an edge strip of width
  // ~g on each of 12 edges); the excess is small but not zero.
  EXPECT_LT(previous_excess, 0.3);
}

TEST(Capacitance, DeterministicForASeedWhateverTheThreadsAndConsistentAcrossSeeds) {
  const SensorModel m = concentric(0.01, 0.015, 3, true);
  const CapacitanceResult a = tm_capacitance(m, options(5e-3, 1, 7)), b = tm_capacitance(m, options(5e-3, 2, 7));
  EXPECT_EQ(a.C_T_F, b.C_T_F);
  EXPECT_EQ(a.C_T_stderr_F, b.C_T_stderr_F);
  EXPECT_EQ(a.walks, b.walks);
  EXPECT_EQ(a.steps, b.steps);
  for (std::size_t k = 0; k < a.housing.size(); ++k) EXPECT_EQ(a.housing[k].C_F, b.housing[k].C_F);
  const CapacitanceResult c = tm_capacitance(m, options(5e-3, 2, 8));
  EXPECT_NE(a.C_T_F, c.C_T_F);
  EXPECT_NEAR(a.C_T_F, c.C_T_F, 4 * std::hypot(a.C_T_stderr_F, c.C_T_stderr_F));
}

TEST(Capacitance, RefusesAnOpenOrMissingTestMassAndBadOptions) {
  SensorModel m = concentric(0.01, 0.02, 2, false);
  // Remove one TM triangle: the TM is open.
  m.triangles.erase(m.triangles.begin());
  m.triangle_surface.erase(m.triangle_surface.begin());
  EXPECT_THROW(tm_capacitance(m, options(1e-2)), InputError);
  SensorModel none = concentric(0.01, 0.02, 2, false);
  for (auto& s : none.triangle_surface) s = 1;
  EXPECT_THROW(tm_capacitance(none, options(1e-2)), InputError);
  const SensorModel ok = concentric(0.01, 0.02, 2, false);
  for (double bad : {0.0, -1e-3, std::nan(""), 0.9}) EXPECT_THROW(tm_capacitance(ok, options(bad)), InputError) << bad;
  // A TM that pokes through its housing.
  EXPECT_THROW(tm_capacitance(concentric(0.02, 0.019, 2, false), options(1e-2)), InputError);
}
