// Photoelectrons through the field against closed forms derived independently of the program:
// the parallel-plate limit (the fraction crossing a barrier equals the escape fraction F of the
// planar model for every energy law, with the normal and the cosine angular law), concentric
// spheres (energy and angular-momentum conservation decide who reaches the outer sphere), the
// field-free view factor of a rectangle seen from a point, energy conservation along every
// trajectory, and bit-identical results for any thread count.
#include <gtest/gtest.h>

#include <cmath>

#include "../capacitance_meshes.hpp"
#include "record.hpp"
#include "photocharge/common/units.hpp"
#include "photocharge/electrostatics/field.hpp"
#include "photocharge/emission/model.hpp"
#include "photocharge/emission/switching.hpp"
#include "photocharge/photoelectrons/ensemble.hpp"
#include "photocharge/operations/operations.hpp"

namespace photocharge::test {
namespace {

using electrostatics::FieldResult;
using emission::AngularDistribution;
using emission::EnergyDistribution;
using emission::EscapeSpec;
namespace pe = photoelectrons;

FieldResult basis(const SensorModel& m, double gap_m, double edge_m, int order) {
  const auto boundary = electrostatics::gap_boundary(m, gap_m);
  const auto mesh = operations::mesh_gap(boundary, edge_m, edge_m);
  return electrostatics::solve_field_basis(m, mesh, order, 0);
}

/// A slab TM (half sizes 20 x 20 x 2 mm) under a housing at gap d whose top carries an electrode
/// (surface 2) over |x|, |y| < patch; everything else of the housing is grounded (surface 1).
SensorModel plates(double d, double patch, int n) {
  SensorModel m;
  m.surfaces.push_back({"tm", Body::test_mass, Electrode::ground, 0});
  m.surfaces.push_back({"wall", Body::housing, Electrode::ground, 0});
  m.surfaces.push_back({"electrode", Body::housing, Electrode::bias_pos, 0});
  add_box(m, {0.020, 0.020, 0.002}, 0, false, 10);
  add_box(m, {0.020 + d, 0.020 + d, 0.002 + d}, 1, true, n, patch, 2);
  return m;
}

/// The plates of plates(d, patch, n) with their P1 field on a mesh of edge `edge_m`, the flight
/// mesh and the face locator over it (which keep references to the field: not copied or moved).
struct PlateGap {
  PlateGap(double d, double patch, int n, double edge_m) : m(plates(d, patch, n)), r(basis(m, d, edge_m, 1)), fm(r.space), loc(r.space) {}
  PlateGap(const PlateGap&) = delete;
  PlateGap& operator=(const PlateGap&) = delete;
  SensorModel m;
  FieldResult r;
  photoelectrons::FlightMesh fm;
  pe::FaceLocator loc;
};

/// Fraction of launches landing on a marker set.
double fraction(const pe::Landings& l, const std::vector<int>& markers) {
  long long k = 0;
  for (int m : l.marker) k += std::find(markers.begin(), markers.end(), m) != markers.end();
  return static_cast<double>(k) / static_cast<double>(l.marker.size());
}

// Electrons from the middle of the TM's top face (8 mm from the electrode's rim, where the field is
// uniform to exp(-8 pi)) against a barrier B = -V_electrode: the fraction reaching the housing is
// F(B) for the normal law and the cosine form for Lambertian emission, for E_max = 1 eV and B from
// -0.5 E to 1.5 E. A returning electron drifts at most 2 d E / B sideways (8 mm at B = E / 4), so
// it stays in the uniform region. One set of launches serves every barrier.
TEST(Electrons, ParallelPlateLimitIsThePlanarEscapeFraction) {
  const double d = 0.001;
  const PlateGap gap(d, 0.018, 14, 0.001);
  const auto& [m, r, fm, loc] = gap;
  ASSERT_EQ(r.conductors.size(), 2u);
  const std::vector<EscapeSpec> specs = {{EnergyDistribution::triangular, AngularDistribution::normal, 0.2},
                                         {EnergyDistribution::uniform, AngularDistribution::normal},
                                         {EnergyDistribution::fowler_dubridge, AngularDistribution::normal, 0.2, 293.15},
                                         {EnergyDistribution::triangular, AngularDistribution::cosine, 0.2},
                                         {EnergyDistribution::uniform, AngularDistribution::cosine},
                                         {EnergyDistribution::fowler_dubridge, AngularDistribution::cosine, 0.2, 293.15}};
  const char* law[] = {"triangular, normal", "uniform, normal", "Fowler-DuBridge 293 K, normal",
                       "triangular, cosine", "uniform, cosine", "Fowler-DuBridge 293 K, cosine"};
  const double E = 1.0;
  const long long N = 400000;
  for (std::size_t k = 0; k < specs.size(); ++k) {
    const std::vector<pe::EmissionSite> sites = {{0, Eigen::Vector3d(0.0003, -0.0002, 0.002), 1.0, E, static_cast<int>(k)}};
    pe::LaunchOptions lo;
    lo.electrons = N;
    lo.seed = 11 + k;
    const pe::Launches L = pe::sample_launches(fm, loc, sites, specs, lo);
    for (const double b : {-0.5, 0.0, 0.25, 0.5, 0.75, 1.0, 1.25, 1.5}) {
      const Eigen::VectorXd u = -b * E * r.basis[1];
      const pe::Landings land = pe::fly_launches(fm, L, {u}, 0);
      EXPECT_EQ(land.stuck, 0);
      const double f = fraction(land, {1, 2});
      const double F = emission::escape_fraction(b * E, E, specs[k]);
      const double sigma = std::sqrt(std::max(F * (1 - F), 1.0 / N) / N);
      VALIDATE_NEAR(std::string(law[k]) + ", barrier " + g(b) + " E: fraction crossing 1 mm", f, F, std::min(3 * sigma, 2e-3),
                    "the planar model's escape fraction F(eV), closed form; 3 binomial sigma and 2e-3");
    }
  }
}

// Concentric spheres a < b, the TM at +V (the housing grounded): an electron leaving the inner
// sphere with energy eps at angle theta has, at radius r, the radial kinetic energy
//   eps (1 - (a/r)^2 sin^2 theta) - e V (1/a - 1/r) / (1/a - 1/b)
// (energy and angular momentum conserved), concave in 1/r, so it is positive on [a, b] iff it is
// at both ends: the electron reaches b iff eps (1 - (a/b)^2 sin^2 theta) >= e V. With Lambertian
// emission s = sin^2 theta is uniform on [0, 1], so the fraction is Int_0^1 F_n(e V / (1 - (a/b)^2 s)) ds
// with F_n the normal-law escape fraction (Simpson's rule, 2000 intervals). Sites at the
// circumcentres of the TM's facets, where the facet's normal is radial. P1 on a 1.5 mm mesh.
TEST(Electrons, ConcentricSpheresObeyEnergyAndAngularMomentum) {
  const double a = 0.010, b = 0.020;
  const SensorModel m = concentric(a, b, 4, false);
  const auto boundary = electrostatics::gap_boundary(m, b - a);
  const auto mesh = operations::mesh_gap(boundary, 0.0015, 0.0015);
  const FieldResult r = electrostatics::solve_field_basis(m, mesh, 1, 0);
  const photoelectrons::FlightMesh fm(r.space);
  const pe::FaceLocator loc(r.space);
  std::vector<pe::EmissionSite> sites;
  double r0 = 0;
  for (std::size_t t = 0; t < m.triangles.size(); t += 7) {
    if (m.triangle_surface[t] != 0) continue;
    const Eigen::Vector3d A = m.vertices_m[static_cast<std::size_t>(m.triangles[t][0])], B = m.vertices_m[static_cast<std::size_t>(m.triangles[t][1])],
                          C = m.vertices_m[static_cast<std::size_t>(m.triangles[t][2])];
    const Eigen::Vector3d ab = B - A, ac = C - A, n = ab.cross(ac);
    const Eigen::Vector3d cc = A + (ac.squaredNorm() * n.cross(ab) + ab.squaredNorm() * ac.cross(n)) / (2 * n.squaredNorm());
    sites.push_back({0, cc, 1.0, 1.0, 0});
    r0 += cc.norm();
  }
  r0 /= static_cast<double>(sites.size());
  const EscapeSpec spec{EnergyDistribution::triangular, AngularDistribution::cosine, 0.2};
  pe::LaunchOptions lo;
  lo.electrons = 200000;
  lo.seed = 5;
  const pe::Launches L = pe::sample_launches(fm, loc, sites, {spec}, lo);
  const EscapeSpec normal{EnergyDistribution::triangular, AngularDistribution::normal, 0.2};
  const double k2 = (r0 / b) * (r0 / b);
  for (const double V : {0.2, 0.4, 0.6, 0.8}) {
    const pe::Landings land = pe::fly_launches(fm, L, {V * r.basis[0]}, 0);
    EXPECT_EQ(land.stuck, 0);
    const double f = fraction(land, {1});
    const int n = 2000;
    double P = 0;
    for (int i = 0; i <= n; ++i) {
      const double s = static_cast<double>(i) / n, w = (i == 0 || i == n) ? 1 : (i % 2 ? 4 : 2);
      P += w * emission::escape_fraction(V / (1 - k2 * s), 1.0, normal);
    }
    P /= 3.0 * n;
    const double sigma = std::sqrt(P * (1 - P) / static_cast<double>(L.size()));
    VALIDATE_NEAR("spheres 10 / 20 mm, TM at +" + g(V) + " V, 1 eV cosine: fraction reaching the outer sphere", f, P, 3 * sigma,
                  "energy and angular momentum: eps (1 - (a/b)^2 sin^2 theta) >= eV, integrated by Simpson's rule; 3 binomial sigma");
    // Energy: kinetic plus potential at landing equals the start's over all 2e5 flights.
    VALIDATE_AT_MOST("largest energy error over " + g(static_cast<double>(L.size())) + " flights (eV)", land.max_energy_error_eV, 1e-9,
                     "kinetic + potential energy conserved");
  }
}

/// The view factor from a point to a parallel rectangle with a corner above it at height c and
/// sides x, y (Howell's catalogue, configuration B-3).
double corner_view_factor(double x, double y, double c) {
  const double A = x / c, B = y / c;
  return (A / std::sqrt(1 + A * A) * std::atan(B / std::sqrt(1 + A * A)) + B / std::sqrt(1 + B * B) * std::atan(A / std::sqrt(1 + B * B))) /
         (2 * units::pi);
}

// No field: Lambertian electrons from a point of the TM's top face fly straight and land on the
// electrode above in the proportion of its view factor from the point.
TEST(Electrons, WithoutAFieldLambertianElectronsFollowTheViewFactor) {
  const double d = 0.008;
  const PlateGap gap(d, 0.006, 12, 0.003);
  const auto& [m, r, fm, loc] = gap;
  // The electrode's extent: its triangles' vertices (a rectangle on the grid).
  double x0 = 1, x1 = -1, y0 = 1, y1 = -1;
  for (std::size_t t = 0; t < m.triangles.size(); ++t)
    if (m.triangle_surface[t] == 2)
      for (int k = 0; k < 3; ++k) {
        const Eigen::Vector3d& p = m.vertices_m[static_cast<std::size_t>(m.triangles[t][static_cast<std::size_t>(k)])];
        x0 = std::min(x0, p.x()), x1 = std::max(x1, p.x()), y0 = std::min(y0, p.y()), y1 = std::max(y1, p.y());
      }
  const Eigen::Vector3d p(0.0011, -0.0007, 0.002);
  const double c = d;
  const double F = corner_view_factor(x1 - p.x(), y1 - p.y(), c) + corner_view_factor(p.x() - x0, y1 - p.y(), c) +
                   corner_view_factor(x1 - p.x(), p.y() - y0, c) + corner_view_factor(p.x() - x0, p.y() - y0, c);
  ASSERT_GT(F, 0.1);
  ASSERT_LT(F, 0.9);
  pe::LaunchOptions lo;
  lo.electrons = 300000;
  const pe::Launches L = pe::sample_launches(fm, loc, {{0, p, 1.0, 1.0, 0}}, {{EnergyDistribution::uniform, AngularDistribution::cosine}}, lo);
  const pe::Landings land = pe::fly_launches(fm, L, {Eigen::VectorXd::Zero(static_cast<Eigen::Index>(r.space.nodes_m.size()))}, 0);
  EXPECT_EQ(land.stuck, 0);
  const double f = fraction(land, {2});
  const double sigma = std::sqrt(F * (1 - F) / static_cast<double>(L.size()));
  VALIDATE_NEAR("no field, Lambertian: fraction landing on the facing plate", f, F, 3 * sigma,
                "view factor of a point to a parallel rectangle (Howell's catalogue, B-3); 3 binomial sigma");
  EXPECT_EQ(fraction(land, {0}), 0.0);  // nothing returns to the TM without a field
}

// The same seed gives bit-identical launches, landings and rates on 1 and 2 threads, with several
// drive phases and sites of both bodies.
TEST(Electrons, SameSeedSameNumbersForAnyThreadCount) {
  const double d = 0.002;
  const PlateGap gap(d, 0.008, 12, 0.002);
  const auto& [m, r, fm, loc] = gap;
  const std::vector<pe::EmissionSite> sites = {{0, Eigen::Vector3d(0.001, 0.002, 0.002), 2.0, 1.0, 0},
                                               {0, Eigen::Vector3d(-0.005, 0.003, 0.002), 1.0, 0.7, 1},
                                               {2, Eigen::Vector3d(0.001, -0.002, 0.004), 1.5, 1.0, 0}};
  const std::vector<EscapeSpec> specs = {{EnergyDistribution::triangular, AngularDistribution::cosine, 0.2},
                                         {EnergyDistribution::fowler_dubridge, AngularDistribution::normal, 0.2, 300}};
  std::vector<Eigen::VectorXd> phases;
  for (int j = 0; j < 4; ++j) phases.push_back(0.5 * std::sin(2 * units::pi * (j + 0.5) / 4) * r.basis[1] + 0.1 * r.basis[0]);
  pe::RateEstimate first;
  std::vector<int> markers;
  for (int threads : {1, 2}) {
    pe::LaunchOptions lo;
    lo.electrons = 50000;
    lo.phases = 4;
    lo.threads = threads;
    const pe::Launches L = pe::sample_launches(fm, loc, sites, specs, lo);
    const pe::Landings land = pe::fly_launches(fm, L, phases, threads);
    const pe::RateEstimate rate = pe::net_rate(L, sites, land, {1, 0, 0});
    if (threads == 1) {
      first = rate;
      markers = land.marker;
      EXPECT_GT(rate.out_of_tm, 0);
      EXPECT_GT(rate.into_tm, 0);
      EXPECT_GT(rate.stderr_e_per_J, 0);
    } else {
      EXPECT_EQ(land.marker, markers);
      EXPECT_EQ(rate.e_per_J, first.e_per_J);
      EXPECT_EQ(rate.stderr_e_per_J, first.stderr_e_per_J);
    }
  }
}

// The planar control variate (photoelectrons/ensemble.hpp PlanarControl). Where every electron's fate is the
// planar one (the normal law from the middle of wide plates: an electron crosses iff eps > B) the
// regression coefficient is 1 and the estimate is the control's closed-form mean, the escape
// fraction F(B), to rounding, with no error left. On plates with fringes (an 8 mm electrode, its
// rim's field, sites beyond it and on the side walls, a housing site without a pair, an
// oscillating electrode over 4 phases, Lambertian and Fowler-DuBridge laws), 24 independent sets
// of 2e4 electrons: the mean of the controlled estimates equals a 2e6-electron plain estimate
// within 3 combined sigma (unbiased), the scatter of the 24 estimates matches their stated
// errors (s^2 / mean(stderr^2) inside chi^2_23's two-sided 99 % range [0.40, 1.92]), and the
// control shrinks the variance.
TEST(Electrons, ThePlanarControlIsUnbiasedAndItsErrorsHonest) {
  {
    const double d = 0.001;
    const PlateGap gap(d, 0.018, 14, 0.001);
    const auto& [m, r, fm, loc] = gap;
    const std::vector<EscapeSpec> specs = {{EnergyDistribution::triangular, AngularDistribution::normal, 0.2}};
    std::vector<pe::EmissionSite> sites = {{0, Eigen::Vector3d(0.0003, -0.0002, 0.002), 1.0, 1.0, 0, 0}};
    pe::LaunchOptions lo;
    lo.electrons = 100000;
    const pe::Launches L = pe::sample_launches(fm, loc, sites, specs, lo);
    const double b = 0.3;
    const pe::Landings land = pe::fly_launches(fm, L, {Eigen::VectorXd(-b * r.basis[1])}, 0);
    pe::PlanarControl control(sites, specs, {1, 0, 0}, 1, 1);
    control.tm_barrier_eV = {b};
    const pe::RateEstimate e = pe::net_rate(L, sites, land, {1, 0, 0}, 32, &control);
    const double F = emission::escape_fraction(b, 1.0, specs[0]);
    VALIDATE_NEAR("uniform gap: the controlled estimate", e.e_per_J, F, 1e-12, "F(B) in closed form: every fate is the planar one");
    VALIDATE_AT_MOST("uniform gap: its standard error", e.stderr_e_per_J, 1e-12, "nothing random is left");
    EXPECT_EQ(e.beta[0], 1.0);
    VALIDATE_AT_LEAST("uniform gap: the counts' standard error", e.plain_stderr_e_per_J, 0.5 * std::sqrt(F * (1 - F) / 1e5),
                      "binomial: the counts alone keep their error");
  }
  const double d = 0.002;
  const PlateGap gap(d, 0.008, 12, 0.002);
  const auto& [m, r, fm, loc] = gap;
  ASSERT_EQ(r.conductors.size(), 2u);
  // Channel 0: the electrode's pair; channel 1: the grounded wall's; -1: none.
  const std::vector<pe::EmissionSite> sites = {{0, Eigen::Vector3d(0.001, 0.002, 0.002), 2.0, 1.0, 0, 0},
                                               {0, Eigen::Vector3d(0.0075, -0.003, 0.002), 1.0, 0.8, 1, 0},
                                               {0, Eigen::Vector3d(0.012, 0.001, 0.002), 1.0, 1.0, 0, 1},
                                               {0, Eigen::Vector3d(0.020, 0.004, 0.0005), 0.7, 1.0, 0, 1},
                                               {2, Eigen::Vector3d(0.001, -0.002, 0.004), 1.5, 1.0, 0, 0},
                                               {1, Eigen::Vector3d(0.012, 0.005, 0.004), 0.8, 0.9, 1, 1},
                                               {1, Eigen::Vector3d(0.022, 0.0, -0.001), 0.6, 1.0, 0, -1}};
  const std::vector<EscapeSpec> specs = {{EnergyDistribution::triangular, AngularDistribution::cosine, 0.2},
                                         {EnergyDistribution::fowler_dubridge, AngularDistribution::normal, 0.2, 300}};
  const std::vector<char> tm = {1, 0, 0};
  const int P = 4;
  const double vtm = 0.1;
  std::vector<Eigen::VectorXd> phases;
  pe::PlanarControl control(sites, specs, tm, 2, P);
  for (int j = 0; j < P; ++j) {
    const double v_el = 0.3 + 0.4 * std::sin(2 * units::pi * (j + 0.5) / P);
    phases.push_back(vtm * r.basis[0] + v_el * r.basis[1]);
    control.barrier_eV(0, j) = vtm - v_el;
    control.barrier_eV(1, j) = vtm;
  }
  pe::LaunchOptions lo;
  lo.phases = P;
  lo.electrons = 2000000;
  lo.seed = 1000;
  const pe::Launches big = pe::sample_launches(fm, loc, sites, specs, lo);
  const pe::RateEstimate reference = pe::net_rate(big, sites, pe::fly_launches(fm, big, phases, 0), tm);
  const int R = 24;
  lo.electrons = 20000;
  double sum = 0, sum2 = 0, stderr2 = 0, plain2 = 0, psum = 0;
  for (int k = 0; k < R; ++k) {
    lo.seed = 1 + static_cast<unsigned long long>(k);
    const pe::Launches L = pe::sample_launches(fm, loc, sites, specs, lo);
    const pe::RateEstimate e = pe::net_rate(L, sites, pe::fly_launches(fm, L, phases, 0), tm, 32, &control);
    sum += e.e_per_J;
    sum2 += e.e_per_J * e.e_per_J;
    stderr2 += e.stderr_e_per_J * e.stderr_e_per_J;
    psum += e.plain_e_per_J;
    plain2 += e.plain_e_per_J * e.plain_e_per_J;
  }
  const double mean = sum / R, var = (sum2 - R * mean * mean) / (R - 1), pvar = (plain2 - psum * psum / R) / (R - 1);
  const double combined = std::sqrt(var / R + reference.stderr_e_per_J * reference.stderr_e_per_J);
  VALIDATE_NEAR("fringes: mean of 24 controlled estimates (e/J per unit weight)", mean, reference.e_per_J, 3 * combined,
                "a plain estimate from 2e6 other electrons; 3 combined sigma");
  const double ratio = var / (stderr2 / R);
  VALIDATE_AT_LEAST("fringes: scatter / stated error^2", ratio, 0.40, "chi^2 with 23 degrees of freedom, 0.5 % quantile / 23");
  VALIDATE_AT_MOST("fringes: scatter / stated error^2", ratio, 1.92, "chi^2 with 23 degrees of freedom, 99.5 % quantile / 23");
  VALIDATE_AT_LEAST("fringes: variance of the counts / of the controlled estimates", pvar / var, 2.0,
                    "the planar escape decides most fates here");
}

}  // namespace
}  // namespace photocharge::test

namespace photocharge::test {
namespace {

// Consistency with the planar model: on wide parallel plates (1 mm apart, electrons from the
// middle of the TM's top face and of the electrode above it, where the field is uniform) the
// plant built from the traced rates has the planar plant's rho+- and equilibria within the Monte
// Carlo error. One pair, one wavelength bin (250 nm, phi = 4.2 eV: E_max = 0.759 eV), two
// sources: one mostly on the TM, one mostly on the electrode; the bias at +-0.5 V.
TEST(Electrons, OnParallelPlatesTheFieldPlantIsThePlanarPlant) {
  const double d = 0.001;
  const PlateGap gap(d, 0.018, 14, 0.001);
  const auto& [m, r, fm, loc] = gap;
  AbsorptionTable t;
  t.wavelength_bins_nm = {250};
  t.surfaces = {{"tm", Body::test_mass, Electrode::ground, 1.6e-3}, {"wall", Body::housing, Electrode::ground, 1e-3},
                {"electrode", Body::housing, Electrode::bias_pos, 1.3e-3}};
  t.pairs = {{"electrode", 1.3e-3, 1.3e-3, d}};
  const std::vector<std::pair<std::string, std::pair<double, double>>> light = {{"a", {0.3, 0.1}}, {"b", {0.05, 0.4}}};
  for (const auto& [name, f] : light) {
    SourceAbsorption s;
    s.name = name;
    s.center_nm = 250;
    s.photons = 1000;
    PairAbsorption pa;
    pa.housing = "electrode";
    pa.tm_spectrum = {f.first};
    pa.housing_spectrum = {f.second};
    pa.tm_absorbed = f.first;
    pa.housing_absorbed = f.second;
    s.pairs = {pa};
    t.sources.push_back(s);
  }
  emission::EmissionConfig cfg;
  cfg.tm_coupling = emission::TmCoupling::none;
  cfg.tm_capacitance_F = 10e-12;
  cfg.bias_V = 0.5;
  cfg.source_power_W = {{"a", 1e-9}, {"b", 1e-9}};
  const emission::PhotoemissionModel planar(t, cfg);

  // The traced rates: sites spread over |x|, |y| < 4 mm of both plates with the table's photons.
  const double photon_J = units::photon_energy_J(250), e_max = photon_J / units::elementary_charge_C - 4.2;
  emission::TracedRates tr;
  tr.path = "traced";
  tr.bias_V = cfg.bias_V;
  for (int i = 0; i <= 120; ++i) tr.vtm_V.push_back(-1.5 + 0.025 * i);  // every equilibrium inside
  std::vector<std::array<std::vector<double>, 2>> err(2);
  for (std::size_t s = 0; s < 2; ++s) {
    std::vector<pe::EmissionSite> sites;
    const int K = 400;
    for (int k = 0; k < K; ++k) {
      const double x = -0.004 + 0.008 * ((k * 37) % K + 0.5) / K, y = -0.004 + 0.008 * ((k * 101) % K + 0.5) / K;
      sites.push_back({0, Eigen::Vector3d(x, y, 0.002), light[s].second.first * 3.1e-5 / photon_J / K, e_max, 0});
      sites.push_back({2, Eigen::Vector3d(x, y, 0.002 + d), light[s].second.second * 1.3e-5 / photon_J / K, e_max, 0});
    }
    pe::LaunchOptions lo;
    lo.electrons = 100000;
    lo.seed = 3;
    lo.stream = static_cast<std::uint32_t>(s);
    const pe::Launches L = pe::sample_launches(fm, loc, sites, {{EnergyDistribution::triangular, AngularDistribution::normal, 0.2}}, lo);
    for (int sign : {1, -1}) {
      const std::size_t k = sign > 0 ? 0 : 1;
      for (double v : tr.vtm_V) {
        const pe::Landings land = pe::fly_launches(fm, L, {v * r.basis[0] + sign * cfg.bias_V * r.basis[1]}, 0);
        const pe::RateEstimate e = pe::net_rate(L, sites, land, {1, 0, 0});
        tr.rate_per_W[light[s].first][k].push_back(e.e_per_J);
        tr.stderr_per_W[light[s].first][k].push_back(e.stderr_e_per_J);
        err[s][k].push_back(e.stderr_e_per_J);
      }
    }
  }
  emission::EmissionConfig fcfg = cfg;
  fcfg.traced = tr;
  const emission::PhotoemissionModel field(t, fcfg);
  const auto ap = emission::summarize_actuator(planar, cfg, 0.0), af = emission::summarize_actuator(field, fcfg, 0.0);
  ASSERT_GE(ap.positive_mode, 0);
  ASSERT_GE(ap.negative_mode, 0);
  EXPECT_EQ(af.positive_mode, ap.positive_mode);
  EXPECT_EQ(af.negative_mode, ap.negative_mode);
  // rho+- are the chosen modes' |dV/dt| at 0 V: e |rate| / C_T, the rate's error from its batch means.
  auto sigma_rho = [&](int mode) {
    const auto& md = ap.modes[static_cast<std::size_t>(mode)];
    const std::size_t s = md.source == "a" ? 0 : 1, k = md.bias_V > 0 ? 0 : 1;
    return units::elementary_charge_C * err[s][k][60] * 1e-9 / *cfg.tm_capacitance_F * 1e3;  // mV/s at V_TM = 0 (index 60)
  };
  VALIDATE_NEAR("wide parallel plates: the field plant's rho+ (mV/s)", af.rho_pos_mV_per_s, ap.rho_pos_mV_per_s, 3 * sigma_rho(ap.positive_mode),
                "the planar plant's rho+; 3 sigma of the traced rate");
  VALIDATE_NEAR("the field plant's rho- (mV/s)", af.rho_neg_mV_per_s, ap.rho_neg_mV_per_s, 3 * sigma_rho(ap.negative_mode),
                "the planar plant's rho-; 3 sigma of the traced rate");
  // k_p (the chosen modes' mean -A_TM, the traced curve's slope at 0 V) within 3 of its stated
  // errors: the points' errors through the interpolant's slope (PhotoemissionModel::rate_slope_vtm_stderr).
  double kp_var = 0;
  for (int i : {af.positive_mode, af.negative_mode}) {
    const auto& md = af.modes[static_cast<std::size_t>(i)];
    const double se = units::elementary_charge_C * field.rate_slope_vtm_stderr(field.source_index(md.source), md.power_nW * units::nW, md.bias_V, 0.0) /
                      field.capacitance_F();
    EXPECT_GT(se, 0);
    kp_var += se * se;
  }
  VALIDATE_NEAR("the field plant's k_p (1/s)", af.k_p_per_s, ap.k_p_per_s, 3 * std::sqrt(kp_var) / 2,
                "the planar plant's k_p; 3 of the slope errors stated by the field plant");
  // Every mode's equilibrium: within 3 sigma of the rate there over the slope there.
  for (std::size_t i = 0; i < ap.modes.size(); ++i) {
    const auto& p = ap.modes[i];
    const auto& f = af.modes[i];
    ASSERT_EQ(p.equilibrium_V.has_value(), f.equilibrium_V.has_value()) << p.source << " " << p.bias_V;
    if (!p.equilibrium_V) continue;
    const std::size_t s = p.source == "a" ? 0 : 1, k = p.bias_V > 0 ? 0 : 1;
    const double v = *p.equilibrium_V;
    const std::size_t j = static_cast<std::size_t>(std::lround((v + 1.5) / 0.025));
    const double slope = std::abs(planar.rate_slope_vtm(static_cast<int>(s), 1.0, p.bias_V, v));
    ASSERT_GT(slope, 0);
    VALIDATE_NEAR("equilibrium of source " + p.source + " at " + g(p.bias_V) + " V bias (V)", *f.equilibrium_V, v, 3 * err[s][k][j] / slope,
                  "the planar plant's equilibrium; 3 sigma of the rate over the slope");
  }
}

}  // namespace
}  // namespace photocharge::test
