// Electrons at the surfaces they land on (photoelectrons/surface.hpp) against closed forms derived
// independently of the program: the reflections between two wide parallel plates, the
// probabilities of the published laws at their stated points, energy conservation over a
// trajectory with reflections, and bit-identical numbers for any thread count.
#include <gtest/gtest.h>

#include <cmath>

#include "../capacitance_meshes.hpp"
#include "record.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/electrostatics/field.hpp"
#include "photocharge/photoelectrons/ensemble.hpp"
#include "photocharge/photoelectrons/surface.hpp"
#include "photocharge/operations/operations.hpp"

namespace photocharge::test {
namespace {

using emission::AngularDistribution;
using emission::EnergyDistribution;
namespace pe = photoelectrons;

/// A slab TM (half sizes 20 x 20 x 2 mm, surface 0) in a box housing at gap d (surface 1), its P1
/// field on a mesh of edge d, the flight mesh and the face locator.
struct Plates {
  explicit Plates(double d) : m(make(d)), r(field(m, d)), fm(r.space), loc(r.space) {}
  Plates(const Plates&) = delete;
  Plates& operator=(const Plates&) = delete;
  static SensorModel make(double d) {
    SensorModel s;
    s.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
    s.surfaces.push_back({"wall", Body::housing, Electrode::bias_pos, 0});
    add_box(s, {0.020, 0.020, 0.002}, 0, false, 10);
    add_box(s, {0.020 + d, 0.020 + d, 0.002 + d}, 1, true, 10);
    return s;
  }
  static electrostatics::FieldResult field(const SensorModel& s, double d) {
    const auto boundary = electrostatics::gap_boundary(s, d);
    return electrostatics::solve_field_basis(s, operations::mesh_gap(boundary, d, d), 1, 0);
  }
  SensorModel m;
  electrostatics::FieldResult r;
  pe::FlightMesh fm;
  pe::FaceLocator loc;
};

pe::ReflectionOptions constant(double r_tm, double r_housing, bool specular, unsigned long long seed = 5) {
  pe::ReflectionOptions o;
  pe::SurfaceInteraction a{pe::ReflectionLaw::constant, r_tm, 0.0, specular};
  pe::SurfaceInteraction b{pe::ReflectionLaw::constant, r_housing, 0.0, specular};
  o.per_marker = {a, b};
  o.seed = seed;
  return o;
}

double share(const pe::Landings& l, int marker) {
  long long k = 0;
  for (int m : l.marker) k += m == marker;
  return static_cast<double>(k) / static_cast<double>(l.marker.size());
}

// No field, Lambertian emission from the middle of the TM's top face (plate A) towards the
// housing's top (plate B) 1 mm above, each landing reflected with probability R_A on A and R_B
// on B (elastic, diffuse or specular), absorbed otherwise. Between two wide plates every electron
// leaving one lands on the other, so with x = P(absorbed on B | about to land on B),
// x = (1 - R_B) + R_B R_A x: the share absorbed on B is (1 - R_B) / (1 - R_A R_B) whatever the
// directions. Diffuse reflection of Lambertian electrons: a flight reaching the plates' rim, 18 mm
// away, needs tan theta > 18 on a bounce (0.3 % of them), where a side wall may see its own housing
// (a bias below the tolerance). Specular reflection keeps each electron's angle, so a grazing one
// would walk to the rim in a few bounces: there the electrons leave along the normal (the normal
// law), and every bounce returns to the launch point. Without reflection the same launches land on
// B every one.
TEST(ElectronReflection, BetweenWidePlatesTheShareAbsorbedOnTheFarPlateIsTheGeometricSeries) {
  const double d = 0.001;
  const Plates gap(d);
  const std::vector<Eigen::VectorXd> zero = {Eigen::VectorXd::Zero(static_cast<Eigen::Index>(gap.r.space.nodes_m.size()))};
  for (const bool specular : {false, true}) {
    pe::LaunchOptions lo;
    lo.electrons = 400000;
    lo.seed = 3;
    const pe::Launches L = pe::sample_launches(gap.fm, gap.loc, {{0, Eigen::Vector3d(0.0004, -0.0003, 0.002), 1.0, 1.0, 0}},
                                               {{EnergyDistribution::uniform, specular ? AngularDistribution::normal : AngularDistribution::cosine}}, lo);
    const pe::Landings plain = pe::fly_launches(gap.fm, L, zero, 0);
    EXPECT_EQ(share(plain, 1), 1.0);
    for (const auto& [ra, rb] : {std::pair{0.3, 0.5}, std::pair{0.07, 0.07}, std::pair{0.8, 0.6}}) {
      const pe::ReflectionOptions ro = constant(ra, rb, specular);
      const pe::Landings land = pe::fly_launches(gap.fm, L, zero, 0, 100000, &ro);
      EXPECT_EQ(land.stuck, 0);
      EXPECT_EQ(land.capped, 0);
      EXPECT_EQ(land.first_marker, plain.marker);  // the first landing is the fate without reflection
      const double expected = (1 - rb) / (1 - ra * rb);
      const double sigma = std::sqrt(expected * (1 - expected) / static_cast<double>(L.size()));
      VALIDATE_NEAR(std::string(specular ? "specular" : "diffuse") + " R_A " + g(ra) + ", R_B " + g(rb) + ": share absorbed on the far plate",
                    share(land, 1), expected, 3 * sigma, "(1 - R_B) / (1 - R_A R_B), the geometric series of the bounces; 3 binomial sigma");
      EXPECT_NEAR(share(land, 0), 1 - expected, 3 * sigma);
      // The mean number of reflections: a bounce on B with R_B, then on A with R_A, ...:
      // E[n] = R_B (1 + R_A) / (1 - R_A R_B).
      const double mean_n = static_cast<double>(land.reflection_events) / static_cast<double>(L.size());
      const double expected_n = rb * (1 + ra) / (1 - ra * rb);
      EXPECT_NEAR(mean_n, expected_n, 5 * std::sqrt(expected_n * (1 + expected_n) / static_cast<double>(L.size())) + 1e-3) << ra << " " << rb;
    }
  }
}

// The cap: with R = 1 on both plates nothing is ever absorbed; every electron reaches the cap of
// 5 reflections, is counted and absorbed where the cap stopped it (B after an odd number).
TEST(ElectronReflection, TheCapOnReflectionsIsCountedNotSilent) {
  const Plates gap(0.001);
  pe::LaunchOptions lo;
  lo.electrons = 2000;
  const pe::Launches L = pe::sample_launches(gap.fm, gap.loc, {{0, Eigen::Vector3d(0, 0, 0.002), 1.0, 1.0, 0}},
                                             {{EnergyDistribution::uniform, AngularDistribution::normal}}, lo);
  pe::ReflectionOptions ro = constant(1.0, 1.0, true);
  ro.max_reflections = 5;
  const std::vector<Eigen::VectorXd> zero = {Eigen::VectorXd::Zero(static_cast<Eigen::Index>(gap.r.space.nodes_m.size()))};
  const pe::Landings land = pe::fly_launches(gap.fm, L, zero, 0, 100000, &ro);
  EXPECT_EQ(land.capped, L.size());
  EXPECT_EQ(land.reflection_events, 5 * L.size());
  EXPECT_EQ(share(land, 0), 1.0);  // the normal law from the middle: straight up and down, 5 reflections end on A
}

// A field between the plates (the housing at +0.3 V: it attracts the electrons) and reflections
// that keep the energy: kinetic plus potential energy holds over every segment; the rates with
// reflection are bit-identical on 1 and 2 threads; `none` everywhere flies as without options.
TEST(ElectronReflection, EnergyHoldsAndTheNumbersDoNotDependOnTheThreads) {
  const Plates gap(0.002);
  pe::LaunchOptions lo;
  lo.electrons = 30000;
  lo.phases = 2;
  const std::vector<pe::EmissionSite> sites = {{0, Eigen::Vector3d(0.001, 0.002, 0.002), 1.0, 1.0, 0}, {1, Eigen::Vector3d(-0.004, 0.003, 0.004), 1.0, 0.8, 0}};
  const std::vector<emission::EscapeSpec> specs = {{EnergyDistribution::triangular, AngularDistribution::cosine, 0.2}};
  const std::vector<Eigen::VectorXd> u = {0.3 * gap.r.basis[1], -0.2 * gap.r.basis[1]};
  pe::ReflectionOptions ro;
  ro.per_marker = {{pe::ReflectionLaw::furman_pivi}, {pe::ReflectionLaw::step, 0, 0, false}};
  ro.test_mass = {1, 0};
  std::vector<int> first;
  for (int threads : {1, 2}) {
    lo.threads = threads;
    const pe::Launches L = pe::sample_launches(gap.fm, gap.loc, sites, specs, lo);
    const pe::Landings land = pe::fly_launches(gap.fm, L, u, threads, 100000, &ro);
    EXPECT_GT(land.reflected, L.size() / 10);
    EXPECT_LT(land.max_energy_error_eV, 1e-9);
    if (threads == 1) first = land.marker;
    else EXPECT_EQ(land.marker, first);
    pe::ReflectionOptions none;
    none.per_marker = {{pe::ReflectionLaw::none}, {pe::ReflectionLaw::constant, 0.0, 0.0}};
    EXPECT_FALSE(none.active());
    EXPECT_EQ(pe::fly_launches(gap.fm, L, u, threads, 100000, &none).marker, pe::fly_launches(gap.fm, L, u, threads).marker);
  }
}

/// Simpson's rule of f on [x0, x1] with n (even) intervals.
template <class F>
double simpson(F f, double x0, double x1, int n) {
  if (x1 <= x0) return 0.0;
  const double h = (x1 - x0) / n;
  double sum = f(x0) + f(x1);
  for (int k = 1; k < n; ++k) sum += (k % 2 ? 4 : 2) * f(x0 + h * k);
  return sum * h / 3.0;
}

// True secondaries: a floating sphere (radius a = 10 mm) in a grounded one (b = 20 mm); the outer
// sphere's photoelectrons (uniform energy on [0, 2 eV], along its normals) all land on the TM
// with epsilon + eV; each landing above the TM's work function phi = 0.5 eV is absorbed and
// releases floor(1.5) or, with probability 0.5, 2 secondaries (yield 1.5), their energies drawn
// one after the other from Chung-Everhart's f(e) ~ e / (e + phi)^4 on what is left of the landing
// energy, Lambertian. A secondary reaches the outer sphere iff e (1 - (a/b)^2 s) >= eV (energy and
// angular momentum; s = sin^2 theta uniform for Lambertian flux); the others return to the TM with
// e < eV / (1 - (a/b)^2) = 0.15 eV < phi, releasing nothing. The TM's net charging per primary is
// -1 + E[escaping secondaries](V): positive below the balance V*, where E[...] = 1, negative above
// it, so the TM charges positive and settles at V*. E[...] by nested Simpson quadratures of the
// closed-form law, V* by bisection; the flights' zero crossing of the net rate (the same electrons
// at every V) against it within 3 sigma_V = 3 sigma_rate / |d rate / dV| (and 2e-4 V for the
// quadratures and the chord).
TEST(ElectronReflection, ASecondaryYieldAboveOneChargesAFloatingSpherePositiveToItsBalance) {
  const double a = 0.010, b = 0.020, phi = 0.5, E = 2.0, yield = 1.5;
  const SensorModel m = concentric(a, b, 4, false);
  const auto boundary = electrostatics::gap_boundary(m, b - a);
  const electrostatics::FieldResult r = electrostatics::solve_field_basis(m, operations::mesh_gap(boundary, 0.0015, 0.0015), 1, 0);
  const pe::FlightMesh fm(r.space);
  const pe::FaceLocator loc(r.space);
  // Sites at the circumcentres of the outer sphere's facets (where a facet's normal is radial).
  std::vector<pe::EmissionSite> sites;
  double r_tm = 0;
  int tm_facets = 0;
  for (std::size_t t = 0; t < m.triangles.size(); ++t) {
    const Eigen::Vector3d A = m.vertices_m[static_cast<std::size_t>(m.triangles[t][0])], B = m.vertices_m[static_cast<std::size_t>(m.triangles[t][1])],
                          C = m.vertices_m[static_cast<std::size_t>(m.triangles[t][2])];
    if (m.triangle_surface[t] == 0) {
      r_tm += ((A + B + C) / 3).norm();  // the impact points' radius: about the facets' centroids
      ++tm_facets;
      continue;
    }
    if (t % 5) continue;
    const Eigen::Vector3d ab = B - A, ac = C - A, n = ab.cross(ac);
    sites.push_back({1, A + (ac.squaredNorm() * n.cross(ab) + ab.squaredNorm() * ac.cross(n)) / (2 * n.squaredNorm()), 1.0, E, 0});
  }
  r_tm /= tm_facets;
  const double k = (r_tm / b) * (r_tm / b);
  pe::LaunchOptions lo;
  lo.electrons = 200000;
  lo.seed = 10;
  const pe::Launches L = pe::sample_launches(fm, loc, sites, {{EnergyDistribution::uniform, AngularDistribution::normal}}, lo);
  pe::ReflectionOptions ro;
  pe::SurfaceInteraction tm{pe::ReflectionLaw::constant, 0.0, 0.0, true, yield, phi};
  ro.per_marker = {tm, {pe::ReflectionLaw::none}};
  ro.test_mass = {1, 0};
  ro.seed = 5;
  // The closed form.
  auto cdf = [&](double e) { return pe::chung_everhart_cdf(e, phi); };
  auto pdf = [&](double e) { return 6 * phi * phi * e / std::pow(e + phi, 4); };
  auto escaping = [&](double V) {
    // Each integrand is smooth between its kinks, which are the integrals' ends: G vanishes below
    // e = V and is 1 above e = V / (1 - k); a landing releases nothing below phi.
    auto G = [&](double e) { return e > V ? std::clamp((1 - V / e) / k, 0.0, 1.0) : 0.0; };
    auto one = [&](double cap) {
      if (cap <= V) return 0.0;
      const double full = V / (1 - k);
      const double partial = simpson([&](double e) { return pdf(e) * G(e); }, V, std::min(cap, full), 400);
      return (partial + (cap > full ? cdf(cap) - cdf(full) : 0.0)) / cdf(cap);
    };
    auto per_landing = [&](double el) {
      if (el < phi) return 0.0;
      const double second = simpson([&](double e1) { return pdf(e1) * one(el - e1); }, 0.0, el - V, 200) / cdf(el);
      return one(el) + (yield - 1) * second;
    };
    return simpson([&](double eps) { return per_landing(eps + V); }, std::max(0.0, phi - V), E, 200) / E;
  };
  double lo_v = 0.05, hi_v = 0.2;
  ASSERT_GT(escaping(lo_v), 1.0);
  ASSERT_LT(escaping(hi_v), 1.0);
  for (int it = 0; it < 18; ++it) {  // to 6e-7 V
    const double mid = 0.5 * (lo_v + hi_v);
    (escaping(mid) > 1 ? lo_v : hi_v) = mid;
  }
  const double v_star = 0.5 * (lo_v + hi_v);
  // The flights: the net rate per primary (e/s per J scaled to per electron) on a grid around V*.
  std::vector<double> vs, rate, err;
  for (double V = v_star - 0.03; V <= v_star + 0.0301; V += 0.015) {
    const pe::Landings land = pe::fly_launches(fm, L, {V * r.basis[0]}, 0, 100000, &ro);
    EXPECT_EQ(land.stuck, 0);
    EXPECT_EQ(land.capped, 0);
    EXPECT_GT(land.secondaries, L.size());
    const pe::RateEstimate est = pe::net_rate(L, sites, land, {1, 0}, 32);
    vs.push_back(V);
    rate.push_back(est.plain_e_per_J / L.electrons_per_J);
    err.push_back(est.plain_stderr_e_per_J / L.electrons_per_J);
    VALIDATE_NEAR("sphere, secondary yield 1.5, TM at " + g(V) + " V: net rate per primary", rate.back(), -1 + escaping(V), 3 * err.back() + 2e-4,
                  "-1 + N_esc, the mean number of escaping secondaries: Chung-Everhart energies, energy and angular momentum, nested Simpson quadratures; 3 sigma");
  }
  EXPECT_GT(rate.front(), 3 * err.front());  // below the balance the TM charges positive
  EXPECT_LT(rate.back(), -3 * err.back());   // above it, negative: V* is stable
  // The zero crossing of the flights' rate (linear between the bracketing points).
  std::size_t j = 0;
  while (j + 1 < vs.size() && rate[j + 1] > 0) ++j;
  ASSERT_LT(j + 1, vs.size());
  const double slope = (rate[j + 1] - rate[j]) / (vs[j + 1] - vs[j]);
  const double v_mc = vs[j] - rate[j] / slope;
  const double sigma_v = std::max(err[j], err[j + 1]) / std::abs(slope);
  // The chord between points 15 mV apart misses the curve by |rate''| h^2 / 8 ~ 2e-4 per primary
  // (rate'' ~ -7 / V^2 here), 1e-4 V at the crossing: inside the 2e-4 V allowed beside 3 sigma.
  VALIDATE_NEAR("sphere, secondary yield 1.5: the potential the TM settles at (V)", v_mc, v_star, 3 * sigma_v + 2e-4,
                "the balance N_esc(V*) = 1 of the closed form; 3 sigma_rate / |slope|, the quadrature and the chord 2e-4 V");
}

// The laws at the points the reference note (docs/physics.md "Electrons at gold surfaces")
// computes from the published forms: Furman-Pivi copper at 10 eV, normal incidence, elastic
// 0.4239 and rediffused 0.1660; their angular factor 1 + 0.26 sin^2 theta; the potential step
// (E0 = 150 eV) at 1 eV 0.7216 (R0 = 1); the clean bound 0.07.
TEST(ElectronReflection, ThePublishedLawsAtTheirStatedPoints) {
  const auto fp = pe::impact_probabilities({pe::ReflectionLaw::furman_pivi}, 10.0, 1.0);
  EXPECT_NEAR(fp.elastic, 0.4239, 5e-5);
  EXPECT_NEAR(fp.rediffused, 0.1660, 5e-5);
  const auto fp60 = pe::impact_probabilities({pe::ReflectionLaw::furman_pivi}, 10.0, 0.5);
  EXPECT_NEAR(fp60.elastic / fp.elastic, 1 + 0.26 * 0.75, 1e-12);
  const double a = 1.0, b = std::sqrt(151.0);
  EXPECT_NEAR(pe::impact_probabilities({pe::ReflectionLaw::step}, 1.0, 1.0).elastic, std::pow((a - b) / (a + b), 2), 1e-15);
  EXPECT_NEAR(pe::impact_probabilities({pe::ReflectionLaw::step}, 1.0, 1.0).elastic, 0.7216, 5e-5);
  EXPECT_EQ(pe::impact_probabilities({pe::ReflectionLaw::step}, 0.0, 1.0).elastic, 1.0);
  EXPECT_EQ(pe::impact_probabilities({pe::ReflectionLaw::step}, 0.0, 1.0).rediffused, 0.0);  // their sum at most 1
  EXPECT_EQ(pe::impact_probabilities({pe::ReflectionLaw::clean}, 3.0, 0.2).elastic, 0.07);
  EXPECT_EQ(pe::impact_probabilities({pe::ReflectionLaw::none}, 3.0, 0.2).elastic, 0.0);
  pe::ReflectionLaw l;
  for (const char* n : {"none", "constant", "furman_pivi", "clean", "step"}) {
    ASSERT_TRUE(pe::reflection_law_from_string(n, l)) << n;
    EXPECT_STREQ(pe::to_string(l), n);
  }
  EXPECT_FALSE(pe::reflection_law_from_string("gold", l));
}

}  // namespace
}  // namespace photocharge::test
