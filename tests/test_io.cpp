// The apps-side physics of PLANT.json (io::build_plant): the switching principle's modes, rho+-,
// k_p and the equilibria, on a one-pair case worked by hand.
#include <gtest/gtest.h>

#include <cmath>

#include "photocharge/apps/emission_io.hpp"
#include "worked_tables.hpp"

using namespace photocharge;
using namespace photocharge::emission;

// One pair whose housing side is a bias_pos electrode at +-b (b = 0.3 V), monochromatic 250 nm,
// E = 0.7594 eV, m = 0.2; two LEDs: a (TM 0.3, housing 0.1) and b (TM 0.05, housing 0.4), yields
// 3e-5 (TM) and 1e-5 (housing). With M = P f QY / E_ph and F2(B) = (E - B)^2 / ((1 - m) E^2):
//   a at +b: rate = M_tm - M_h F2(b)        (TM side below its barrier, housing side above m E)
//   b at -b: rate = M_tm F2(b) - M_h
// a at +b charges fastest, b at -b discharges fastest; k_p = mean of -A_TM over the two.
// Equilibria: a at +b where M_tm F2(V - b) = M_h, V = b + E (1 - sqrt((1 - m) M_h / M_tm));
//             b at -b where M_tm = M_h F2(-b - V), V = -b - E (1 - sqrt((1 - m) M_tm / M_h)).
TEST(Io, BuildPlantMatchesTheOnePairCaseWorkedByHand) {
  const AbsorptionTable t = test::one_pair_two_leds();
  EmissionConfig c;
  c.peak_fraction = 0.2;
  c.test_mass = {3e-5, 4.2};
  c.housing = {1e-5, 4.2};
  c.tm_capacitance_F = 30e-12;
  c.bias_V = 0.3;
  c.source_power_W = {{"a", 1e-8}, {"b", 1e-8}};
  const PhotoemissionModel model(t, c);
  const io::Plant p = io::build_plant(model, c, 0.0);

  const double P = 1e-8, b = 0.3, m = 0.2;
  const double Eph_J = 6.62607015e-34 * 299792458.0 / 250e-9, e = 1.602176634e-19, k = e / 30e-12;
  const double E = Eph_J / e - 4.2;
  auto F2 = [&](double B) { return (E - B) * (E - B) / ((1 - m) * E * E); };
  auto dF2 = [&](double B) { return -2 * (E - B) / ((1 - m) * E * E); };
  auto M = [&](double f, double qy) { return P * f / Eph_J * qy; };
  const double Mtm_a = M(0.3, 3e-5), Mh_a = M(0.1, 1e-5), Mtm_b = M(0.05, 3e-5), Mh_b = M(0.4, 1e-5);
  ASSERT_GT(b, m * E);

  ASSERT_EQ(p.modes.size(), 4u);
  ASSERT_GE(p.positive_mode, 0);
  ASSERT_GE(p.negative_mode, 0);
  const io::PlantMode& pos = p.modes[static_cast<std::size_t>(p.positive_mode)];
  const io::PlantMode& neg = p.modes[static_cast<std::size_t>(p.negative_mode)];
  EXPECT_EQ(pos.source, "a");
  EXPECT_EQ(pos.bias_V, 0.3);
  EXPECT_EQ(neg.source, "b");
  EXPECT_EQ(neg.bias_V, -0.3);
  const double rate_pos = Mtm_a - Mh_a * F2(b), rate_neg = Mtm_b * F2(b) - Mh_b;
  EXPECT_NEAR(pos.lin.rate_e_per_s, rate_pos, 1e-12 * rate_pos);
  EXPECT_NEAR(neg.lin.rate_e_per_s, rate_neg, 1e-12 * std::abs(rate_neg));
  EXPECT_NEAR(p.rho_pos_mV_per_s, k * rate_pos * 1e3, 1e-12 * k * rate_pos * 1e3);
  EXPECT_NEAR(p.rho_neg_mV_per_s, -k * rate_neg * 1e3, 1e-12 * k * std::abs(rate_neg) * 1e3);
  // Slopes at 0 V: only the side in its upper branch moves: a+ through the housing side, b- through the TM side.
  const double A_pos = k * Mh_a * dF2(b), A_neg = k * Mtm_b * dF2(b);
  EXPECT_NEAR(pos.lin.A_TM_per_s, A_pos, 1e-12 * std::abs(A_pos));
  EXPECT_NEAR(neg.lin.A_TM_per_s, A_neg, 1e-12 * std::abs(A_neg));
  EXPECT_NEAR(p.k_p_per_s, -0.5 * (A_pos + A_neg), 1e-12 * std::abs(A_pos + A_neg));
  ASSERT_TRUE(pos.equilibrium_V.has_value());
  ASSERT_TRUE(neg.equilibrium_V.has_value());
  EXPECT_NEAR(*pos.equilibrium_V, b + E * (1 - std::sqrt((1 - m) * Mh_a / Mtm_a)), 1e-9);
  EXPECT_NEAR(*neg.equilibrium_V, -b - E * (1 - std::sqrt((1 - m) * Mtm_b / Mh_b)), 1e-9);
  EXPECT_NEAR(p.capacitance_pF, 30.0, 1e-12);
}
