// Ray tracing against scenes with known answers. Tolerances: 4 standard errors (batch means over
// chunks, or the binomial sigma where stated); deterministic cases to round-off.
#include <gtest/gtest.h>

#include <Random123/philox.h>

#include <cmath>
#include <numbers>
#include <complex>
#include <map>

#include "photocharge/geometry/analysis.hpp"
#include "photocharge/raytrace/optics.hpp"
#include "photocharge/raytrace/sampling.hpp"
#include "photocharge/raytrace/tracer.hpp"
#include "capacitance_meshes.hpp"
#include "record.hpp"

using namespace photocharge;
using namespace photocharge::raytrace;
using photocharge::test::g;
constexpr double kPi = std::numbers::pi;

namespace {

Material black() {
  Material m;
  m.name = "black";
  m.reflection = Reflection::constant;
  m.reflectance = 0;
  m.scattering = Scattering::lambertian;
  return m;
}

Material metal(double n, double k, const std::string& name = "metal") {
  Material m;
  m.name = name;
  m.reflection = Reflection::fresnel;
  m.optical_constants = {"const", {100.0, 1000.0}, {n, n}, {k, k}};
  m.scattering = Scattering::specular;
  return m;
}

/// Adds a quad (a, b, c, d counter-clockwise seen from its front) as a new surface.
void add_quad(SensorModel& m, const std::string& name, int material, const Eigen::Vector3d& a, const Eigen::Vector3d& b,
              const Eigen::Vector3d& c, const Eigen::Vector3d& d) {
  const int s = static_cast<int>(m.surfaces.size());
  m.surfaces.push_back({name, Body::housing, Electrode::ground, material});
  const int i = static_cast<int>(m.vertices_m.size());
  m.vertices_m.insert(m.vertices_m.end(), {a, b, c, d});
  m.triangles.push_back({i, i + 1, i + 2});
  m.triangles.push_back({i, i + 2, i + 3});
  m.triangle_surface.insert(m.triangle_surface.end(), {s, s});
}

Source pencil(const Eigen::Vector3d& p, const Eigen::Vector3d& d) {
  Source s;
  s.name = "beam";
  s.position_m = p;
  s.direction = d.normalized();
  s.profile = Profile::cone;
  s.half_angle_rad = 0;
  s.center_nm = 250;
  return s;
}

double absorbed(const TraceResult& r, const std::string& surface, int source = 0) {
  for (const auto& s : r.table.sources[source].surfaces)
    if (s.name == surface) return s.absorbed;
  return -1;
}
double stderr_of(const TraceResult& r, const std::string& surface, int source = 0) {
  for (const auto& s : r.table.sources[source].surfaces)
    if (s.name == surface) return s.stderr_;
  return -1;
}

/// Icosphere of radius r, `levels` subdivisions, outward winding.
void icosphere(SensorModel& m, double r, int levels, int material, const std::string& name, const std::string& port_name,
               double port_cos) {
  const auto [v, f] = test::unit_icosphere(levels);
  const int base = static_cast<int>(m.vertices_m.size());
  for (const auto& p : v) m.vertices_m.push_back(p * r);
  const int s = static_cast<int>(m.surfaces.size());
  m.surfaces.push_back({name, Body::housing, Electrode::ground, material});
  m.surfaces.push_back({port_name, Body::housing, Electrode::ground, material});
  for (const auto& tri : f) {
    const Eigen::Vector3d c = (v[tri[0]] + v[tri[1]] + v[tri[2]]) / 3.0;
    if (c.normalized().z() > port_cos) continue;  // the port: no triangles
    m.triangles.push_back({base + tri[0], base + tri[1], base + tri[2]});
    m.triangle_surface.push_back(s);
  }
}

double triangle_solid_angle(const Eigen::Vector3d& a, const Eigen::Vector3d& b, const Eigen::Vector3d& c) {
  return std::abs(signed_solid_angle_sr(Eigen::Vector3d::Zero(), a, b, c));  // seen from the origin
}


/// A 20 mm plate of material 0 at z = 0 in a black box of half side L = 50 mm; the top wall is
/// its own surface.
SensorModel plate_in_black_box(const Material& plate) {
  SensorModel m;
  m.materials = {plate, black()};
  const double L = 0.05;
  add_quad(m, "plate", 0, {-0.01, -0.01, 0}, {0.01, -0.01, 0}, {0.01, 0.01, 0}, {-0.01, 0.01, 0});
  add_quad(m, "top", 1, {-L, -L, L}, {L, -L, L}, {L, L, L}, {-L, L, L});
  add_quad(m, "bottom", 1, {-L, -L, -L}, {-L, L, -L}, {L, L, -L}, {L, -L, -L});
  add_quad(m, "xp", 1, {L, -L, -L}, {L, L, -L}, {L, L, L}, {L, -L, L});
  add_quad(m, "xn", 1, {-L, -L, -L}, {-L, -L, L}, {-L, L, L}, {-L, L, -L});
  add_quad(m, "yp", 1, {-L, L, -L}, {-L, L, L}, {L, L, L}, {L, L, -L});
  add_quad(m, "yn", 1, {-L, -L, -L}, {L, -L, -L}, {L, -L, L}, {-L, -L, L});
  return m;
}
}  // namespace

TEST(RaytraceValidation, IsotropicPointSourceAndBlackRectangleGiveTheSolidAngle) {
  SensorModel m;
  m.materials = {black()};
  const double a = 0.02, b = 0.03, d = 0.01;
  add_quad(m, "plate", 0, {-a / 2, -b / 2, d}, {a / 2, -b / 2, d}, {a / 2, b / 2, d}, {-a / 2, b / 2, d});
  Source s = pencil({0, 0, 0}, {0, 0, 1});
  s.profile = Profile::isotropic;
  m.sources = {s};
  TraceOptions o;
  o.photons_per_source = 400000;
  o.threads = 2;
  const TraceResult r = trace(m, compute_pairs(m), o);
  const double omega = 4 * std::asin(a * b / std::sqrt((a * a + 4 * d * d) * (b * b + 4 * d * d)));
  const double p = omega / (4 * kPi);
  const double sigma = std::sqrt(p * (1 - p) / o.photons_per_source);
  VALIDATE_NEAR("20 x 30 mm black plate 10 mm from an isotropic point: absorbed fraction", absorbed(r, "plate"), p, 4 * sigma,
                "solid angle of a rectangle, 4 asin(ab / sqrt((a^2 + 4d^2)(b^2 + 4d^2))) / 4 pi; 4 binomial sigma");
  VALIDATE_NEAR("its batch-means standard error", stderr_of(r, "plate"), sigma, 0.25 * sigma, "binomial sigma sqrt(p (1 - p) / N); 25 %");
  VALIDATE_NEAR("escaped fraction", r.table.sources[0].escaped, 1 - p, 4 * sigma, "1 - p; 4 binomial sigma");
}

TEST(RaytraceValidation, ClosedEnclosureAbsorbsEverything) {
  SensorModel m;
  Material grey = black();
  grey.reflectance = 0.9;
  m.materials = {grey};
  icosphere(m, 0.05, 3, 0, "sphere", "port", 2.0);  // no port
  Source s = pencil({0.01, 0.0, 0.0}, {0, 0, 1});
  s.profile = Profile::isotropic;
  m.sources = {s};
  TraceOptions o;
  o.photons_per_source = 5000;
  o.roulette_weight = 0;  // without roulette the closure is exact
  o.max_bounces = 400;
  o.threads = 2;
  const TraceResult r = trace(m, compute_pairs(m), o);
  VALIDATE_NEAR("closed grey sphere (rho = 0.9), no roulette: absorbed fraction", absorbed(r, "sphere"), 1.0, 1e-12,
                "conservation of energy; rounding");
  EXPECT_EQ(r.table.sources[0].escaped, 0.0);
  VALIDATE_AT_MOST("power left after 400 bounces", r.table.sources[0].terminated, 1e-17, "0.9^400 = 5e-19");
}

TEST(RaytraceValidation, IntegratingSphereWithAPort) {
  SensorModel m;
  const double rho = 0.8;
  Material grey = black();
  grey.reflectance = rho;
  m.materials = {grey};
  const double R = 0.05;
  icosphere(m, R, 5, 0, "sphere", "port", std::cos(25 * kPi / 180));
  // f: the port's share of the (tessellated) sphere's area; f0: its solid-angle share seen from
  // the source at the centre. Both exact for this tessellation.
  SensorModel full;
  full.materials = m.materials;
  icosphere(full, R, 5, 0, "sphere", "port", 2.0);
  double a_wall = 0, a_all = 0, omega_wall = 0;
  for (std::size_t t = 0; t < m.triangles.size(); ++t) a_wall += m.triangle_area_m2(t);
  for (std::size_t t = 0; t < full.triangles.size(); ++t) a_all += full.triangle_area_m2(t);
  for (const auto& tri : m.triangles) omega_wall += triangle_solid_angle(m.vertices_m[tri[0]], m.vertices_m[tri[1]], m.vertices_m[tri[2]]);
  const double f = 1 - a_wall / a_all, f0 = 1 - omega_wall / (4 * kPi);
  Source s = pencil({0, 0, 0}, {0, 0, 1});
  s.profile = Profile::isotropic;
  m.sources = {s};
  TraceOptions o;
  o.photons_per_source = 400000;
  o.threads = 2;
  const TraceResult r = trace(m, compute_pairs(m), o);
  const double expected = (1 - f0) * (1 - rho) / (1 - rho * (1 - f));
  VALIDATE_NEAR("integrating sphere (rho = 0.8, 25 deg port): wall absorption", absorbed(r, "sphere"), expected, 4 * stderr_of(r, "sphere"),
                "(1 - f0)(1 - rho) / (1 - rho (1 - f)), the integrating-sphere series; 4 batch-means sigma");
  // Each photon carries exactly its power (the roulette's survivors included): closure to rounding.
  EXPECT_NEAR(absorbed(r, "sphere") + r.table.sources[0].escaped, 1.0, 1e-12);
}

// With the Russian roulette on (the default 1e-4), a closed grey sphere (rho = 0.9: every photon
// reaches the roulette) still absorbs exactly everything, never more, at every photon count.
TEST(RaytraceValidation, ClosedSphereWithRouletteAbsorbsEverythingAtAnyPhotonCount) {
  SensorModel m;
  Material grey = black();
  grey.reflectance = 0.9;
  m.materials = {grey};
  icosphere(m, 0.05, 3, 0, "sphere", "port", 2.0);
  Source s = pencil({0.0, 0.0, 0.0}, {0, 0, 1});
  s.profile = Profile::isotropic;
  m.sources = {s};
  for (long long n : {1LL, 3LL, 100LL, 4096LL, 5000LL, 40000LL}) {
    TraceOptions o;
    o.photons_per_source = n;
    o.threads = 2;
    const TraceResult r = trace(m, compute_pairs(m), o);
    VALIDATE_NEAR("closed grey sphere with roulette, " + g(static_cast<double>(n)) + " photons: absorbed", absorbed(r, "sphere"), 1.0, 1e-12,
                  "conservation of energy (the roulette's survivors carry the lost weight); rounding");
    EXPECT_LE(absorbed(r, "sphere"), 1.0) << n;
  }
}

// Independent form of the Fresnel equations (Born & Wolf): q = sqrt(N^2 - sin^2),
// rs = (cos - q)/(cos + q), rp = (N^2 cos - q)/(N^2 cos + q).
std::pair<double, double> reference_rs_rp(double theta, double n, double k) {
  const std::complex<double> N(n, k), N2 = N * N;
  const double c = std::cos(theta), s2 = std::sin(theta) * std::sin(theta);
  const std::complex<double> q = std::sqrt(N2 - s2);
  return {std::norm((c - q) / (c + q)), std::norm((N2 * c - q) / (N2 * c + q))};
}

TEST(RaytraceValidation, PlateInBlackBoxAbsorbsOneMinusFresnel) {
  const double n = 1.33, k = 1.64;  // gold near 250 nm
  for (double deg : {0.0, 30.0, 60.0, 75.0, 85.0}) {
    SCOPED_TRACE(deg);
    SensorModel m = plate_in_black_box(metal(n, k));
    const double th = deg * kPi / 180;
    const Eigen::Vector3d d(std::sin(th), 0.0, -std::cos(th));
    m.sources = {pencil(Eigen::Vector3d(0.001, 0.002, 0) - 0.02 * d, d)};
    TraceOptions o;
    o.photons_per_source = 1000;
    const TraceResult r = trace(m, compute_pairs(m), o);
    const auto [Rs, Rp] = reference_rs_rp(th, n, k);
    VALIDATE_NEAR("gold plate (n = 1.33, k = 1.64) at " + g(deg) + " deg: absorbed", absorbed(r, "plate"), 1 - 0.5 * (Rs + Rp), 1e-12,
                  "1 - (Rs + Rp) / 2, Fresnel equations in Born & Wolf's complex form; rounding");
  }
  for (double c : {1.0, 0.8, 0.5, 0.2, 0.01}) EXPECT_NEAR(fresnel_unpolarized(c, n, k), fresnel(c, n, k).R(), 1e-14);
  // The one-division real form against the complex amplitudes for a metal, a dielectric (k = 0,
  // through Brewster's angle) and near grazing incidence.
  for (const auto& [nn, kk] : std::vector<std::pair<double, double>>{{1.33, 1.64}, {0.2, 3.5}, {1.5, 0.0}, {2.4, 0.01}})
    for (double c : {1.0, 0.9, 0.55470019622522912 /* Brewster for 1.5 */, 0.3, 1e-3, 1e-7})
      EXPECT_NEAR(fresnel_unpolarized(c, nn, kk), fresnel(c, nn, kk).R(), 1e-13) << nn << " " << kk << " " << c;
  EXPECT_EQ(fresnel_unpolarized(0.0, n, k), 1.0);
  EXPECT_NEAR(fresnel(1.0, n, k).R(), ((n - 1) * (n - 1) + k * k) / ((n + 1) * (n + 1) + k * k), 1e-15);
}

TEST(RaytraceValidation, TwoSpecularBouncesAt75DegreesWithPolarisation) {
  const double n = 1.33, k = 1.64, th = 75 * kPi / 180;
  auto build = [&] {
    SensorModel m;
    m.materials = {metal(n, k)};
    const double h = 0.01, x1 = h * std::tan(th);
    add_quad(m, "a", 0, {-0.01, -0.01, 0}, {0.01, -0.01, 0}, {0.01, 0.01, 0}, {-0.01, 0.01, 0});
    add_quad(m, "b", 0, {x1 - 0.01, -0.01, h}, {x1 - 0.01, 0.01, h}, {x1 + 0.01, 0.01, h}, {x1 + 0.01, -0.01, h});
    const Eigen::Vector3d d(std::sin(th), 0.0, -std::cos(th));
    m.sources = {pencil(Eigen::Vector3d(0, 0, 0) - 0.005 * d, d)};
    return m;
  };
  const auto [Rs, Rp] = reference_rs_rp(th, n, k);
  TraceOptions o;
  o.photons_per_source = 100;
  o.polarization = true;
  SensorModel m = build();
  TraceResult r = trace(m, compute_pairs(m), o);
  VALIDATE_NEAR("two gold mirrors at 75 deg, polarised: leaves after both", r.table.sources[0].escaped, 0.5 * (Rs * Rs + Rp * Rp), 1e-12,
                "(Rs^2 + Rp^2) / 2 (s stays s, p stays p); rounding");
  VALIDATE_NEAR("absorbed by the second mirror", absorbed(r, "b"), 0.5 * (Rs + Rp) - 0.5 * (Rs * Rs + Rp * Rp), 1e-12,
                "(Rs + Rp) / 2 - (Rs^2 + Rp^2) / 2; rounding");
  o.polarization = false;
  r = trace(m, compute_pairs(m), o);
  VALIDATE_NEAR("the same, unpolarised: leaves after both", r.table.sources[0].escaped, 0.25 * (Rs + Rp) * (Rs + Rp), 1e-12,
                "((Rs + Rp) / 2)^2; rounding");
  // The effect is large on the second surface (tens of percent).
  EXPECT_GT(std::abs((0.5 * (Rs + Rp) - 0.5 * (Rs * Rs + Rp * Rp)) / (0.5 * (Rs + Rp) - 0.25 * (Rs + Rp) * (Rs + Rp)) - 1), 0.1);
}

TEST(RaytraceValidation, ResultsDoNotDependOnTheTriangleWinding) {
  SensorModel m;
  m.materials = {metal(1.33, 1.64)};
  add_quad(m, "plate", 0, {-0.01, -0.01, 0}, {0.01, -0.01, 0}, {0.01, 0.01, 0}, {-0.01, 0.01, 0});
  m.sources = {pencil({0, 0, 0.01}, {0.3, 0.1, -1})};
  TraceOptions o;
  o.photons_per_source = 100;
  const double a = absorbed(trace(m, compute_pairs(m), o), "plate");
  for (auto& t : m.triangles) std::swap(t[1], t[2]);
  EXPECT_EQ(absorbed(trace(m, compute_pairs(m), o), "plate"), a);
}

// ---- sampler chi-square tests (20 equiprobable bins, critical value p = 0.001 for 19 dof) ----
namespace {
constexpr double kChi2Crit19 = 43.82;
constexpr const char* kChi2Source = "chi^2 critical value, 19 degrees of freedom, p = 0.001 (2e5 samples)";
template <class Sample, class Cdf>
double chi_square(Sample sample, Cdf cdf, int n = 200000) {
  r123::Philox4x32 rng;
  r123::Philox4x32::key_type key = {{7, 11}};
  std::vector<int> counts(20, 0);
  for (int i = 0; i < n; ++i) {
    const auto r = rng({{static_cast<uint32_t>(i), 0, 0, 0}}, key);
    const double u1 = (r[0] + 0.5) / 4294967296.0, u2 = (r[1] + 0.5) / 4294967296.0;
    const double c = cdf(sample(u1, u2));
    ++counts[std::min(19, static_cast<int>(c * 20))];
  }
  double chi2 = 0;
  for (int c : counts) chi2 += (c - n / 20.0) * (c - n / 20.0) / (n / 20.0);
  return chi2;
}
}  // namespace

TEST(Sampling, ConeIsUniformInSolidAngle) {
  const double tmax = 0.4;
  VALIDATE_AT_MOST("cone (0.4 rad): chi^2 of cos(theta), 20 bins", chi_square([&](double a, double b) { return sample_cone(a, b, tmax); },
                       [&](const Eigen::Vector3d& w) { return (1 - w.z()) / (1 - std::cos(tmax)); }),
            kChi2Crit19, kChi2Source);
  VALIDATE_AT_MOST("cone: chi^2 of the azimuth", chi_square([&](double a, double b) { return sample_cone(a, b, tmax); },
                       [&](const Eigen::Vector3d& w) { return (std::atan2(w.y(), w.x()) + kPi) / (2 * kPi); }),
            kChi2Crit19, kChi2Source);
  EXPECT_NEAR(sample_cone(0.3, 0.7, 0.0).z(), 1.0, 1e-15);
}

TEST(Sampling, CosinePowerMatchesItsPdf) {
  for (double m : {1.0, 4.0}) {
    // pdf ~ cos^m over the hemisphere: CDF in cos theta is 1 - cos^(m+1).
    VALIDATE_AT_MOST("cos^" + g(m) + " lobe: chi^2 against the CDF 1 - cos^(m+1)", chi_square([&](double a, double b) { return sample_cos_power(a, b, m); },
                         [&](const Eigen::Vector3d& w) { return 1 - std::pow(w.z(), m + 1); }),
              kChi2Crit19, kChi2Source);
  }
}

TEST(Sampling, IsotropicIsUniform) {
  VALIDATE_AT_MOST("isotropic: chi^2 of cos(theta)", chi_square([](double a, double b) { return sample_isotropic(a, b); }, [](const Eigen::Vector3d& w) { return (1 - w.z()) / 2; }),
            kChi2Crit19, kChi2Source);
}

TEST(Sampling, GgxVisibleNormalsAtNormalIncidenceFollowD) {
  // At normal view, D_v(m) = D(m) cos(theta_m); its CDF in theta is tan^2 / (alpha^2 + tan^2).
  const double alpha = 0.3;
  const Eigen::Vector3d v(0, 0, 1);
  VALIDATE_AT_MOST("GGX (alpha = 0.3) visible normals at normal view: chi^2 against tan^2 / (alpha^2 + tan^2)",
                   chi_square([&](double a, double b) { return sample_ggx_vndf(v, alpha, a, b); },
                       [&](const Eigen::Vector3d& mh) {
                         const double t2 = (1 - mh.z() * mh.z()) / (mh.z() * mh.z());
                         return t2 / (alpha * alpha + t2);
                       }),
            kChi2Crit19, kChi2Source);
}

TEST(Sampling, GgxVisibleNormalsAtObliqueViewFollowDv) {
  // D_v(m) = G1(v) max(0, v.m) D(m) / v.z; compare the distribution of cos(theta_m) with the
  // numerically integrated CDF of D_v.
  const double alpha = 0.4, tv = 1.0;
  const Eigen::Vector3d v(std::sin(tv), 0, std::cos(tv));
  auto D = [&](const Eigen::Vector3d& mh) {
    const double c2 = mh.z() * mh.z(), t2 = (1 - c2) / c2;
    return alpha * alpha / (kPi * c2 * c2 * (alpha * alpha + t2) * (alpha * alpha + t2));
  };
  const int nt = 400, np = 200;
  std::vector<double> cdf(nt + 1, 0.0);
  for (int i = 0; i < nt; ++i) {
    const double th = (i + 0.5) * (kPi / 2) / nt;
    double s = 0;
    for (int j = 0; j < np; ++j) {
      const double ph = (j + 0.5) * 2 * kPi / np;
      const Eigen::Vector3d mh(std::sin(th) * std::cos(ph), std::sin(th) * std::sin(ph), std::cos(th));
      s += std::max(0.0, v.dot(mh)) * D(mh) * std::sin(th);
    }
    cdf[i + 1] = cdf[i] + s;
  }
  for (auto& c : cdf) c /= cdf.back();
  VALIDATE_AT_MOST("GGX (alpha = 0.4) visible normals at 1 rad: chi^2 against the quadrature of D_v",
                   chi_square([&](double a, double b) { return sample_ggx_vndf(v, alpha, a, b); },
                       [&](const Eigen::Vector3d& mh) {
                         const double th = std::acos(std::clamp(mh.z(), -1.0, 1.0));
                         const double x = th / (kPi / 2) * nt;
                         const int i = std::clamp(static_cast<int>(x), 0, nt - 1);
                         return cdf[i] + (x - i) * (cdf[i + 1] - cdf[i]);
                       }),
            kChi2Crit19, kChi2Source);
}

// Gaussian beam: the polar angle of a 2D Gaussian of sigma = w / 2 in the tangent plane is
// Rayleigh distributed, P(theta <= x) = 1 - exp(-2 x^2 / w^2) (the 1/e^2 half width w).
TEST(Sampling, GaussianBeamFollowsItsRayleighPolarAngle) {
  const double w = 0.2;
  VALIDATE_AT_MOST("Gaussian beam (w = 0.2 rad): chi^2 against the Rayleigh CDF 1 - exp(-2 theta^2 / w^2)",
                   chi_square([&](double a, double b) { return sample_gaussian_beam(a, b, w); },
                       [&](const Eigen::Vector3d& d) {
                         const double th = std::acos(std::clamp(d.z(), -1.0, 1.0));
                         return 1 - std::exp(-2 * th * th / (w * w));
                       }),
            kChi2Crit19, kChi2Source);
  VALIDATE_AT_MOST("Gaussian beam: chi^2 of the azimuth", chi_square([&](double a, double b) { return sample_gaussian_beam(a, b, w); },
                       [&](const Eigen::Vector3d& d) { return (std::atan2(d.y(), d.x()) + kPi) / (2 * kPi); }),
            kChi2Crit19, kChi2Source);
}

// Spectral bins: a Gaussian spectrum (FWHM 10 nm at 250 nm) absorbed at its first hit on a black
// TM lands in 2 nm bins centred on 250 + 2k nm with probabilities from the normal CDF over
// [c - 1, c + 1); each bin within 5 binomial standard deviations.
TEST(RaytraceValidation, SpectralBinsHoldTheGaussianSpectrum) {
  SensorModel m;
  m.materials = {black()};
  const double a = 5e-3;
  m.vertices_m = {{-a, -a, 0}, {a, -a, 0}, {a, a, 0}, {-a, a, 0}, {-a, -a, 5e-3}, {-a, a, 5e-3}, {a, a, 5e-3}, {a, -a, 5e-3}};
  m.surfaces = {{"tm", Body::test_mass, Electrode::ground, 0}, {"plate", Body::housing, Electrode::ground, 0}};
  m.triangles = {{0, 1, 2}, {0, 2, 3}, {4, 5, 6}, {4, 6, 7}};
  m.triangle_surface = {0, 0, 1, 1};
  Source s = pencil({0, 0, 2.5e-3}, {0, 0, -1});
  s.fwhm_nm = 10;
  m.sources = {s};
  TraceOptions o;
  o.photons_per_source = 200000;
  o.threads = 2;
  const Pairing p = compute_pairs(m);
  ASSERT_EQ(p.pairs.size(), 1u);
  const TraceResult r = trace(m, p, o);
  const auto& pa = r.table.sources[0].pairs[0];
  EXPECT_NEAR(pa.tm_absorbed, 1.0, 1e-12);
  const double sigma = 10 / (2 * std::sqrt(2 * std::log(2.0)));
  auto Phi = [&](double x) { return 0.5 * std::erfc(-(x - 250) / (sigma * std::sqrt(2.0))); };
  const auto& bins = r.table.wavelength_bins_nm;
  ASSERT_EQ(bins.size(), pa.tm_spectrum.size());
  const double N = static_cast<double>(o.photons_per_source);
  for (std::size_t b = 0; b < bins.size(); ++b) {
    const double lo = b == 0 ? -1e9 : bins[b] - 1, hi = b + 1 == bins.size() ? 1e9 : bins[b] + 1;
    const double pb = Phi(hi) - Phi(lo);
    if (pb > 1e-3)
      VALIDATE_NEAR("Gaussian spectrum (FWHM 10 nm at 250 nm): bin " + g(bins[b]) + " nm", pa.tm_spectrum[b], pb,
                    5 * std::sqrt(pb * (1 - pb) / N) + 1e-12, "normal CDF over the bin; 5 binomial sigma");
    else
      EXPECT_NEAR(pa.tm_spectrum[b], pb, 5 * std::sqrt(pb * (1 - pb) / N) + 1e-12) << bins[b];
  }
}

// Polarisation across two planes of incidence: after mirror a (75 deg, plane x-z) the light
// carries Q = (Rs - Rp) / 2 in a's (s, p) frame; mirror b at the same angle of incidence, its
// plane of incidence rotated by psi about the ray, sees Q cos(2 psi) (the frame rotation mixes Q
// into U), so the light leaving b is R^2 + dR^2 cos(2 psi) with R = (Rs + Rp) / 2, dR = (Rs - Rp) / 2:
// psi = 0: (Rs^2 + Rp^2) / 2; psi = 90 deg: Rs Rp (s of a is p of b); psi = 45 deg: R^2.
TEST(RaytraceValidation, PolarisationFollowsTheRotationBetweenPlanesOfIncidence) {
  const double n = 1.33, k = 1.64, th = 75 * kPi / 180;
  const auto [Rs, Rp] = reference_rs_rp(th, n, k);
  const double R = 0.5 * (Rs + Rp), dR = 0.5 * (Rs - Rp);
  for (double psi_deg : {0.0, 45.0, 90.0, 30.0}) {
    SCOPED_TRACE(psi_deg);
    const double psi = psi_deg * kPi / 180;
    SensorModel m;
    m.materials = {metal(n, k)};
    add_quad(m, "a", 0, {-0.01, -0.01, 0}, {0.01, -0.01, 0}, {0.01, 0.01, 0}, {-0.01, 0.01, 0});
    const Eigen::Vector3d d0(std::sin(th), 0.0, -std::cos(th)), d1(std::sin(th), 0.0, std::cos(th));
    const Eigen::Vector3d es(0, 1, 0), ep(std::cos(th), 0, -std::sin(th));
    const Eigen::Vector3d nb = -std::cos(th) * d1 + std::sin(th) * (std::cos(psi) * ep + std::sin(psi) * es);
    const Eigen::Vector3d c = 0.02 * d1, t1 = nb.unitOrthogonal(), t2 = nb.cross(t1);
    const double s = 0.004;
    add_quad(m, "b", 0, c + s * (-t1 - t2), c + s * (t1 - t2), c + s * (t1 + t2), c + s * (-t1 + t2));
    m.sources = {pencil(Eigen::Vector3d(0, 0, 0) - 0.005 * d0, d0)};
    TraceOptions o;
    o.photons_per_source = 50;
    o.polarization = true;
    const TraceResult r = trace(m, compute_pairs(m), o);
    const double out = R * R + dR * dR * std::cos(2 * psi);
    EXPECT_NEAR(absorbed(r, "a"), 1 - R, 1e-12);
    VALIDATE_NEAR("mirrors at 75 deg, planes of incidence " + g(psi_deg) + " deg apart: leaves after both", r.table.sources[0].escaped, out, 1e-12,
                  "R^2 + dR^2 cos(2 psi) (Stokes frame rotation); rounding");
    EXPECT_NEAR(absorbed(r, "b"), R - out, 1e-12);
  }
}


// Fresnel reflection with Lambertian and mixed scattering: the plate absorbs 1 - R(theta) at the
// first hit whatever the scattering; of the reflected R, the specular part (fraction f) reaches
// the top wall (the specular ray at 30 deg meets it), the Lambertian part with the view factor of
// a point to the centred square above it, 4 x (1 / (2 pi)) 2 (1 / sqrt 2) atan(1 / sqrt 2) =
// 0.5541 (corner-rectangle formula with a = b = c = L). Tolerance: 5 binomial sigma of N photons.
TEST(RaytraceValidation, FresnelWithLambertianAndMixedScattering) {
  const double n = 1.33, k = 1.64, th = 30 * kPi / 180;
  const auto [Rs, Rp] = reference_rs_rp(th, n, k);
  const double R = 0.5 * (Rs + Rp);
  const double F = 4 * (1 / (2 * kPi)) * 2 * (1 / std::sqrt(2.0)) * std::atan(1 / std::sqrt(2.0));
  for (double f : {0.0, 0.3}) {
    SCOPED_TRACE(f);
    Material mat = metal(n, k);
    mat.scattering = f == 0 ? Scattering::lambertian : Scattering::mixed;
    mat.specular_fraction = f;
    SensorModel m = plate_in_black_box(mat);
    const Eigen::Vector3d d(std::sin(th), 0.0, -std::cos(th));
    m.sources = {pencil(Eigen::Vector3d(0, 0, 0) - 0.02 * d, d)};
    TraceOptions o;
    o.photons_per_source = 200000;
    o.threads = 2;
    const TraceResult r = trace(m, compute_pairs(m), o);
    EXPECT_NEAR(absorbed(r, "plate"), 1 - R, 1e-12);
    const double N = static_cast<double>(o.photons_per_source);
    // Per photon the top receives R with probability f + (1 - f) F, else 0.
    const double q = f + (1 - f) * F;
    VALIDATE_NEAR("plate at 30 deg, specular fraction " + g(f) + ": reaches the wall above", absorbed(r, "top"), R * q, 5 * R * std::sqrt(q * (1 - q) / N),
                  "R (f + (1 - f) F), F = 0.5541 the corner-rectangle view factor; 5 binomial sigma");
    EXPECT_NEAR(r.table.sources[0].escaped, 0.0, 1e-15);
  }
}

// GGX: one hit reflects F(v.m) G1(o) of the light for a microfacet normal m drawn from the
// visible-normal distribution D_v(m) = G1(v) max(0, v.m) D(m) / v_z; a reflection below the
// macrosurface (o_z <= 0) is absorbed there. The plate in a black box therefore absorbs
// 1 - rho(v), rho(v) = integral of F G1(o) [o_z > 0] D_v over the hemisphere, computed here by
// quadrature from D and G1 written out (independent of the sampler); 5 sigma of N photons plus
// 1e-4 for the quadrature (its D_v integrates to one within 1e-3 and rho is normalised by it).
TEST(RaytraceValidation, GgxReflectsTheFresnelTimesMaskingWeightOfItsVisibleNormals) {
  const double n = 1.33, k = 1.64, alpha = 0.3;
  for (double deg : {0.0, 60.0}) {
    SCOPED_TRACE(deg);
    const double th = deg * kPi / 180;
    const Eigen::Vector3d v(std::sin(th), 0.0, std::cos(th));  // towards the source, local frame z = normal
    auto G1 = [&](const Eigen::Vector3d& w) {
      if (w.z() <= 0) return 0.0;
      const double t2 = (1 - w.z() * w.z()) / (w.z() * w.z());
      return 2 / (1 + std::sqrt(1 + alpha * alpha * t2));
    };
    auto D = [&](double ct) {
      const double t2 = (1 - ct * ct) / (ct * ct);
      return alpha * alpha / (kPi * ct * ct * ct * ct * (alpha * alpha + t2) * (alpha * alpha + t2));
    };
    double norm = 0, rho = 0, rho2 = 0;
    const int nt = 4000, np = 720;
    for (int i = 0; i < nt; ++i) {
      const double tm = (i + 0.5) * (kPi / 2) / nt, dt = (kPi / 2) / nt;
      for (int j = 0; j < np; ++j) {
        const double pm = (j + 0.5) * 2 * kPi / np, dp = 2 * kPi / np;
        const Eigen::Vector3d mh(std::sin(tm) * std::cos(pm), std::sin(tm) * std::sin(pm), std::cos(tm));
        const double vm = v.dot(mh);
        if (vm <= 0) continue;
        const double w = G1(v) * vm * D(mh.z()) / v.z() * std::sin(tm) * dt * dp;
        norm += w;
        const Eigen::Vector3d o = 2 * vm * mh - v;
        const double x = o.z() > 0 ? fresnel(vm, n, k).R() * G1(o) : 0.0;
        rho += w * x;
        rho2 += w * x * x;
      }
    }
    ASSERT_NEAR(norm, 1.0, 1e-3);  // the quadrature integrates D_v to one
    rho /= norm;
    rho2 /= norm;
    Material mat = metal(n, k);
    mat.scattering = Scattering::ggx;
    mat.roughness = alpha;
    SensorModel m = plate_in_black_box(mat);
    const Eigen::Vector3d d(-std::sin(th), 0.0, -std::cos(th));  // travelling towards -v
    m.sources = {pencil(Eigen::Vector3d(0, 0, 0) - 0.02 * d, d)};
    TraceOptions o;
    o.photons_per_source = 200000;
    o.threads = 2;
    const TraceResult r = trace(m, compute_pairs(m), o);
    const double N = static_cast<double>(o.photons_per_source);
    VALIDATE_NEAR("GGX (alpha = 0.3) gold plate at " + g(deg) + " deg: absorbed", absorbed(r, "plate"), 1 - rho, 5 * std::sqrt((rho2 - rho * rho) / N) + 1e-4,
                  "1 - integral of F G1 D_v by quadrature; 5 sigma + 1e-4");
  }
}

// The U/V terms: three mirrors at 75 deg. After a the light carries Q = dR (frame of a); mirror b's
// plane is rotated by 45 deg, so b receives it as U = +-dR; a reflection keeps I, Q with the
// matrix [[R, dR], [dR, R]] and turns U into C U (+- S V), C = Re(rs rp*) (the retardance); mirror
// c's plane is rotated by a further +-45 deg, turning that U back into Q, so the light leaving c is
// R^3 +- dR^2 C. Both rotations are tried: they must give R^3 + dR^2 C and R^3 - dR^2 C (in some
// order: the sign is a handedness convention). psi_c = 0 (c in b's plane): b's own Q = dR R
// meets c unrotated, R (R^2 + dR^2).
TEST(RaytraceValidation, PolarisationCarriesTheRetardanceThroughU) {
  const double n = 1.33, k = 1.64, th = 75 * kPi / 180;
  const auto [Rs, Rp] = reference_rs_rp(th, n, k);
  const FresnelAmplitudes f = fresnel(std::cos(th), n, k);
  const double R = 0.5 * (Rs + Rp), dR = 0.5 * (Rs - Rp), C = std::real(f.rs * std::conj(f.rp));
  ASSERT_NEAR(f.Rs(), Rs, 1e-12);
  auto mirror_normal = [&](const Eigen::Vector3d& d, const Eigen::Vector3d& ep, const Eigen::Vector3d& es, double psi) {
    return Eigen::Vector3d(-std::cos(th) * d + std::sin(th) * (std::cos(psi) * ep + std::sin(psi) * es));
  };
  auto quad = [&](SensorModel& m, const std::string& name, const Eigen::Vector3d& c, const Eigen::Vector3d& nrm) {
    const Eigen::Vector3d t1 = nrm.unitOrthogonal(), t2 = nrm.cross(t1);
    const double s = 0.004;
    add_quad(m, name, 0, c + s * (-t1 - t2), c + s * (t1 - t2), c + s * (t1 + t2), c + s * (-t1 + t2));
  };
  std::vector<double> outs;
  for (double psi_c_deg : {45.0, -45.0, 0.0}) {
    SCOPED_TRACE(psi_c_deg);
    SensorModel m;
    m.materials = {metal(n, k)};
    add_quad(m, "a", 0, {-0.01, -0.01, 0}, {0.01, -0.01, 0}, {0.01, 0.01, 0}, {-0.01, 0.01, 0});
    const Eigen::Vector3d d0(std::sin(th), 0.0, -std::cos(th)), d1(std::sin(th), 0.0, std::cos(th));
    const Eigen::Vector3d nb = mirror_normal(d1, {std::cos(th), 0, -std::sin(th)}, {0, 1, 0}, kPi / 4);
    const Eigen::Vector3d cb = 0.02 * d1;
    quad(m, "b", cb, nb);
    const Eigen::Vector3d d2 = d1 - 2 * d1.dot(nb) * nb;
    // c's frame continues b's: psi_c = 0 is the zig-zag (c parallel to b's image), as a -> b at psi = 0.
    const Eigen::Vector3d ep2 = (-nb + std::cos(th) * d2).normalized(), es2 = d2.cross(ep2).normalized();
    const Eigen::Vector3d nc = mirror_normal(d2, ep2, es2, psi_c_deg * kPi / 180);
    ASSERT_NEAR(-d2.dot(nc), std::cos(th), 1e-12);
    quad(m, "c", cb + 0.02 * d2, nc);
    m.sources = {pencil(Eigen::Vector3d(0, 0, 0) - 0.005 * d0, d0)};
    TraceOptions o;
    o.photons_per_source = 20;
    o.polarization = true;
    const TraceResult r = trace(m, compute_pairs(m), o);
    ASSERT_NEAR(absorbed(r, "a"), 1 - R, 1e-12);
    ASSERT_NEAR(absorbed(r, "b"), R * (1 - R), 1e-12);  // 45 deg: b sees no Q, R of R
    outs.push_back(r.table.sources[0].escaped);
  }
  const double hi = std::max(outs[0], outs[1]), lo = std::min(outs[0], outs[1]);
  VALIDATE_NEAR("three mirrors at 75 deg, planes +45 / +-45 deg: the larger output", hi, R * R * R + dR * dR * std::abs(C), 1e-12,
                "R^3 + dR^2 |Re(rs rp*)| (the retardance through U); rounding");
  VALIDATE_NEAR("the smaller output", lo, R * R * R - dR * dR * std::abs(C), 1e-12, "R^3 - dR^2 |Re(rs rp*)|; rounding");
  VALIDATE_NEAR("third mirror in the second's plane", outs[2], R * (R * R + dR * dR), 1e-12, "R (R^2 + dR^2); rounding");
  EXPECT_GT(dR * dR * std::abs(C), 1e-3);  // the effect is well above rounding here
}
