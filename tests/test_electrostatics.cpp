// The walk-on-spheres code on a few thousand walks (run under the sanitizers too): thread
// independence, the estimators' bookkeeping, refusals. Accuracy: validation/test_capacitance_validation.cpp.
#include <gtest/gtest.h>

#include "capacitance_meshes.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/electrostatics/capacitance.hpp"

using namespace photocharge;
using namespace photocharge::electrostatics;
using namespace photocharge::test;

namespace {
CapacitanceOptions fixed(long long walks, int threads, unsigned long long seed = 3) {
  CapacitanceOptions o;
  o.min_walks = o.max_walks = walks;
  o.threads = threads;
  o.seed = seed;
  return o;
}
}  // namespace

TEST(Electrostatics, FixedWalksAreThreadIndependentAndConsistent) {
  const SensorModel m = split_spheres(0.01, 0.02);
  const CapacitanceResult a = tm_capacitance(m, fixed(3000, 1)), b = tm_capacitance(m, fixed(3000, 3));
  EXPECT_EQ(a.walks, 3000);
  EXPECT_EQ(a.C_T_F, b.C_T_F);
  EXPECT_EQ(a.steps, b.steps);
  ASSERT_EQ(a.housing.size(), 2u);
  EXPECT_EQ(a.housing[1].C_F, b.housing[1].C_F);
  // The housing total is the sum of its surfaces; nothing leaves the closed cavity.
  EXPECT_NEAR(a.housing_sum_F, a.housing[0].C_F + a.housing[1].C_F, 1e-12 * a.C_T_F);
  EXPECT_EQ(a.escaped_walks, 0);
  EXPECT_EQ(a.outside_F, 0.0);
  EXPECT_GT(a.steps, a.walks);
  // 3000 walks: within 5 sigma of the closed form (the faceting of a 24 x 48 sphere is < 1 %).
  const double exact = spheres(0.01, 0.02);
  EXPECT_NEAR(a.C_T_F, exact, 5 * a.C_T_stderr_F + 0.01 * exact);
  EXPECT_GT(a.gauss_area_m2, 4 * units::pi * 0.01 * 0.01);  // the Gaussian surface encloses the TM
}

TEST(Electrostatics, RefusesBadOptionsAndGeometry) {
  const SensorModel ok = concentric(0.01, 0.02, 1, false);
  CapacitanceOptions o = fixed(1000, 1);
  o.shell_rel = 0;
  EXPECT_THROW(tm_capacitance(ok, o), InputError);
  o = fixed(1000, 1);
  o.gauss_rel = 0.95;
  EXPECT_THROW(tm_capacitance(ok, o), InputError);
  o = fixed(1000, 1);
  o.max_walks = 500;
  EXPECT_THROW(tm_capacitance(ok, o), InputError);
  SensorModel flipped = ok;  // an inward TM
  for (std::size_t t = 0; t < flipped.triangles.size(); ++t)
    if (flipped.triangle_surface[t] == 0) std::swap(flipped.triangles[t][1], flipped.triangles[t][2]);
  EXPECT_THROW(tm_capacitance(flipped, fixed(1000, 1)), InputError);
  // A housing inside the TM.
  EXPECT_THROW(tm_capacitance(concentric(0.02, 0.01, 1, false), fixed(1000, 1)), InputError);
}
