// Photoemission: the escape fraction, its phase average, the model's limits and slopes, the seed's
// coefficients (eqs. 4-7), numerical integration of eqs. 1-3, the equilibrium finder.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <cstdint>
#include <numbers>

#include "photocharge/emission/escape.hpp"
#include "photocharge/emission/model.hpp"
#include "photocharge/emission/switching.hpp"
#include "worked_tables.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

using namespace photocharge;
using namespace photocharge::emission;
constexpr double kPi = std::numbers::pi;

namespace {

/// A table with three pairs: a ground wall, a bias_pos electrode and an injection electrode.
AbsorptionTable crafted_table(bool spectrum = true) {
  AbsorptionTable t;
  t.wavelength_bins_nm = spectrum ? std::vector<double>{244, 246, 248, 250, 252, 254, 256} : std::vector<double>{250};
  t.surfaces = {{"tm", Body::test_mass, Electrode::ground, 0.012696},
                {"wall", Body::housing, Electrode::ground, 1e-3},
                {"bias", Body::housing, Electrode::bias_pos, 2e-4},
                {"inj", Body::housing, Electrode::injection, 3e-4}};
  t.pairs = {{"wall", 1e-3, 1e-3, 3e-3}, {"bias", 2e-4, 2e-4, 3.5e-3}, {"inj", 3e-4, 3e-4, 2.9e-3}};
  SourceAbsorption s;
  s.name = "led";
  s.center_nm = 250;
  s.fwhm_nm = spectrum ? 5 : 0;
  s.photons = 1000;
  const std::vector<double> shape = spectrum ? std::vector<double>{0.05, 0.1, 0.2, 0.3, 0.2, 0.1, 0.05} : std::vector<double>{1.0};
  const double tm[] = {0.3, 0.1, 0.05}, h[] = {0.2, 0.15, 0.1};
  for (int p = 0; p < 3; ++p) {
    PairAbsorption pa;
    pa.housing = t.pairs[p].housing;
    for (double f : shape) {
      pa.tm_spectrum.push_back(tm[p] * f);
      pa.housing_spectrum.push_back(h[p] * f);
    }
    pa.tm_absorbed = tm[p];
    pa.housing_absorbed = h[p];
    s.pairs.push_back(pa);
  }
  t.sources = {s};
  return t;
}

EmissionConfig crafted_config() {
  EmissionConfig c;
  c.tm_coupling = TmCoupling::none;
  c.tm_coupling = TmCoupling::none;  // the seed's eq. 12, as the hand-worked cases assume
  c.source_power_W["led"] = 10e-9;
  c.tm_capacitance_F = 34.2e-12;
  return c;
}

}  // namespace

TEST(Escape, ContinuousWithContinuousSlopeAtTheBranchPoints) {
  const double E = 0.8, m = 0.2;
  for (double B : {0.0, m * E, E}) {
    const double eps = 1e-9;
    EXPECT_NEAR(escape_fraction(B - eps, E, m), escape_fraction(B + eps, E, m), 1e-8) << B;
    EXPECT_NEAR(escape_fraction_slope(B - eps, E, m), escape_fraction_slope(B + eps, E, m), 1e-7) << B;
  }
  EXPECT_EQ(escape_fraction(-1.0, E, m), 1.0);
  EXPECT_EQ(escape_fraction(E + 0.1, E, m), 0.0);
  EXPECT_NEAR(escape_fraction(m * E, E, m), 1 - m, 1e-15);
  // Slope vs finite differences.
  for (double B : {0.05, 0.3, 0.7}) {
    const double h = 1e-6;
    EXPECT_NEAR(escape_fraction_slope(B, E, m), (escape_fraction(B + h, E, m) - escape_fraction(B - h, E, m)) / (2 * h), 1e-7);
  }
}

TEST(Escape, MatchesDirectNumericalIntegrationOfTheTriangularDistribution) {
  // Seed eqs. 1 and 3 (corrected): f(x) = 2x/(m Vmax^2) on [0, m Vmax], 2(1 - x/Vmax)/((1-m) Vmax) above.
  const double E = 0.76, m = 0.2;
  auto f = [&](double x) {
    if (x < 0 || x > E) return 0.0;
    return x <= m * E ? 2 * x / (m * E * E) : 2 * (1 - x / E) / ((1 - m) * E);
  };
  for (double B : {-0.2, 0.0, 0.05, 0.152, 0.3, 0.6, 0.75, 0.9}) {
    const int n = 200000;
    double num = 0, den = 0;
    for (int i = 0; i < n; ++i) {
      const double x = (i + 0.5) * E / n;
      den += f(x);
      if (x > B) num += f(x);
    }
    EXPECT_NEAR(escape_fraction(B, E, m), num / den, 2e-5) << B;  // midpoint rule with a step edge: O(1/n)
  }
}

TEST(Escape, PhaseAverageIsExact) {
  const double m = 0.2;
  for (double E : {0.5, 0.9})
    for (double a : {0.3, 5.0})
      for (double b0 : {-6.0, -0.2, 0.1, 0.45, 1.0, 5.5}) {
        const int n = 400000;
        double brute = 0, brute_slope = 0;
        for (int i = 0; i < n; ++i) {
          const double phi = 2 * kPi * (i + 0.5) / n;
          brute += escape_fraction(b0 + a * std::sin(phi), E, m);
          brute_slope += escape_fraction_slope(b0 + a * std::sin(phi), E, m);
        }
        brute /= n;
        brute_slope /= n;
        EXPECT_NEAR(escape_fraction_phase_average(b0, a, E, m), brute, 1e-6 * std::max(brute, 1e-3)) << E << " " << a << " " << b0;
        EXPECT_NEAR(escape_fraction_slope_phase_average(b0, a, E, m), brute_slope, 1e-5 * std::max(std::abs(brute_slope), 1e-2));
      }
}

TEST(Escape, PhaseAveragedSumsSharingTheirBinsNodesEqualSumsBuiltAloneBitForBit) {
  // Sums that share bins (same E_max, amplitude of either sign, spec, window, grid) and sums that
  // do not (another amplitude, another lit set and so another grid, a pulse, the uniform law),
  // built through one PhaseAverageNodes in an order that reuses entries, against each built alone.
  struct Case {
    std::vector<double> w, E;
    EscapeSpec spec;
    double a;
    PhaseWindow window;
  };
  const EscapeSpec tri{EnergyDistribution::triangular, AngularDistribution::normal, 0.2};
  const EscapeSpec uni{EnergyDistribution::uniform, AngularDistribution::normal, 0.2};
  const std::vector<double> E = {0.6, 0.76, 0.9};
  const std::vector<Case> cases = {
      {{1.0, 2.0, 0.5}, E, tri, 5.0, {}},        {{0.3, 0.0, 7.0}, E, tri, -5.0, {}},      {{2.0, 1.0, 0.25}, E, tri, -5.0, {}},
      {{1.0, 2.0, 0.0}, E, tri, 5.0, {}},        {{1.0, 2.0, 0.5}, E, tri, 1.5, {}},       {{1.0, 2.0, 0.5}, E, tri, 5.0, {40.0, 0.3}},
      {{1.0, 2.0, 0.5}, E, tri, -5.0, {40.0, 0.3}}, {{1.0, 2.0, 0.5}, E, tri, 5.0, {130.0, 0.3}}, {{1.0, 2.0, 0.5}, E, uni, 5.0, {}},
      {{4.0, 1.0, 3.0}, E, uni, -5.0, {}}};
  PhaseAverageNodes nodes;
  const auto bits = [](double x) { return std::bit_cast<std::uint64_t>(x); };
  for (int pass = 0; pass < 2; ++pass)  // the second pass finds every bin in the cache
    for (std::size_t k = 0; k < cases.size(); ++k) {
      const Case& c = cases[k];
      const PhaseAveragedEscapeSum shared(c.w, c.E, c.spec, c.a, c.window, 1e-3, &nodes), alone(c.w, c.E, c.spec, c.a, c.window);
      for (double B = -7; B < 7; B += 0.00731) {
        ASSERT_EQ(bits(shared.value(B)), bits(alone.value(B))) << k << " " << B;
        ASSERT_EQ(bits(shared.slope(B)), bits(alone.slope(B))) << k << " " << B;
      }
    }
  // Against the terms: the shared sums are the sums (not merely equal to one another).
  const PhaseAveragedEscapeSum avg(cases[2].w, E, tri, -5.0, {}, 1e-3, &nodes);
  for (double B = -6; B < 6; B += 0.0731) {
    double va = 0;
    for (int b = 0; b < 3; ++b) va += cases[2].w[b] * escape_fraction_phase_average(B, 5.0, E[b], 0.2);
    EXPECT_NEAR(avg.value(B), va, 1e-6 * 3.25) << B;
  }
}

TEST(Escape, SumsMatchTheirTerms) {
  const std::vector<double> w = {1.0, 2.0, 0.5}, E = {0.6, 0.76, 0.9};
  const double m = 0.2, a = 5.0;
  const EscapeSum sum(w, E, m);
  const PhaseAveragedEscapeSum avg(w, E, m, a);
  for (double B = -7; B < 7; B += 0.0137) {
    double v = 0, s = 0, va = 0, sa = 0;
    for (int b = 0; b < 3; ++b) {
      v += w[b] * escape_fraction(B, E[b], m);
      s += w[b] * escape_fraction_slope(B, E[b], m);
      va += w[b] * escape_fraction_phase_average(B, a, E[b], m);
      sa += w[b] * escape_fraction_slope_phase_average(B, a, E[b], m);
    }
    EXPECT_NEAR(sum.value(B), v, 1e-13);
    EXPECT_NEAR(sum.slope(B), s, 1e-12);
    EXPECT_NEAR(avg.value(B), va, 1e-6 * 3.5);  // cubic Hermite between exact 1 mV nodes
    EXPECT_NEAR(avg.slope(B), sa, 1e-4);
  }
}

TEST(Escape, ALargeAmplitudeCoarsensTheGridNotTheWorkAndStaysWithinItsInterpolationBound) {
  // At |a| = 1e4 V the 1 meV grid would hold 2e7 nodes a bin; the grid is capped at kMaxPhaseNodes
  // (step 2a / 65536 = 0.31 V). The average against the exact arcsine average of each bin: cubic
  // Hermite between exact nodes errs at most by a fraction of the average's change over one cell,
  // which is largest at the turning points, where the arcsine measure within h of the edge is
  // (1/pi) sqrt(2 h / a) of the weight W.
  const std::vector<double> w = {1.0, 2.0, 0.5}, E = {0.6, 0.76, 0.9};
  const double W = 3.5, m = 0.2;
  for (const double a : {200.0, 1e4}) {
    const PhaseAveragedEscapeSum avg(w, E, EscapeSpec{EnergyDistribution::triangular, AngularDistribution::normal, m}, a, PhaseWindow{});
    const double h = std::max(1e-3, (2 * a + 0.9) / static_cast<double>(kMaxPhaseNodes - 1));
    const double bound = W * std::sqrt(2 * h / a) / std::numbers::pi;
    double worst = 0;
    for (double B = -1.02 * a; B < 1.02 * a; B += a / 1777.7) {
      double va = 0;
      for (int b = 0; b < 3; ++b) va += w[b] * escape_fraction_phase_average(B, a, E[b], m);
      worst = std::max(worst, std::abs(avg.value(B) - va));
    }
    // Near each turning point, finer.
    for (const double edge : {-a, a})
      for (double B = edge - 3; B < edge + 3; B += 0.0137) {
        double va = 0;
        for (int b = 0; b < 3; ++b) va += w[b] * escape_fraction_phase_average(B, a, E[b], m);
        worst = std::max(worst, std::abs(avg.value(B) - va));
      }
    EXPECT_LT(worst, bound) << "a = " << a << " V, h = " << h << " V";
  }
  // The Fowler-DuBridge (tabulated) kind at 1e4 V, against the average written as an integral
  // over B: with B = b0 + a sin(phi) arcsine-distributed, <F> = P(B <= 0) + Int_0^Emax+tail F(B)
  // rho(B) dB, rho = 1 / (pi sqrt(a^2 - (B - b0)^2)) (F = 1 below 0; Simpson on 4000 cells).
  const EscapeSpec fd{EnergyDistribution::fowler_dubridge, AngularDistribution::normal, 0.2, 293.15};
  const double a = 1e4, pi = std::numbers::pi;
  const TabulatedEscapeSum tab(w, E, fd, a, PhaseWindow{});
  const double top = 0.9 + 40 * 0.025262;
  const double h = (2 * a + top) / static_cast<double>(kMaxPhaseNodes - 1);
  for (const double b0 : {-9000.0, -2500.0, 0.3, 4321.0, 9990.0}) {
    const int n = 4000;
    double integral = 0;
    for (int i = 0; i <= n; ++i) {
      const double B = top * i / n, c = i == 0 || i == n ? 1 : (i % 2 ? 4 : 2);
      double f = 0;
      for (int b = 0; b < 3; ++b) f += w[b] * escape_fraction(B, E[b], fd);
      integral += c * f / (pi * std::sqrt(a * a - (B - b0) * (B - b0)));
    }
    const double exact = W * (0.5 + std::asin(-b0 / a) / pi) + integral * top / n / 3;
    EXPECT_NEAR(tab.value(b0), exact, W * std::sqrt(2 * h / a) / pi) << b0;
  }
}

TEST(Model, LimitsAtLargePotentials) {
  const AbsorptionTable t = crafted_table();
  EmissionConfig c = crafted_config();
  c.injection_amplitude_V = 5.0;
  const PhotoemissionModel model(t, c);
  const double P = 10e-9;
  // Large negative V_TM: every TM photoelectron leaves, none from the housing arrives.
  EXPECT_NEAR(model.rate_e_per_s(0, P, 1.0, -50), model.tm_emission_e_per_s(0, P), 1e-9 * model.tm_emission_e_per_s(0, P));
  // Large positive: the converse.
  EXPECT_NEAR(model.rate_e_per_s(0, P, 1.0, 50), -model.housing_emission_e_per_s(0, P), 1e-9 * model.housing_emission_e_per_s(0, P));
  // Scale: 10 nW at ~250 nm is 1.26e10 photons/s; TM absorbs 45 %, QY 3.1e-5.
  const double photons = 10e-9 / units::photon_energy_J(250.0);
  EXPECT_NEAR(model.tm_emission_e_per_s(0, P), photons * 0.45 * 3.1e-5, 0.01 * photons * 0.45 * 3.1e-5);
  EXPECT_NEAR(model.dvdt_V_per_s(0, P, 1, 0.1), model.rate_e_per_s(0, P, 1, 0.1) * units::elementary_charge_C / 34.2e-12, 1e-20);
}

TEST(Model, MonochromaticModeReproducesTheSeedCoefficients) {
  // One ground pair, TM side only: N_TM->k = a dV + b dV^2 + c with the seed's eqs. 5-7,
  // M = P L QY / (h nu).
  AbsorptionTable t = crafted_table(false);
  t.pairs.resize(1);
  t.sources[0].pairs.resize(1);
  t.sources[0].pairs[0].housing_absorbed = 0;
  t.sources[0].pairs[0].housing_spectrum = {0};
  EmissionConfig c = crafted_config();
  c.spectral = false;
  const PhotoemissionModel model(t, c);
  const double P = 10e-9, m = 0.2, e = units::elementary_charge_C;
  const double hnu = units::photon_energy_J(250.0), phi = 4.2 * e;
  const double M = P * 0.3 * 3.1e-5 / hnu;
  const double E = hnu - phi, Vmax = E / e;
  for (double dv : {-1.0, 0.02, 0.1, 0.2, 0.5, 0.7, 1.0}) {
    double a = 0, b = 0, cc = 0;
    if (dv < m * Vmax) cc = M;
    if (dv > 0 && dv < m * Vmax) b = -M * e * e / (m * E * E);
    if (dv > m * Vmax && dv < Vmax) {
      a = -2 * e * M / ((1 - m) * E);
      b = M * e * e / ((1 - m) * E * E);
      cc = M / (1 - m);
    }
    const double seed = dv > Vmax ? 0.0 : a * dv + b * dv * dv + cc;
    EXPECT_NEAR(model.rate_e_per_s(0, P, 0.0, dv), seed, 1e-9 * M) << dv;
  }
}

TEST(Model, SlopesMatchFiniteDifferences) {
  const AbsorptionTable t = crafted_table();
  for (TmCoupling coupling : {TmCoupling::none, TmCoupling::capacitive}) {
    EmissionConfig c = crafted_config();
    c.tm_coupling = coupling;
    const PhotoemissionModel model(t, c);
    const double P = 10e-9;
    for (double bias : {-1.0, 1.0, 2.5})
      for (double v : {-0.4, 0.013, 0.3, 1.2}) {
        const double h = 1e-5;
        const double fd_v = (model.rate_e_per_s(0, P, bias, v + h) - model.rate_e_per_s(0, P, bias, v - h)) / (2 * h);
        const double fd_b = (model.rate_e_per_s(0, P, bias + h, v) - model.rate_e_per_s(0, P, bias - h, v)) / (2 * h);
        const double scale = model.tm_emission_e_per_s(0, P);
        EXPECT_NEAR(model.rate_slope_vtm(0, P, bias, v), fd_v, 1e-4 * scale) << bias << " " << v;
        EXPECT_NEAR(model.rate_slope_bias(0, P, bias, v), fd_b, 1e-4 * scale) << bias << " " << v;
      }
  }
}

TEST(Model, RateAndSlopesInOnePassEqualTheThreeMembersBitForBit) {
  // Every kind of channel sum: dc (with and without a pulse's duty), phase-averaged under the
  // injection, and tabulated (the Fowler-DuBridge energies), under both couplings.
  const AbsorptionTable t = crafted_table();
  std::vector<EmissionConfig> configs;
  for (TmCoupling coupling : {TmCoupling::none, TmCoupling::capacitive})
    for (double injection : {0.0, 5.0})
      for (EnergyDistribution energy : {EnergyDistribution::triangular, EnergyDistribution::uniform, EnergyDistribution::fowler_dubridge}) {
        EmissionConfig c = crafted_config();
        c.tm_coupling = coupling;
        c.injection_amplitude_V = injection;
        c.test_mass.energy_distribution = c.housing.energy_distribution = energy;
        configs.push_back(c);
      }
  EmissionConfig pulsed = crafted_config();
  pulsed.injection_amplitude_V = 0;
  pulsed.source_pulse["led"] = PhaseWindow{30.0, 0.4};
  configs.push_back(pulsed);
  const auto bits = [](double x) { return std::bit_cast<std::uint64_t>(x); };
  long compared = 0;
  for (const EmissionConfig& c : configs) {
    const PhotoemissionModel model(t, c);
    for (double bias : {-1.0, 1.0, 2.5}) {
      std::vector<double> vs;
      for (double v = -3; v <= 3; v += 0.0137) vs.push_back(v);
      for (double corner : model.rate_corners_V(0, bias))
        for (double d : {-1e-9, 0.0, 1e-9}) vs.push_back(corner + d);
      for (double v : vs)
        for (bool with_bias : {false, true}) {
          const double P = 10e-9;
          const auto r = model.rate_and_slopes(0, P, bias, v, with_bias);
          ASSERT_EQ(bits(r.rate_e_per_s), bits(model.rate_e_per_s(0, P, bias, v))) << bias << " " << v;
          ASSERT_EQ(bits(r.slope_vtm_e_per_s_per_V), bits(model.rate_slope_vtm(0, P, bias, v))) << bias << " " << v;
          ASSERT_EQ(bits(r.slope_bias_e_per_s_per_V), bits(with_bias ? model.rate_slope_bias(0, P, bias, v) : 0.0)) << bias << " " << v;
          ++compared;
        }
    }
  }
  EXPECT_GT(compared, 10000);
}

TEST(Model, InjectionAveragingMatchesBruteForceOverPhase) {
  const AbsorptionTable t = crafted_table();
  EmissionConfig c = crafted_config();
  c.injection_amplitude_V = 5.0;
  // Exact check on the injection pair alone: its rate equals the phase-average of the DC model.
  AbsorptionTable inj = t;
  inj.pairs = {t.pairs[2]};
  inj.sources[0].pairs = {t.sources[0].pairs[2]};
  const PhotoemissionModel model(inj, c);
  const double P = 10e-9;
  for (double v : {-0.3, 0.0, 0.4}) {
    const int n = 4000;
    double brute = 0;
    for (int i = 0; i < n; ++i) {
      EmissionConfig ci = c;
      ci.injection_amplitude_V = 0;
      ci.injection_dc_V = 5.0 * std::sin(2 * kPi * (i + 0.5) / n);
      brute += PhotoemissionModel(inj, ci).rate_e_per_s(0, P, 1.0, v);
    }
    brute /= n;
    EXPECT_NEAR(model.rate_e_per_s(0, P, 1.0, v), brute, 1e-6 * model.tm_emission_e_per_s(0, P)) << v;
  }
}

TEST(Model, RejectsBadParameters) {
  const AbsorptionTable t = crafted_table();
  EmissionConfig c = crafted_config();
  c.peak_fraction = 1.0;
  EXPECT_THROW(PhotoemissionModel(t, c), InputError);
  c = crafted_config();
  c.test_mass.quantum_yield = -1;
  EXPECT_THROW(PhotoemissionModel(t, c), InputError);
  AbsorptionTable none = t;
  none.pairs.clear();
  EXPECT_THROW(PhotoemissionModel(none, crafted_config()), InputError);
}

TEST(Roots, FindsEveryRootOfACraftedCurveWithItsSlopeAndStability) {
  auto f = [](double v) { return -(v - 1) * (v + 0.5) * (v - 2); };
  auto df = [](double v) { return -((v + 0.5) * (v - 2) + (v - 1) * (v - 2) + (v - 1) * (v + 0.5)); };
  const auto roots = find_roots(f, df, -5, 0.01, 5);
  ASSERT_EQ(roots.size(), 3u);
  EXPECT_NEAR(roots[0].v_V, -0.5, 1e-12);
  EXPECT_NEAR(roots[1].v_V, 1.0, 1e-12);
  EXPECT_NEAR(roots[2].v_V, 2.0, 1e-12);
  EXPECT_TRUE(roots[0].stable);
  EXPECT_FALSE(roots[1].stable);
  EXPECT_TRUE(roots[2].stable);
  EXPECT_NEAR(roots[1].slope_per_s, df(1.0), 1e-9);
  EXPECT_TRUE(find_roots([](double) { return 1.0; }, df, -1, 0.1, 1).empty());
}

// The switching principle, once (emission/switching.hpp), on a case worked by hand: one pair whose
// housing side is a bias_pos electrode at +-5 V, monochromatic 250 nm light (E_max = 4.959 -
// 4.2 = 0.76 eV < 5 eV). At V_TM = 0 and +5 V every TM photoelectron crosses and none from the
// housing: rate = N_TM; at -5 V the reverse: rate = -N_h; N = P f QY / E_ph.
TEST(Switching, PicksTheModesWorkedOutByHand) {
  const AbsorptionTable t = test::one_pair_two_leds();
  EmissionConfig c;
  c.tm_coupling = TmCoupling::none;
  c.test_mass = {3e-5, 4.2};
  c.housing = {1e-5, 4.2};
  c.tm_capacitance_F = 30e-12;
  c.source_power_W = {{"a", 1e-8}, {"b", 1e-8}};
  const PhotoemissionModel m(t, c);
  const double Eph = 6.62607015e-34 * 299792458.0 / 250e-9, k = 1.602176634e-19 / 30e-12;  // CODATA exact h, c, e
  auto n = [&](double P, double f, double qy) { return P * f / Eph * qy; };
  // a: +5 V charges at N_TM(a) = 1e-8 0.3 3e-5 / Eph; b: -5 V discharges at N_h(b) (0.4 x 1e-5 beats a's 0.1 x 1e-5).
  SwitchingModes s = choose_switching_modes(m, {1e-8, 1e-8}, 5.0, 0.0);
  EXPECT_EQ(s.charging.source, 0);
  EXPECT_EQ(s.charging.bias_V, 5.0);
  EXPECT_NEAR(s.charging.dvdt_V_per_s, k * n(1e-8, 0.3, 3e-5), 1e-12 * k * n(1e-8, 0.3, 3e-5));
  EXPECT_EQ(s.discharging.source, 1);
  EXPECT_EQ(s.discharging.bias_V, -5.0);
  EXPECT_NEAR(s.discharging.dvdt_V_per_s, -k * n(1e-8, 0.4, 1e-5), 1e-12 * k * n(1e-8, 0.4, 1e-5));
  // Ten times the power on b: its +5 V mode (0.05 x 10 = 0.5 > 0.3) now charges fastest.
  s = choose_switching_modes(m, {1e-8, 1e-7}, 5.0, 0.0);
  EXPECT_EQ(s.charging.source, 1);
  EXPECT_NEAR(s.charging.dvdt_V_per_s, k * n(1e-7, 0.05, 3e-5), 1e-12 * k * n(1e-7, 0.05, 3e-5));
  // A source left out (negative power) is never chosen; with only a, a discharges too.
  s = choose_switching_modes(m, {1e-8, -1.0}, 5.0, 0.0);
  EXPECT_EQ(s.charging.source, 0);
  EXPECT_EQ(s.discharging.source, 0);
  EXPECT_NEAR(s.discharging.dvdt_V_per_s, -k * n(1e-8, 0.1, 1e-5), 1e-12 * k * n(1e-8, 0.1, 1e-5));
  // No light: no mode.
  s = choose_switching_modes(m, {0.0, 0.0}, 5.0, 0.0);
  EXPECT_EQ(s.charging.source, -1);
  EXPECT_EQ(s.discharging.source, -1);
}

// The seed's linearisation (eqs. 13-16) and the exact slopes on a two-pair case worked by hand:
// a bias_pos pair at +b and a bias_neg pair at -b, b = 0.3 V, V_TM0 = 0.05 V, monochromatic
// 250 nm (E = 4.9594 - 4.2 = 0.7594 eV, m E = 0.1519 eV). Barriers: pair p (housing at +b): TM
// side -0.25 eV (all escape), housing side +0.25 eV (upper branch F = (E - B)^2 / ((1 - m) E^2));
// pair n (housing at -b): TM side +0.35 eV (upper branch), housing side -0.35 eV (all escape).
TEST(Model, LinearizationMatchesTheTwoPairCaseWorkedByHand) {
  AbsorptionTable t;
  t.wavelength_bins_nm = {250};
  t.surfaces = {{"tm", Body::test_mass, Electrode::ground, 1e-2},
                {"p", Body::housing, Electrode::bias_pos, 1e-3},
                {"n", Body::housing, Electrode::bias_neg, 1e-3}};
  t.pairs = {{"p", 1e-3, 1e-3, 3e-3}, {"n", 1e-3, 1e-3, 3e-3}};
  SourceAbsorption s;
  s.name = "led";
  s.center_nm = 250;
  s.photons = 1000;
  const double f_tm[] = {0.2, 0.3}, f_h[] = {0.15, 0.25};
  for (int p = 0; p < 2; ++p) {
    PairAbsorption pa;
    pa.housing = p == 0 ? "p" : "n";
    pa.tm_spectrum = {f_tm[p]};
    pa.housing_spectrum = {f_h[p]};
    pa.tm_absorbed = f_tm[p];
    pa.housing_absorbed = f_h[p];
    s.pairs.push_back(pa);
  }
  t.sources = {s};
  EmissionConfig c;
  c.tm_coupling = TmCoupling::none;
  c.peak_fraction = 0.2;
  c.test_mass = {3e-5, 4.2};
  c.housing = {1e-5, 4.2};
  c.tm_capacitance_F = 30e-12;
  c.source_power_W = {{"led", 1e-8}};
  const PhotoemissionModel model(t, c);
  const double P = 1e-8, b = 0.3, v0 = 0.05, m = 0.2;
  const double Eph_J = 6.62607015e-34 * 299792458.0 / 250e-9, e = 1.602176634e-19, k = e / 30e-12;
  const double E = Eph_J / e - 4.2;
  auto F2 = [&](double B) { return (E - B) * (E - B) / ((1 - m) * E * E); };
  auto dF2 = [&](double B) { return -2 * (E - B) / ((1 - m) * E * E); };
  const double M_tm_p = P * f_tm[0] / Eph_J * 3e-5, M_h_p = P * f_h[0] / Eph_J * 1e-5;
  const double M_tm_n = P * f_tm[1] / Eph_J * 3e-5, M_h_n = P * f_h[1] / Eph_J * 1e-5;
  const double Bh_p = b - v0, Bt_n = v0 + b;  // 0.25, 0.35 eV
  ASSERT_GT(Bh_p, m * E);
  ASSERT_LT(Bt_n, E);
  const double rate = M_tm_p - M_h_p * F2(Bh_p) + M_tm_n * F2(Bt_n) - M_h_n;
  const double slope = M_h_p * dF2(Bh_p) + M_tm_n * dF2(Bt_n);   // d rate / d V_TM
  const double kbias = -M_h_p * dF2(Bh_p) + M_tm_n * dF2(Bt_n);  // d rate / d V_bias
  // Seed coefficients of the active pieces (eqs. 5-6 in B): a = -2 M / ((1 - m) E), b = M / ((1 - m) E^2).
  const double a_h_p = -2 * M_h_p / ((1 - m) * E), a_t_n = -2 * M_tm_n / ((1 - m) * E);
  const double b_h_p = M_h_p / ((1 - m) * E * E), b_t_n = M_tm_n / ((1 - m) * E * E);
  const double da_p = a_h_p, da_n = a_t_n;     // eq. 9: the two sides' a (the TM side of p and the housing side of n are flat)
  const double db_p = -b_h_p, db_n = b_t_n;    // eq. 10: b of the TM side minus b of the housing side
  const Linearization L = model.linearize(0, P, b, v0);
  const double tol = 1e-12;
  EXPECT_NEAR(L.rate_e_per_s, rate, tol * std::abs(rate));
  EXPECT_NEAR(L.dvdt_V_per_s, k * rate, tol * std::abs(k * rate));
  EXPECT_NEAR(L.A_TM_per_s, k * slope, tol * std::abs(k * slope));
  EXPECT_NEAR(L.k_bias_per_s, k * kbias, tol * std::abs(k * kbias));
  EXPECT_NEAR(L.A_TM_seed_per_s, k * (da_p + da_n), tol * std::abs(k * (da_p + da_n)));            // eq. 14
  EXPECT_NEAR(L.A_bias_per_s, k * (-da_p + da_n), tol * std::abs(k * (-da_p + da_n)));             // eq. 15, V_p = +b, V_n = -b
  EXPECT_NEAR(L.B_bias_per_V_s, k * (db_p + db_n), tol * std::abs(k * (db_p + db_n)));             // eq. 16
  // The seed's A_TM is the linear coefficient; the exact slope adds 2 Delta b Delta V per pair.
  const double diff = k * (2 * (v0 - b) * db_p + 2 * (v0 + b) * db_n);
  EXPECT_NEAR(L.A_TM_per_s - L.A_TM_seed_per_s, diff, 1e-9 * std::abs(diff));
  EXPECT_GT(std::abs(diff), 1e-3 * std::abs(L.A_TM_per_s));  // the difference is real here, not rounding
}

// The TM's capacitive coupling (tm_coupling = capacitive): with charge Q the TM sits at
// Q / C_T + sum_k (C_k / C_T) V_k, so every pair sees the TM at v + (kappa_pos - kappa_neg) bias
// + kappa_inj A sin(phi). Brute force: the phase average of the decoupled static model with the
// injection electrodes at A sin(phi) and the TM moved by hand.
TEST(Model, CapacitiveCouplingMatchesBruteForceOverPhase) {
  const AbsorptionTable t = crafted_table();  // wall, bias and injection pairs
  EmissionConfig c = crafted_config();
  c.injection_amplitude_V = 5.0;
  c.tm_coupling = TmCoupling::capacitive;
  const PhotoemissionModel model(t, c);
  const CouplingSummary& k = model.coupling();
  ASSERT_GT(k.kappa_injection, 0.0);
  ASSERT_LT(k.kappa_injection, 1.0);
  ASSERT_GT(k.kappa_pos, 0.0);
  EXPECT_EQ(k.coupling_source, "parallel plates");
  // kappa from the pairs' parallel plates: C_k / C_T of that one solution (the plates' sum),
  // whatever C_T is configured for the charge (a pinned C_T never rescales the couplings).
  double inj = 0, plates = 0;
  for (const auto& p : t.pairs) {
    plates += units::epsilon0_F_per_m * p.tm_area_m2 / p.gap_m;
    if (t.find_surface(p.housing)->electrode == Electrode::injection) inj += units::epsilon0_F_per_m * p.tm_area_m2 / p.gap_m;
  }
  ASSERT_NE(model.capacitance_F(), plates);  // the configured C_T differs: the test can tell them apart
  EXPECT_NEAR(k.kappa_injection, inj / plates, 1e-12);
  EXPECT_NEAR(k.ac_amplitude_V, 5.0 * inj / plates, 1e-12);
  const double P = 10e-9, bias = 1.0;
  EmissionConfig cs = c;
  cs.injection_amplitude_V = 0;
  cs.tm_coupling = TmCoupling::none;
  const int n = 4000;
  std::vector<PhotoemissionModel> statics;
  statics.reserve(n);
  for (int i = 0; i < n; ++i) {
    cs.injection_dc_V = 5.0 * std::sin(2 * kPi * (i + 0.5) / n);
    statics.emplace_back(t, cs);
  }
  const double offset = (k.kappa_pos - k.kappa_neg) * bias;
  for (double v : {-0.3, 0.0, 0.4}) {
    double brute = 0;
    for (int i = 0; i < n; ++i)
      brute += statics[i].rate_e_per_s(0, P, bias, v + offset + k.kappa_injection * 5.0 * std::sin(2 * kPi * (i + 0.5) / n));
    brute /= n;
    EXPECT_NEAR(model.rate_e_per_s(0, P, bias, v), brute, 1e-6 * model.tm_emission_e_per_s(0, P)) << v;
  }
  // Decoupled, the non-injection pairs see no oscillation and the bias does not move the TM.
  c.tm_coupling = TmCoupling::none;
  EXPECT_GT(std::abs(PhotoemissionModel(t, c).rate_e_per_s(0, P, bias, 0.0) - model.rate_e_per_s(0, P, bias, 0.0)),
            1e-3 * model.tm_emission_e_per_s(0, P));
}

// A field solution's couplings replace the parallel plates: kappa = C_k / C_T with C_T the
// sensor's, and a single bias electrode that carries all of C_T makes the TM follow it exactly,
// so the bias no longer changes the rate.
TEST(Model, FieldCouplingsSetKappaAndAnEnclosingElectrodeCancelsTheBias) {
  const AbsorptionTable t = test::one_pair_two_leds();
  EmissionConfig c;
  c.test_mass = {3e-5, 4.2};
  c.housing = {1e-5, 4.2};
  c.tm_coupling = TmCoupling::capacitive;
  c.sensor_capacitance_F = 40e-12;
  c.surface_capacitance_F = {{t.pairs[0].housing, 40e-12}};
  const PhotoemissionModel m(t, c);
  EXPECT_EQ(m.coupling().capacitance_source, "field solution");
  EXPECT_EQ(m.coupling().coupling_source, "field solution");
  EXPECT_DOUBLE_EQ(m.capacitance_F(), 40e-12);
  EXPECT_DOUBLE_EQ(m.coupling().kappa_pos, 1.0);
  const double P = 10e-9;
  for (double v : {-0.2, 0.0, 0.3}) {
    EXPECT_NEAR(m.rate_e_per_s(0, P, 0.7, v), m.rate_e_per_s(0, P, -0.7, v), 1e-12 * m.tm_emission_e_per_s(0, P)) << v;
    EXPECT_NEAR(m.rate_slope_bias(0, P, 0.7, v), 0.0, 1e-12 * m.tm_emission_e_per_s(0, P)) << v;
  }
  // Half of C_T on the electrode: the TM follows it half-way, the pair sees (v - b / 2), which is
  // the decoupled model at half the bias.
  c.surface_capacitance_F = {{t.pairs[0].housing, 20e-12}};
  const PhotoemissionModel half(t, c);
  EmissionConfig d = c;
  d.tm_coupling = TmCoupling::none;
  const PhotoemissionModel dec(t, d);
  for (double v : {-0.2, 0.0, 0.3})
    EXPECT_NEAR(half.rate_e_per_s(0, P, 0.8, v), dec.rate_e_per_s(0, P, 0.4, v), 1e-12 * m.tm_emission_e_per_s(0, P)) << v;
  // A pinned C_T wins over the sensor's.
  c.tm_capacitance_F = 34.2e-12;
  EXPECT_DOUBLE_EQ(PhotoemissionModel(t, c).capacitance_F(), 34.2e-12);
  EXPECT_EQ(PhotoemissionModel(t, c).coupling().capacitance_source, "configured");
}

// PLANT.json's physics (summarize_actuator): the switching principle's modes, rho+-, k_p and
// the equilibria, on a one-pair case worked by hand.
// One pair whose housing side is a bias_pos electrode at +-b (b = 0.3 V), monochromatic 250 nm,
// E = 0.7594 eV, m = 0.2; two LEDs: a (TM 0.3, housing 0.1) and b (TM 0.05, housing 0.4), yields
// 3e-5 (TM) and 1e-5 (housing). With M = P f QY / E_ph and F2(B) = (E - B)^2 / ((1 - m) E^2):
//   a at +b: rate = M_tm - M_h F2(b)        (TM side below its barrier, housing side above m E)
//   b at -b: rate = M_tm F2(b) - M_h
// a at +b charges fastest, b at -b discharges fastest; k_p = mean of -A_TM over the two.
// Equilibria: a at +b where M_tm F2(V - b) = M_h, V = b + E (1 - sqrt((1 - m) M_h / M_tm));
//             b at -b where M_tm = M_h F2(-b - V), V = -b - E (1 - sqrt((1 - m) M_tm / M_h)).
TEST(Emission, ActuatorSummaryMatchesTheOnePairCaseWorkedByHand) {
  const AbsorptionTable t = test::one_pair_two_leds();
  EmissionConfig c;
  c.tm_coupling = TmCoupling::none;
  c.peak_fraction = 0.2;
  c.test_mass = {3e-5, 4.2};
  c.housing = {1e-5, 4.2};
  c.tm_capacitance_F = 30e-12;
  c.bias_V = 0.3;
  c.source_power_W = {{"a", 1e-8}, {"b", 1e-8}};
  const PhotoemissionModel model(t, c);
  const ActuatorSummary p = emission::summarize_actuator(model, c, 0.0);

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
  const ActuatorMode& pos = p.modes[static_cast<std::size_t>(p.positive_mode)];
  const ActuatorMode& neg = p.modes[static_cast<std::size_t>(p.negative_mode)];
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

// Yield against photon energy. The references are computed here from the table's spectrum,
// independently of the model's escape sums: with every electron escaping (V_TM far below the
// housing), the TM's current is sum_b P x photons_b x Y(E_b).
TEST(Yield, FowlerScalesEachBinAndMonochromaticIsUnchanged) {
  const AbsorptionTable t = crafted_table();
  EmissionConfig c = crafted_config();
  c.test_mass.yield_model = YieldModel::fowler;
  c.housing.yield_model = YieldModel::fowler;
  const double P = 10e-9, phi = 4.2;
  const PhotoemissionModel fowler(t, c);
  const auto E = [](double nm) { return units::photon_energy_J(nm) / units::elementary_charge_C; };
  double expect = 0;
  for (std::size_t b = 0; b < t.wavelength_bins_nm.size(); ++b) {
    double absorbed = 0;
    for (const auto& pa : t.sources[0].pairs) absorbed += pa.tm_spectrum[b];
    const double r = (E(t.wavelength_bins_nm[b]) - phi) / (E(250.0) - phi);
    expect += P * absorbed / units::photon_energy_J(t.wavelength_bins_nm[b]) * 3.1e-5 * r * r;
  }
  EXPECT_NEAR(fowler.tm_emission_e_per_s(0, P), expect, 1e-12 * expect);
  EXPECT_NEAR(fowler.rate_e_per_s(0, P, 1.0, -50), expect, 1e-9 * expect);
  // Shorter wavelengths carry more energy above phi: the spectrum's blue half gains more than the red half loses.
  const PhotoemissionModel constant(t, crafted_config());
  EXPECT_GT(fowler.tm_emission_e_per_s(0, P), constant.tm_emission_e_per_s(0, P));
  // At the reference wavelength itself (monochromatic mode) Fowler is the configured yield.
  const AbsorptionTable mono = crafted_table(false);
  EXPECT_DOUBLE_EQ(PhotoemissionModel(mono, c).rate_e_per_s(0, P, 1.0, 0.3), PhotoemissionModel(mono, crafted_config()).rate_e_per_s(0, P, 1.0, 0.3));
  // A reference of 280 nm: the yield at 250 nm is Y0 ((E250 - phi) / (E280 - phi))^2, about 4 times Y0.
  EmissionConfig r280 = c;
  r280.test_mass.yield_reference_nm = r280.housing.yield_reference_nm = 280.0;
  const double k = std::pow((E(250.0) - phi) / (E(280.0) - phi), 2);
  EXPECT_NEAR(PhotoemissionModel(mono, r280).tm_emission_e_per_s(0, P), k * PhotoemissionModel(mono, crafted_config()).tm_emission_e_per_s(0, P),
              1e-12 * k * PhotoemissionModel(mono, crafted_config()).tm_emission_e_per_s(0, P));
  EXPECT_GT(k, 3.0);
  // Below threshold Fowler emits nothing (a work function above every photon).
  EmissionConfig high = c;
  high.test_mass.work_function_eV = high.housing.work_function_eV = 5.2;
  high.test_mass.yield_reference_nm = high.housing.yield_reference_nm = 200.0;
  EXPECT_EQ(PhotoemissionModel(t, high).tm_emission_e_per_s(0, P), 0.0);
  // A reference at or below the work function cannot scale anything.
  EmissionConfig bad = c;
  bad.test_mass.yield_reference_nm = 320.0;  // 3.87 eV < 4.2 eV
  EXPECT_THROW(PhotoemissionModel(t, bad), InputError);
}

TEST(Yield, ATableOfFowlersLawReproducesFowlerAndMustCoverTheSpectrum) {
  const AbsorptionTable t = crafted_table();
  EmissionConfig f = crafted_config(), tab = crafted_config();
  f.test_mass.yield_model = f.housing.yield_model = YieldModel::fowler;
  // Fowler's law tabulated every 0.01 nm: linear interpolation error ~ (0.01 nm)^2 x curvature.
  SurfaceEmission s = tab.test_mass;
  s.yield_model = YieldModel::table;
  s.yield_table_name = "fowler.csv";
  for (double nm = 230; nm <= 270 + 1e-9; nm += 0.01) {
    const double e = units::photon_energy_J(nm) / units::elementary_charge_C;
    s.yield_table_nm.push_back(nm);
    s.yield_table_relative.push_back(7.0 * (e - 4.2) * (e - 4.2));  // any scale: it is relative
  }
  tab.test_mass = s;
  tab.housing = s;
  tab.housing.quantum_yield = crafted_config().housing.quantum_yield;
  const double P = 10e-9;
  const double a = PhotoemissionModel(t, f).tm_emission_e_per_s(0, P), b = PhotoemissionModel(t, tab).tm_emission_e_per_s(0, P);
  EXPECT_NEAR(b, a, 1e-7 * a);
  for (double v : {-0.5, 0.0, 0.3, 1.2})
    EXPECT_NEAR(PhotoemissionModel(t, tab).rate_e_per_s(0, P, 1.0, v), PhotoemissionModel(t, f).rate_e_per_s(0, P, 1.0, v),
                1e-7 * std::abs(PhotoemissionModel(t, f).rate_e_per_s(0, P, 1.0, v)) + 1e-12);
  // A table that stops short of the spectrum (the 244 nm bin holds light) is refused.
  EmissionConfig shortt = tab;
  auto& ts = shortt.test_mass;
  while (ts.yield_table_nm.front() < 245) {
    ts.yield_table_nm.erase(ts.yield_table_nm.begin());
    ts.yield_table_relative.erase(ts.yield_table_relative.begin());
  }
  EXPECT_THROW(PhotoemissionModel(t, shortt), InputError);
}

// ---- Electron energy and angle distributions (docs/physics.md "Electron energy and angle") ----
namespace {
/// Composite 10-point Gauss-Legendre over [a, b] in n panels.
template <class F>
double gauss(F&& f, double a, double b, int n = 400) {
  static constexpr double x[] = {0.1488743389816312, 0.4333953941292472, 0.6794095682990244, 0.8650633666889845, 0.9739065285171717};
  static constexpr double w[] = {0.2955242247147529, 0.2692667193099963, 0.2190863625159820, 0.1494513491505806, 0.0666713443086881};
  double sum = 0;
  const double h = (b - a) / n;
  for (int i = 0; i < n; ++i) {
    const double c = a + (i + 0.5) * h, r = 0.5 * h;
    for (int k = 0; k < 5; ++k) sum += w[k] * r * (f(c - r * x[k]) + f(c + r * x[k]));
  }
  return sum;
}
/// Integral of f over [lo, hi] split at the given points (where f has corners).
template <class F>
double gauss_split(F&& f, double lo, double hi, std::vector<double> cuts) {
  cuts.push_back(lo);
  cuts.push_back(hi);
  std::sort(cuts.begin(), cuts.end());
  double sum = 0;
  for (std::size_t i = 0; i + 1 < cuts.size(); ++i) {
    const double a = std::clamp(cuts[i], lo, hi), b = std::clamp(cuts[i + 1], lo, hi);
    if (b > a) sum += gauss(f, a, b);
  }
  return sum;
}
std::vector<EscapeSpec> all_specs() {
  std::vector<EscapeSpec> out;
  for (auto a : {AngularDistribution::normal, AngularDistribution::cosine}) {
    out.push_back({EnergyDistribution::triangular, a, 0.2, 293.15});
    out.push_back({EnergyDistribution::triangular, a, 0.6, 293.15});
    out.push_back({EnergyDistribution::uniform, a, 0.2, 293.15});
    out.push_back({EnergyDistribution::fowler_dubridge, a, 0.2, 293.15});
    out.push_back({EnergyDistribution::fowler_dubridge, a, 0.2, 1500.0});
  }
  return out;
}
std::string name(const EscapeSpec& s) {
  const char* e[] = {"triangular", "uniform", "fowler_dubridge"};
  return std::string(e[static_cast<int>(s.energy)]) + (s.angle == AngularDistribution::cosine ? "/cosine" : "/normal") + " m " +
         std::to_string(s.peak_fraction) + " T " + std::to_string(s.temperature_K);
}
double kT(const EscapeSpec& s) { return 8.617333262e-5 * s.temperature_K; }
/// Where an energy integral must end and where f has corners.
double top(const EscapeSpec& s, double E) { return s.energy == EnergyDistribution::fowler_dubridge ? E + 45 * kT(s) : E; }
std::vector<double> corners(const EscapeSpec& s, double E, double B) {
  std::vector<double> c = {B, E, s.peak_fraction * E};
  if (s.energy == EnergyDistribution::fowler_dubridge)
    for (int k = -8; k <= 8; ++k) c.push_back(E + k * kT(s));  // resolve the Fermi edge
  return c;
}
}  // namespace

TEST(Distribution, FowlerFunctionMatchesItsSeriesAndReflection) {
  EXPECT_NEAR(fowler_function(0.0), kPi * kPi / 12, 1e-15);
  for (double y : {-30.0, -5.0, -1.0, -0.3}) {
    double series = 0;  // -Li2(-e^y) = sum (-1)^(k+1) e^(ky) / k^2, converging for y < 0
    for (int k = 1; k < 4000; ++k) series += (k % 2 ? 1.0 : -1.0) * std::exp(k * y) / (double(k) * k);
    EXPECT_NEAR(fowler_function(y), series, 1e-14 * std::max(1.0, series)) << y;
    EXPECT_NEAR(fowler_function(-y), kPi * kPi / 6 + 0.5 * y * y - series, 1e-13) << y;
  }
  // The definition Int_0^inf ln(1 + e^(y - x)) dx, and its derivative ln(1 + e^y).
  for (double y : {-2.0, 0.5, 3.0, 20.0}) {
    const double direct = gauss_split([&](double x) { return std::log1p(std::exp(y - x)); }, 0, y + 60, {y});
    EXPECT_NEAR(fowler_function(y), direct, 1e-11 * std::max(1.0, direct)) << y;
    const double h = 1e-5;
    EXPECT_NEAR((fowler_function(y + h) - fowler_function(y - h)) / (2 * h), std::log1p(std::exp(y)), 1e-8) << y;
  }
}

TEST(Distribution, EveryEnergyDensityIntegratesToOne) {
  for (const EscapeSpec& s : all_specs())
    for (double E : {0.05, 0.4, 1.3}) {
      const double total = gauss_split([&](double e) { return energy_density(e, E, s); }, 0, top(s, E), corners(s, E, 0));
      EXPECT_NEAR(total, 1.0, 1e-12) << name(s) << " E " << E;
    }
}

// F(B) against the double integral over energy and (for the cosine case) the Lambertian
// direction cosine mu (density 2 mu): the electron escapes when its normal energy eps mu^2 > B.
TEST(Distribution, EscapeFractionsMatchTheIntegralOverEnergyAndAngle) {
  for (const EscapeSpec& s : all_specs())
    for (double E : {0.4, 1.3})
      for (double f : {-0.5, 0.0, 0.01, 0.15, 0.2, 0.35, 0.6, 0.77, 0.98, 1.0, 1.02, 1.3}) {
        const double B = f * E;
        double brute;
        if (s.angle == AngularDistribution::normal) {
          brute = gauss_split([&](double e) { return energy_density(e, E, s); }, std::max(B, 0.0), top(s, E), corners(s, E, B));
        } else {
          auto over_angle = [&](double e) {
            if (B <= 0) return 1.0;
            if (e <= B) return 0.0;
            return gauss([&](double mu) { return 2 * mu; }, std::sqrt(B / e), 1.0, 1);
          };
          brute = gauss_split([&](double e) { return energy_density(e, E, s) * over_angle(e); }, std::max(B, 0.0), top(s, E), corners(s, E, B));
        }
        EXPECT_NEAR(escape_fraction(B, E, s), brute, 1e-9) << name(s) << " E " << E << " B " << B;
      }
}

TEST(Distribution, EscapeFractionsAreContinuousAndTheirSlopesMatchFiniteDifferences) {
  for (const EscapeSpec& s : all_specs()) {
    const double E = 0.9;
    for (double B : {0.0, s.peak_fraction * E, E}) {
      const double eps = 1e-10;
      EXPECT_NEAR(escape_fraction(B - eps, E, s), escape_fraction(B + eps, E, s), 1e-8) << name(s) << " at " << B;
    }
    for (double B : {0.003, 0.05, 0.3, 0.5, 0.7, 0.85, 0.95}) {
      if (std::abs(B - s.peak_fraction * E) < 1e-3) continue;
      const double h = 1e-6;
      const double fd = (escape_fraction(B + h, E, s) - escape_fraction(B - h, E, s)) / (2 * h);
      EXPECT_NEAR(escape_fraction_slope(B, E, s), fd, 1e-6 * std::max(1.0, std::abs(fd))) << name(s) << " at " << B;
    }
    EXPECT_EQ(escape_fraction(-0.1, E, s), 1.0);
    EXPECT_EQ(escape_fraction(0.5, -0.1, s), 0.0);  // below threshold nothing is emitted
  }
}

// Independent limits: a cold Fowler-DuBridge metal has f = 2 eps / E^2 (the triangle with m = 1):
// F = 1 - B^2/E^2 with the whole energy, (E - B)^2 / E^2 with the normal energy; the triangular
// distribution under a cosine law is the seed's with the barrier felt only through eps cos^2.
TEST(Distribution, ColdFowlerDuBridgeIsTheRightTriangle) {
  const double E = 1.0;
  const EscapeSpec n{EnergyDistribution::fowler_dubridge, AngularDistribution::normal, 0.2, 1.0};
  const EscapeSpec c{EnergyDistribution::fowler_dubridge, AngularDistribution::cosine, 0.2, 1.0};
  for (double B : {0.1, 0.4, 0.8, 0.99}) {
    EXPECT_NEAR(escape_fraction(B, E, n), 1 - B * B, 1e-7) << B;  // kT = 86 ueV: corrections ~ (kT/E)^2
    EXPECT_NEAR(escape_fraction(B, E, c), (1 - B) * (1 - B), 1e-7) << B;
  }
}

// The lit-window average: exact (polynomial distributions, per bin) and tabulated (the others,
// summed over bins) against brute-force sampling of the phase inside the window.
TEST(Distribution, WindowAveragesMatchBruteForcePhaseSampling) {
  const std::vector<double> w = {1.0, 2.0, 0.5}, E = {0.6, 0.76, 1.1};
  const std::vector<PhaseWindow> windows = {{0, 1}, {30, 0.3}, {250, 0.5}, {-40, 0.9}};
  // Midpoint sampling of the lit window (of F, or of F' for the slope: a cosine-uniform F' is
  // log-singular at B = 0, so its samples converge slowly and need many more points).
  auto sampled = [&](const EscapeSpec& s, double a, const PhaseWindow& win, double b0, int bin, bool slope, int n) {
    const double d = win.continuous() ? 1.0 : win.duty;
    double sum = 0;
    for (int i = 0; i < n; ++i) {
      const double phi = win.phase_deg / 180 * kPi + 2 * kPi * d * (i + 0.5) / n;
      for (std::size_t b = 0; b < w.size(); ++b) {
        if (bin >= 0 && static_cast<int>(b) != bin) continue;
        const double B = b0 + a * std::sin(phi);
        sum += (bin < 0 ? w[b] : 1.0) * (slope ? escape_fraction_slope(B, E[b], s) : escape_fraction(B, E[b], s));
      }
    }
    return sum * d / n;
  };
  for (const EscapeSpec& s : all_specs())
    for (double a : {3.0, -1.5, 0.0})
      for (const PhaseWindow& win : windows) {
        const ChannelEscape ch(w, E, s, a, win);
        const bool singular = s.energy == EnergyDistribution::uniform && s.angle == AngularDistribution::cosine;
        for (double b0 : {-4.0, -0.7, 0.2, 0.9, 1.4, 4.5}) {
          SCOPED_TRACE(name(s) + " a " + std::to_string(a) + " window " + std::to_string(win.phase_deg) + "/" + std::to_string(win.duty) +
                       " b0 " + std::to_string(b0));
          EXPECT_NEAR(ch.value(b0), sampled(s, a, win, b0, -1, false, 40000), 2e-6);
          if (a != 0 && (!singular || (win.continuous() && b0 > 0 && b0 < 1))) {
            const double brute = sampled(s, a, win, b0, -1, true, singular ? 2000000 : 100000);
            EXPECT_NEAR(ch.slope(b0), brute, 2e-4 * std::max(1.0, std::abs(brute)));
          }
          if (s.polynomial() && a != 0)
            for (int b = 0; b < static_cast<int>(w.size()); ++b)
              EXPECT_NEAR(escape_fraction_window_average(b0, a, E[b], s, win), sampled(s, a, win, b0, b, false, 40000), 1e-8);
        }
        if (a == 0)  // no oscillation: the duty times the dc sum and slope
          for (double B : {0.02, 0.3, 0.7, 1.0}) {
            double v = 0, sl = 0;
            for (std::size_t b = 0; b < w.size(); ++b) {
              v += w[b] * escape_fraction(B, E[b], s);
              sl += w[b] * escape_fraction_slope(B, E[b], s);
            }
            const double d = win.continuous() ? 1.0 : win.duty;
            EXPECT_NEAR(ch.value(B), d * v, 1e-7);
            EXPECT_NEAR(ch.slope(B), d * sl, 1e-5 * std::max(1.0, std::abs(sl)));
          }
      }
}

TEST(Distribution, ComplementaryHalfDutyPulsesSumToContinuousLight) {
  const std::vector<double> w = {1.0, 2.0, 0.5}, E = {0.6, 0.76, 1.1};
  for (const EscapeSpec& s : all_specs())
    for (double a : {5.0, -2.0}) {
      const ChannelEscape full(w, E, s, a, PhaseWindow{}), first(w, E, s, a, PhaseWindow{70, 0.5}), second(w, E, s, a, PhaseWindow{250, 0.5});
      for (double b0 = -6; b0 < 7; b0 += 0.173) {
        EXPECT_NEAR(first.value(b0) + second.value(b0), full.value(b0), 1e-9) << name(s) << " b0 " << b0;
        EXPECT_NEAR(first.slope(b0) + second.slope(b0), full.slope(b0), 1e-7) << name(s) << " b0 " << b0;
      }
    }
}

TEST(Distribution, DutyOneIsContinuousLightExactlyInTheModel) {
  const AbsorptionTable t = crafted_table();
  EmissionConfig c = crafted_config();
  c.injection_amplitude_V = 5.0;
  const PhotoemissionModel cont(t, c);
  c.source_pulse["led"] = PhaseWindow{123.0, 1.0};
  const PhotoemissionModel pulsed(t, c);
  c.source_pulse["led"] = PhaseWindow{123.0, 0.25};
  const PhotoemissionModel quarter(t, c);
  for (double bias : {-1.0, 0.0, 1.0})
    for (double v = -3; v <= 3; v += 0.01) {
      EXPECT_EQ(cont.rate_e_per_s(0, 1e-9, bias, v), pulsed.rate_e_per_s(0, 1e-9, bias, v));
      EXPECT_EQ(cont.rate_slope_vtm(0, 1e-9, bias, v), pulsed.rate_slope_vtm(0, 1e-9, bias, v));
    }
  EXPECT_EQ(cont.tm_emission_e_per_s(0, 1e-9), pulsed.tm_emission_e_per_s(0, 1e-9));
  EXPECT_NEAR(quarter.tm_emission_e_per_s(0, 1e-9), 0.25 * cont.tm_emission_e_per_s(0, 1e-9), 1e-12 * cont.tm_emission_e_per_s(0, 1e-9));
}

// The model with a cosine law and a pulse against brute force over the lit window, pair by pair
// (crafted table: a ground wall, a bias electrode, an injection electrode at 5 V amplitude).
TEST(Distribution, PulsedCosineModelMatchesBruteForceOverTheWindow) {
  const AbsorptionTable t = crafted_table(false);
  EmissionConfig c = crafted_config();
  c.injection_amplitude_V = 5.0;
  for (auto* body : {&c.test_mass, &c.housing}) {
    body->energy_distribution = EnergyDistribution::fowler_dubridge;
    body->angular_distribution = AngularDistribution::cosine;
  }
  c.source_pulse["led"] = PhaseWindow{60.0, 0.35};
  const PhotoemissionModel m(t, c);
  const EscapeSpec s{EnergyDistribution::fowler_dubridge, AngularDistribution::cosine, 0.2, 293.15};
  const double Eph = units::photon_energy_J(250) / units::elementary_charge_C, E = Eph - 4.2, P = 10e-9;
  const double tmq[] = {0.3, 0.1, 0.05}, hq[] = {0.2, 0.15, 0.1};
  for (double bias : {-1.0, 1.0})
    for (double v : {-2.0, -0.4, 0.0, 0.3, 1.1}) {
      double brute = 0;
      const int n = 100000;
      for (int i = 0; i < n; ++i) {
        const double phi = 60.0 / 180 * kPi + 2 * kPi * 0.35 * (i + 0.5) / n;
        const double Vk[] = {0.0, bias, 5.0 * std::sin(phi)};
        for (int p = 0; p < 3; ++p) {
          const double dv = v - Vk[p];
          brute += tmq[p] * 3.1e-5 * escape_fraction(dv, E, s) - hq[p] * 1.3e-5 * escape_fraction(-dv, E, s);
        }
      }
      brute *= 0.35 / n * P / (Eph * units::elementary_charge_C);
      EXPECT_NEAR(m.rate_e_per_s(0, P, bias, v), brute, 2e-6 * std::abs(brute) + 1e-3) << bias << " " << v;
    }
}

namespace photocharge::test {
namespace {
// The field plant's curve is a monotone cubic through traced points, so its slope has a V_TM-grid
// error. With traced points that are the planar model's exact rates (no Monte Carlo noise), the
// cubic's slope differs from the planar model's exact slope by the grid error alone: the stated
// estimate (the larger change of the slope through either half of the points) covers it on grids
// of 0.1 and 0.05 V, at the kinks of the planar curve too.
TEST(Emission, TheTracedSlopesGridErrorCoversItsDistanceFromTheExactSlope) {
  const AbsorptionTable t = one_pair_two_leds();
  emission::EmissionConfig cfg;
  cfg.tm_coupling = emission::TmCoupling::none;
  cfg.tm_capacitance_F = 10e-12;
  cfg.bias_V = 0.5;
  cfg.source_power_W = {{"a", 1e-9}, {"b", 1e-9}};
  const emission::PhotoemissionModel planar(t, cfg);
  for (const double step : {0.1, 0.05}) {
    emission::TracedRates tr;
    tr.path = "exact";
    tr.bias_V = cfg.bias_V;
    for (double v = -1.5; v <= 1.5 + 1e-9; v += step) tr.vtm_V.push_back(std::round(v / step) * step);
    for (int s = 0; s < 2; ++s)
      for (int k = 0; k < 2; ++k) {
        const std::string name = s == 0 ? "a" : "b";
        for (double v : tr.vtm_V) {
          tr.rate_per_W[name][static_cast<std::size_t>(k)].push_back(planar.rate_e_per_s(s, 1.0, k == 0 ? cfg.bias_V : -cfg.bias_V, v));
          tr.stderr_per_W[name][static_cast<std::size_t>(k)].push_back(0.0);
        }
      }
    emission::EmissionConfig fcfg = cfg;
    fcfg.traced = tr;
    const emission::PhotoemissionModel field(t, fcfg);
    for (int s = 0; s < 2; ++s)
      for (const double bias : {cfg.bias_V, -cfg.bias_V})
        for (const double v : {0.0, 0.3, -0.45}) {
          SCOPED_TRACE(std::to_string(step) + " " + std::to_string(s) + " " + std::to_string(bias) + " " + std::to_string(v));
          const double exact = planar.rate_slope_vtm(s, 1e-9, bias, v), interpolated = field.rate_slope_vtm(s, 1e-9, bias, v);
          const double grid = field.rate_slope_vtm_grid_error(s, 1e-9, bias, v);
          EXPECT_LE(std::abs(interpolated - exact), grid + 1e-6 * std::abs(exact));
          EXPECT_EQ(planar.rate_slope_vtm_grid_error(s, 1e-9, bias, v), 0.0);
        }
  }
}
}  // namespace
}  // namespace photocharge::test
