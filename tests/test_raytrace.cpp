// Ray tracing on the default sensor: determinism across thread counts, closure, spectra, bins.
#include <gtest/gtest.h>

#include "photocharge/geometry/analysis.hpp"
#include "photocharge/geometry/grs.hpp"
#include "photocharge/raytrace/tracer.hpp"

using namespace photocharge;
using namespace photocharge::raytrace;

namespace {
SensorModel default_sensor() {
  GrsConfig c = default_grs_config();
  SensorModel m = build_grs(c);
  // Gold: a two-row table spanning the spectrum is enough here (the CSV reader is tested apart).
  m.materials[0].optical_constants = {"flat", {200.0, 300.0}, {1.33, 1.33}, {1.64, 1.64}};
  return m;
}
}  // namespace

TEST(Raytrace, SameSeedGivesBitIdenticalNumbersForAnyThreadCount) {
  const SensorModel m = default_sensor();
  const Pairing p = compute_pairs(m);
  TraceOptions o;
  o.photons_per_source = 30000;
  o.chunk_photons = 1024;
  o.threads = 1;
  const TraceResult a = trace(m, p, o);
  o.threads = 2;
  const TraceResult b = trace(m, p, o);
  ASSERT_EQ(a.table.sources.size(), b.table.sources.size());
  for (std::size_t s = 0; s < a.table.sources.size(); ++s) {
    const auto &x = a.table.sources[s], &y = b.table.sources[s];
    EXPECT_EQ(x.escaped, y.escaped);
    EXPECT_EQ(x.escaped_stderr, y.escaped_stderr);
    for (std::size_t i = 0; i < x.surfaces.size(); ++i) {
      EXPECT_EQ(x.surfaces[i].absorbed, y.surfaces[i].absorbed);
      EXPECT_EQ(x.surfaces[i].stderr_, y.surfaces[i].stderr_);
    }
    for (std::size_t i = 0; i < x.pairs.size(); ++i) {
      EXPECT_EQ(x.pairs[i].tm_spectrum, y.pairs[i].tm_spectrum);
      EXPECT_EQ(x.pairs[i].housing_spectrum, y.pairs[i].housing_spectrum);
    }
  }
  // The per-triangle tallies (one shared fixed-point sum per source, atomic adds in whatever
  // order the threads reach them) are bit-identical too, for 1, 2 and 3 threads.
  ASSERT_EQ(a.triangle_absorbed.size(), a.table.sources.size());
  EXPECT_EQ(a.triangle_absorbed, b.triangle_absorbed);
  o.threads = 3;
  EXPECT_EQ(trace(m, p, o).triangle_absorbed, a.triangle_absorbed);
  o.threads = 1;
  o.seed = 2;
  const TraceResult c = trace(m, p, o);
  EXPECT_NE(c.table.sources[0].surfaces[0].absorbed, a.table.sources[0].surfaces[0].absorbed);
}

TEST(Raytrace, PerTriangleTalliesAreOptionalAndSumToTheSurfaces) {
  const SensorModel m = default_sensor();
  const Pairing p = compute_pairs(m);
  TraceOptions o;
  o.photons_per_source = 8000;
  o.chunk_photons = 1000;
  const TraceResult with = trace(m, p, o);
  o.triangle_tallies = false;
  const TraceResult without = trace(m, p, o);
  EXPECT_TRUE(without.triangle_absorbed.empty());
  ASSERT_EQ(with.triangle_absorbed.size(), m.sources.size());
  for (std::size_t s = 0; s < m.sources.size(); ++s) {
    const auto &x = with.table.sources[s], &y = without.table.sources[s];
    for (std::size_t i = 0; i < x.surfaces.size(); ++i) EXPECT_EQ(x.surfaces[i].absorbed, y.surfaces[i].absorbed);
    std::vector<double> per_surface(m.surfaces.size(), 0.0);
    for (std::size_t t = 0; t < m.triangles.size(); ++t) per_surface[m.triangle_surface[t]] += with.triangle_absorbed[s][t];
    // The per-triangle sums are fixed point, 2^-32 of a photon's power: each absorption rounds by
    // at most 2^-33, and there are fewer absorptions than rays.
    const double tol = static_cast<double>(with.rays) * std::ldexp(1.0, -33) / static_cast<double>(o.photons_per_source) + 1e-15;
    for (std::size_t i = 0; i < x.surfaces.size(); ++i) EXPECT_NEAR(per_surface[i], x.surfaces[i].absorbed, tol);
  }
}

TEST(Raytrace, DefaultSensorClosureSpectraAndSplit) {
  const SensorModel m = default_sensor();
  const Pairing p = compute_pairs(m);
  TraceOptions o;
  o.photons_per_source = 40000;
  const TraceResult r = trace(m, p, o);
  ASSERT_EQ(r.table.sources.size(), 2u);
  for (const auto& s : r.table.sources) {
    double absorbed = 0;
    for (const auto& a : s.surfaces) absorbed += a.absorbed;
    // Russian roulette keeps the tallies unbiased; closure holds within the statistics. Each
    // roulette event moves a photon's total by +-w with w < roulette_weight = 1e-4 (killed: -w,
    // survived at 2w: +w, equally likely); a photon meets a geometric number of them (it dies at
    // each with probability 1/2: mean 2), so its total has a variance below 2 (1e-4)^2 and the
    // mean over N = 4e4 photons a standard deviation below 7.1e-7: 2e-6 is 2.8 times that bound
    // (the typical w is half the limit, so about 6 sigma in practice).
    EXPECT_NEAR(absorbed + s.escaped + s.terminated, 1.0, 2e-6);
    for (const auto& pa : s.pairs) {
      double sum = 0;
      for (double v : pa.tm_spectrum) sum += v;
      EXPECT_NEAR(sum, pa.tm_absorbed, 1e-14);
    }
    EXPECT_NEAR(s.test_mass_absorbed, s.surfaces[0].absorbed, 1e-15);  // surface 0 is the TM
  }
  // The TM-aimed LED puts more on the TM than on the housing; the housing-aimed one the reverse.
  EXPECT_GT(r.table.sources[0].test_mass_absorbed, r.table.sources[0].housing_absorbed);
  EXPECT_LT(r.table.sources[1].test_mass_absorbed, r.table.sources[1].housing_absorbed);
}

TEST(Raytrace, WavelengthBinsCoverThreeFwhmOnAGridThroughTheFirstCentre) {
  Source a, b;
  a.center_nm = 250;
  a.fwhm_nm = 11;
  b.center_nm = 255;
  b.fwhm_nm = 0;
  const auto bins = wavelength_bins({a, b}, 2.0);
  EXPECT_LE(bins.front(), 250 - 33 + 1);
  EXPECT_GE(bins.back(), 250 + 33 - 1);
  EXPECT_NEAR(bins[1] - bins[0], 2.0, 1e-12);
  bool has_centre = false;
  for (double w : bins) has_centre |= std::abs(w - 250) < 1e-12;
  EXPECT_TRUE(has_centre);
  EXPECT_EQ(wavelength_bins({b}, 2.0), std::vector<double>{255.0});
}

TEST(Raytrace, TargetStderrTracesOnUntilEverySignificantSurfaceIsBelowIt) {
  const SensorModel m = default_sensor();
  const Pairing p = compute_pairs(m);
  TraceOptions o;
  o.photons_per_source = 8192;
  o.chunk_photons = 1024;
  o.target_stderr = 2e-4;
  o.max_photons_per_source = 2000000;
  const TraceResult r = trace(m, p, o);
  for (const auto& s : r.table.sources) {
    EXPECT_GT(s.photons, o.photons_per_source);  // had to trace on
    EXPECT_LE(s.photons, o.max_photons_per_source);
    for (const auto& a : s.surfaces)
      if (a.absorbed > 0.01 && s.photons < o.max_photons_per_source) EXPECT_LE(a.stderr_, o.target_stderr) << a.name;
  }
}
