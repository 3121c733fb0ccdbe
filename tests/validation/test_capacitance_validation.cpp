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
#include "capacitance_meshes.hpp"
#include "record.hpp"

using namespace photocharge;
using namespace photocharge::electrostatics;

namespace {
using namespace photocharge::test;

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
  VALIDATE_REL("spheres 10 / 20 mm (icosphere level 4): C_T", r.C_T_F, exact, 5e-3,
               "4 pi eps0 / (1/a - 1/b); the mesh bracket (< 0.25 %) plus 1.7 sigma");
  // Enclosed: nothing couples outside, and the housing's coupling is all of C_T.
  EXPECT_EQ(r.escaped_walks, 0);
  EXPECT_EQ(r.outside_F, 0.0);
  ASSERT_EQ(r.housing.size(), 1u);
  VALIDATE_NEAR("the outer sphere's coupling (F)", r.housing[0].C_F, r.C_T_F, 3 * std::hypot(r.housing[0].stderr_F, r.C_T_stderr_F),
                "all of C_T (the TM is enclosed); 3 combined sigma");
}

TEST(Capacitance, EachHemisphereOfTheOuterSphereTakesHalf) {
  // The outer sphere as a latitude-longitude mesh whose equator is a ring of edges, split there
  // into two surfaces; the inner icosphere and the outer mesh are both symmetric under z -> -z,
  // so each hemisphere carries exactly half of C_T.
  const SensorModel m = split_spheres(0.01, 0.02);
  const CapacitanceResult r = tm_capacitance(m, options(2e-3));
  ASSERT_EQ(r.housing.size(), 2u);
  for (const auto& h : r.housing)
    VALIDATE_NEAR("hemisphere (surface " + std::to_string(h.surface) + "): coupling (F)", h.C_F, 0.5 * r.C_T_F, 3 * std::hypot(h.stderr_F, 0.5 * r.C_T_stderr_F),
                  "C_T / 2 by the z -> -z symmetry; 3 combined sigma");
  EXPECT_NEAR(r.housing[0].C_F, r.housing[1].C_F, 3 * std::hypot(r.housing[0].stderr_F, r.housing[1].stderr_F));
  // The sum rule: the housing surfaces together carry C_T (the TM is enclosed).
  VALIDATE_NEAR("both hemispheres together (F)", r.housing[0].C_F + r.housing[1].C_F, r.C_T_F, 3 * std::hypot(r.housing_sum_stderr_F, r.C_T_stderr_F),
                "C_T, the sum rule of an enclosed TM; 3 combined sigma");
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
  VALIDATE_AT_LEAST("isolated 10 mm sphere: C_T (F)", r.C_T_F, lo - 3 * r.C_T_stderr_F,
                    "4 pi eps0 r at the inscribed radius, less 3 sigma");
  VALIDATE_AT_MOST("isolated 10 mm sphere: C_T (F)", r.C_T_F, hi + 3 * r.C_T_stderr_F, "4 pi eps0 r at the vertex radius, plus 3 sigma");
  EXPECT_TRUE(r.housing.empty());
  EXPECT_NEAR(r.outside_F, r.C_T_F, 3 * std::hypot(r.outside_stderr_F, r.C_T_stderr_F));
}

TEST(Capacitance, ACubeInABoxExceedsTheParallelPlateSumAndTendsToItAsTheGapCloses) {
  const double a = 0.02;
  double previous_excess = 1e9;
  for (double gap : {0.004, 0.001}) {
    const CapacitanceResult r = tm_capacitance(cube_in_box(a, gap), options(2e-3));
    const double plates = 6 * kEps0 * a * a / gap;
    const double excess = r.C_T_F / plates - 1;
    // Fringe fields at the edges and corners add capacitance.
    VALIDATE_AT_LEAST("20 mm cube in a box, gap " + g(gap * 1e3) + " mm: C_T / parallel plates - 1", excess, 3 * r.C_T_stderr_F / plates,
                      "fringe fields add capacitance: above 3 sigma of zero");
    EXPECT_LT(excess, previous_excess) << gap;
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
  VALIDATE_NEAR("C_T with seed 2 against seed 1 (F)", c.C_T_F, a.C_T_F, 4 * std::hypot(a.C_T_stderr_F, c.C_T_stderr_F),
                "independent seeds agree; 4 combined sigma");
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

// The mid-gap Gaussian surface with the parallel plates' potential followed along each walk as a
// control variate (gauss_mid_gap): an unbiased estimator of the same C_T. Against the closed form of concentric spheres, and against
// the uniform surface on a cube whose three gaps differ (4, 2.9 and 3.5 mm, the default
// sensor's), where its first spheres are larger: fewer walks for the same error.
TEST(Capacitance, TheMidGapSurfaceGivesTheSameCapacitanceWithASmallerPerWalkError) {
  const double r1 = 0.01, r2 = 0.02;
  const SensorModel spheres_m = concentric(r1, r2, 4, false);
  const std::size_t n_inner = spheres_m.triangles.size() / 2;
  const double in1 = inscribed_fraction(spheres_m, 0, n_inner, r1), in2 = inscribed_fraction(spheres_m, n_inner, spheres_m.triangles.size(), r2);
  CapacitanceOptions o = options(4e-3);
  o.gauss_mid_gap = true;
  const CapacitanceResult s = tm_capacitance(spheres_m, o);
  EXPECT_TRUE(s.gauss_mid_gap);
  VALIDATE_AT_LEAST("mid-gap surface, spheres 10 / 20 mm (icosphere level 4): C_T (F)", s.C_T_F, spheres(in1 * r1, r2) - 3 * s.C_T_stderr_F,
                    "the closed form at the inscribed inner radius, less 3 sigma");
  VALIDATE_AT_MOST("the same, from above (F)", s.C_T_F, spheres(r1, in2 * r2) + 3 * s.C_T_stderr_F,
                   "the closed form at the inscribed outer radius, plus 3 sigma");
  SensorModel box;
  box.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  box.surfaces.push_back({"box", Body::housing, Electrode::ground, 0});
  box.surfaces.push_back({"electrode", Body::housing, Electrode::bias_pos, 0});
  add_box(box, Eigen::Vector3d::Constant(0.023), 0, false, 8);
  add_box(box, Eigen::Vector3d(0.027, 0.0259, 0.0265), 1, true, 8, 0.012, 2);
  const CapacitanceResult u = tm_capacitance(box, options(3e-3));
  o.target_rel_stderr = 3e-3;
  const CapacitanceResult mg = tm_capacitance(box, o);
  VALIDATE_NEAR("46 mm cube, gaps 4 / 2.9 / 3.5 mm: C_T, mid-gap against uniform surface (F)", mg.C_T_F, u.C_T_F,
                3 * std::hypot(u.C_T_stderr_F, mg.C_T_stderr_F), "the same C_T by another unbiased estimator; 3 combined sigma");
  // The couplings (the box and a 24 mm electrode patch in the middle of each of its faces) and
  // their sum: the same by either estimator within 3 combined sigma; the sum rule holds.
  ASSERT_EQ(u.housing.size(), 2u);
  ASSERT_EQ(mg.housing.size(), 2u);
  for (std::size_t k = 0; k < 2; ++k)
    VALIDATE_NEAR(std::string("46 mm cube: coupling of ") + box.surfaces[static_cast<std::size_t>(u.housing[k].surface)].name + " (F)", mg.housing[k].C_F,
                  u.housing[k].C_F, 3 * std::hypot(u.housing[k].stderr_F, mg.housing[k].stderr_F), "the uniform surface's; 3 combined sigma");
  VALIDATE_NEAR("46 mm cube, mid-gap: housing sum against C_T (F)", mg.housing_sum_F, mg.C_T_F, 3 * std::hypot(mg.housing_sum_stderr_F, mg.C_T_stderr_F),
                "the sum rule of an enclosed TM; 3 sigma");
  auto per_walk_k = [](const CapacitanceResult& r, std::size_t k) { return r.housing[k].stderr_F / r.housing[k].C_F * std::sqrt(static_cast<double>(r.walks)); };
  VALIDATE_AT_MOST("per-walk relative error of the electrode's coupling, mid-gap / uniform", per_walk_k(mg, 1) / per_walk_k(u, 1), 0.8,
                   "the pair's plates' potential followed along the walk as the coupling's control");
  auto per_walk = [](const CapacitanceResult& r) { return r.C_T_stderr_F / r.C_T_F * std::sqrt(static_cast<double>(r.walks)); };
  VALIDATE_AT_MOST("per-walk relative error, mid-gap / uniform", per_walk(mg) / per_walk(u), 0.6,
                   "first spheres of half the local gap instead of half the smallest, and the plates' linear potential followed along "
                   "the walk (0 variance in a parallel gap; what is left comes from the edges and corners)");
}
