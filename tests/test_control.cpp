// Closed-loop control: open-loop analytic solution, SMC reaching and drift, the DOSMC observer's
// error dynamics, PID integral action, the noise generator's PSD, the photoemission plant.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <numbers>
#include <complex>
#include <cstring>
#include <limits>

#include "photocharge/control/controllers.hpp"
#include "photocharge/control/simulator.hpp"
#include "photocharge/common/error.hpp"
#include "photocharge/common/units.hpp"

using namespace photocharge;
using namespace photocharge::control;

namespace {
SimulationConfig config(double duration, double step = 1e-3, double control = 1e-3, double record = 1e-3) {
  SimulationConfig c;
  c.duration_s = duration;
  c.step_s = step;
  c.control_period_s = control;
  c.record_period_s = record;
  c.reference.levels_mV = {0.0};
  c.reference.hold_s = duration;
  c.reference.repeat = 1;
  return c;
}
/// A controller named after its law's type.
ControllerConfig controller(ControlLaw law) {
  ControllerConfig c;
  c.name = std::string(type_name(law));
  c.law = std::move(law);
  return c;
}
/// A TM between a +bias and a -bias electrode, lit by a TM-facing and a housing-facing LED at
/// 250 nm (the planar model, no TM coupling).
std::shared_ptr<const emission::PhotoemissionModel> two_led_model() {
  AbsorptionTable t;
  t.wavelength_bins_nm = {250};
  t.surfaces = {{"tm", Body::test_mass, Electrode::ground, 0.0127},
                {"zb", Body::housing, Electrode::bias_pos, 2e-4},
                {"zn", Body::housing, Electrode::bias_neg, 2e-4}};
  t.pairs = {{"zb", 2e-4, 2e-4, 3.5e-3}, {"zn", 2e-4, 2e-4, 3.5e-3}};
  auto src = [](const std::string& name, double tm, double h) {
    SourceAbsorption s;
    s.name = name;
    s.center_nm = 250;
    for (const char* p : {"zb", "zn"}) s.pairs.push_back({p, tm, h, 0, 0, {tm}, {h}});
    return s;
  };
  t.sources = {src("led_tm", 0.3, 0.05), src("led_eh", 0.05, 0.4)};
  emission::EmissionConfig ec;
  ec.tm_coupling = emission::TmCoupling::none;
  ec.tm_capacitance_F = 34.2e-12;
  auto model = std::make_shared<const emission::PhotoemissionModel>(t, ec);
  return model;
}
SlidingLaw sliding(double kp, double rho) {
  SlidingLaw s;
  s.kp_per_s = kp;
  s.rho_pos_mV_per_s = s.rho_neg_mV_per_s = rho;
  return s;
}
}  // namespace

TEST(Control, OpenLoopConstantInputMatchesTheAnalyticSolution) {
  const double A = 1e-3, B = 0.2, u = 1.5, V0 = 2.0;
  const LinearPlant plant(A, B, 34.2e-12, 0, Environment{});
  SimulationConfig c = config(1000, 0.01, 0.01, 1.0);
  c.reference.initial_mV = V0;
  const auto r = simulate(plant, c, {controller(ConstantParams{u})});
  for (std::size_t i = 0; i < r.t_s.size(); i += 100) {
    const double t = r.t_s[i];
    const double exact = (V0 + B * u / A) * std::exp(A * t) - B * u / A;
    EXPECT_NEAR(r.series[0].vtm_mV[i], exact, 1e-9 * std::abs(exact)) << t;
  }
}

TEST(Control, SmcReachesZeroWhenItsRateBeatsTheDisturbanceAndDriftsOtherwise) {
  const double B = 0.2, f = 0.3;
  Environment env;
  env.disturbance_mV_per_s.bias = f;
  const LinearPlant plant(0, B, 34.2e-12, 0, env);
  ControllerConfig s = controller(SmcParams{sliding(0, 2.0)});  // B rho = 0.4 > 0.3
  SimulationConfig c = config(60);
  c.reference.initial_mV = 1.0;
  auto r = simulate(plant, c, {s});
  // Reaches the surface (|e| ~ B rho Tc chattering) well before the end.
  EXPECT_LT(std::abs(r.series[0].error_mV.back()), 2 * B * 2.0 * 1e-3);
  EXPECT_LT(r.metrics[0].steady_error_max_mV, 2 * B * 2.0 * 1e-3);
  // B rho = 0.2 < 0.3: drifts at |f| - B rho = 0.1 mV/s.
  s.law = SmcParams{sliding(0, 1.0)};
  c.reference.initial_mV = 0.0;
  r = simulate(plant, c, {s});
  const auto& v = r.series[0].vtm_mV;
  const double slope = (v[50000] - v[10000]) / (r.t_s[50000] - r.t_s[10000]);
  EXPECT_NEAR(slope, f - B * 1.0, 1e-9);
}

TEST(Control, DosmcObserverErrorFollowsTheSecondOrderLaw) {
  // Observer error dynamics (seed eq. 43, exact model): s^2 + K2 s + K1 on f~ = f - f^.
  const double K1 = 10000, K2 = 50, f0 = 0.05;
  Environment env;
  env.disturbance_mV_per_s.bias = f0;
  const LinearPlant plant(0, 0.2, 34.2e-12, 0, env);
  const ControllerConfig d = controller(DosmcParams{sliding(1, 0.5), AssumedModel{0, 0.2}, K1, K2});
  const auto r = simulate(plant, config(0.3), {d});
  const double w = std::sqrt(K1), zeta = K2 / (2 * w), wd = w * std::sqrt(1 - zeta * zeta);
  double max_dev = 0;
  for (std::size_t i = 1; i < r.t_s.size(); ++i) {
    const double t = r.t_s[i];
    const double expected = f0 * (1 - std::exp(-zeta * w * t) * (std::cos(wd * t) + zeta * w / wd * std::sin(wd * t)));
    max_dev = std::max(max_dev, std::abs(r.series[0].fhat_mV_per_s[i] - expected));
  }
  // Sampling at 1 ms (w Tc = 0.1) delays the discrete observer by about half a sample.
  EXPECT_LT(max_dev, 0.08 * f0);
  // After 0.3 s the transient (envelope exp(-25 t)) is gone; what remains is the sampled
  // observer's response to the SMC's sign chattering (B rho = 0.1 mV/s flipping every 1 ms).
  EXPECT_NEAR(r.series[0].fhat_mV_per_s.back(), f0, 1e-2 * f0);
}

TEST(Control, DosmcSteadyErrorVanishesForConstantAndSlowDisturbances) {
  Environment env;
  env.disturbance_mV_per_s = {0.05, 0.01, 100.0};
  const LinearPlant plant(3.13e-7, 0.2, 34.2e-12, 0, env);
  DosmcParams dp{sliding(10, 2), AssumedModel{3.13e-7, 0.2}};
  ControllerConfig d = controller(dp);
  SimulationConfig c = config(400, 1e-3, 1e-3, 1.0);
  c.reference.levels_mV = {-12.0};
  c.reference.hold_s = 400;
  const auto r = simulate(plant, c, {d});
  EXPECT_LT(r.metrics[0].steady_error_max_mV, 5e-3);
  EXPECT_LT(r.metrics[0].observer_error_rms_mV_per_s, 1e-3);
  // A 4 ms control period: the observer takes two RK4 substeps a period (h max(K2, sqrt K1)
  // <= 0.2) composed into one map. With a boundary layer instead of the sign (no chattering) the
  // observer's lag behind the slow sinusoid is ~ (K2 / K1) df/dt ~ 3e-6 mV/s.
  dp.law.switching = Switching::saturation;
  dp.law.boundary_mV = 0.01;
  d.law = dp;
  SimulationConfig slow = config(400, 1e-3, 4e-3, 1.0);
  slow.reference = c.reference;
  const auto q = simulate(plant, slow, {d});
  EXPECT_LT(q.metrics[0].observer_error_rms_mV_per_s, 1e-5);  // lag amplitude 3e-6: rms 2e-6
  EXPECT_LT(q.metrics[0].steady_error_max_mV, 1e-5);  // max e ~ f~ / (B (kp + rho / boundary)) ~ 1e-7
}

TEST(Control, PidHasNoSteadyErrorAgainstAConstantDisturbance) {
  Environment env;
  env.disturbance_mV_per_s.bias = 0.1;
  const LinearPlant plant(0, 0.2, 34.2e-12, 0, env);
  ControllerConfig p = controller(PidParams{1.0, 0.04});
  SimulationConfig c = config(1000, 1e-2, 1e-2, 1.0);
  c.reference.levels_mV = {-10.0};
  const auto r = simulate(plant, c, {p});
  EXPECT_LT(std::abs(r.series[0].error_mV.back()), 1e-6);
  // A proportional controller alone keeps the offset: V settles f / (B kp) above the reference.
  p.law = PidParams{1.0, 0};
  const auto r2 = simulate(plant, c, {p});
  EXPECT_NEAR(r2.series[0].error_mV.back(), -0.1 / (0.2 * 1.0), 1e-6);
}

TEST(Control, WhiteNoisePsdMatchesItsAsd) {
  // Welch: 1024-sample Hann segments, 50 % overlap, one-sided PSD; mean over the band.
  const double asd = 20.0, dt = 1e-3;
  const WhiteNoise n(asd, dt, 7, 1);
  const int L = 1024, segments = 400;
  std::vector<double> psd(L / 2 + 1, 0.0), win(L);
  double wss = 0;
  for (int i = 0; i < L; ++i) {
    win[i] = 0.5 - 0.5 * std::cos(2 * std::numbers::pi * i / L);
    wss += win[i] * win[i];
  }
  for (int s = 0; s < segments; ++s) {
    std::vector<std::complex<double>> x(L);
    for (int i = 0; i < L; ++i) x[i] = n(static_cast<uint64_t>(s * L / 2 + i)) * win[i];
    for (int k = 1; k < L / 2; k += 16) {  // a sample of frequencies (a direct DFT is enough)
      std::complex<double> X = 0;
      for (int i = 0; i < L; ++i) X += x[i] * std::polar(1.0, -2 * std::numbers::pi * k * i / L);
      psd[k] += 2 * std::norm(X) * dt / wss;
    }
  }
  double mean = 0;
  int count = 0;
  for (int k = 1; k < L / 2; k += 16) {
    mean += psd[k] / segments;
    ++count;
  }
  mean /= count;
  // The tolerance from the statistics: one Hann periodogram bin is chi^2_2 / 2 (relative
  // variance 1); 50 %-overlapped Hann segments correlate by c = 0.167, so K of them average to a
  // relative variance (1 + 2 c^2) / K; bins 16 apart are independent. The mean over `count`
  // bins has a relative standard deviation sqrt(1.056 / (K count)) = 0.0091 in the PSD, half that
  // in the ASD: 5 sigma = 2.3 %.
  const double sigma_asd = 0.5 * std::sqrt((1 + 2 * 0.167 * 0.167) / (static_cast<double>(segments) * count));
  EXPECT_NEAR(std::sqrt(mean), asd, 5 * sigma_asd * asd);
  EXPECT_NEAR(n.sigma(), asd * std::sqrt(1 / (2 * dt)), 1e-12);
}

// The ziggurat's normals: a Kolmogorov-Smirnov distance below its 1 % critical value
// 1.63 / sqrt(n), moments and tail frequencies within 5 standard errors (10^6 samples, a fixed
// seed: deterministic), fill() equal to operator(), and every sample a function of its index.
TEST(Control, WhiteNoiseSamplesAreStandardNormal) {
  const WhiteNoise n(1.0, 0.5, 11, 3);  // sigma = asd sqrt(1 / (2 dt)) = 1
  const std::size_t N = 1000000;
  std::vector<double> x(N);
  n.fill(0, N, x.data());
  for (std::size_t k : {std::size_t{0}, std::size_t{3}, std::size_t{4}, std::size_t{999999}}) EXPECT_EQ(x[k], n(k));
  std::vector<double> y(97);
  n.fill(123457, y.size(), y.data());
  for (std::size_t i = 0; i < y.size(); ++i) ASSERT_EQ(y[i], x[123457 + i]);
  double m1 = 0, m2 = 0, m4 = 0;
  std::size_t beyond3 = 0, beyond4 = 0;
  for (double v : x) {
    m1 += v;
    m2 += v * v;
    m4 += v * v * v * v;
    beyond3 += std::abs(v) > 3;
    beyond4 += std::abs(v) > 4;
  }
  const double dn = static_cast<double>(N);
  m1 /= dn;
  m2 /= dn;
  m4 /= dn;
  EXPECT_NEAR(m1, 0.0, 5 / std::sqrt(dn));
  EXPECT_NEAR(m2, 1.0, 5 * std::sqrt(2 / dn));
  EXPECT_NEAR(m4, 3.0, 5 * std::sqrt(96 / dn));  // var(x^4) = E x^8 - 9 = 105 - 9
  const double p3 = std::erfc(3 / std::sqrt(2.0)), p4 = std::erfc(4 / std::sqrt(2.0));
  EXPECT_NEAR(beyond3 / dn, p3, 5 * std::sqrt(p3 / dn));
  EXPECT_NEAR(beyond4 / dn, p4, 5 * std::sqrt(p4 / dn));
  std::sort(x.begin(), x.end());
  double D = 0;
  for (std::size_t i = 0; i < N; ++i) {
    const double F = 0.5 * std::erfc(-x[i] / std::sqrt(2.0));
    D = std::max({D, std::abs(F - static_cast<double>(i) / dn), std::abs(F - static_cast<double>(i + 1) / dn)});
  }
  EXPECT_LT(D, 1.63 / std::sqrt(dn)) << "Kolmogorov-Smirnov distance";
}

TEST(Control, PhotoemissionPlantDeliversTheCommandedRate) {
  auto model = two_led_model();
  const PhotoemissionPlant plant(model, 1.0, 1000e-9, Environment{});
  EXPECT_GT(plant.rho_pos_mV_per_s(), 0);
  EXPECT_GT(plant.rho_neg_mV_per_s(), 0);
  for (double u : {0.5, -0.5}) {
    const ControllerConfig k = controller(ConstantParams{u});
    const auto r = simulate(plant, config(2.0, 1e-3, 1e-3, 1e-3), {k});
    EXPECT_NEAR(r.series[0].vtm_mV.back() / 2.0, u, 1e-4 * std::abs(u));
    // At a sample the delivered photocurrent equals the emission model at that LED power.
    const Actuation a = plant.actuate(0, u, 0.0);
    const int src_index = a.mode == 0 ? 0 : 1;
    (void)src_index;
    EXPECT_NEAR(plant.actuator_rate(plant.time_terms(0), 0.0, a), u, 1e-12);
  }
  // The plant's step linearises the photocurrent in V over one step (RK4 on r0 + s0 (x - v)):
  // against a reference integration of the exact rate (RK4 at h / 100, the same held LED power),
  // the local error is the dropped curvature term, |f''| f^2 h^3 / 6 a step, so over N steps the
  // trajectories agree to N max|f''| max|f|^2 h^3 / 6 (f'' by central differences of the exact rate).
  {
    const double u = 0.5, Tc = 1.0, h = 0.1, T = 1500;
    const ControllerConfig k = controller(ConstantParams{u});
    const auto r = simulate(plant, config(T, h, Tc, Tc), {k});
    const PlantNoise quiet{};
    double v = 0, bound_rate = 0, fmax = 0, worst = 0;
    for (std::size_t i = 0; i + 1 < r.t_s.size(); ++i) {
      const double t = static_cast<double>(i) * Tc;
      worst = std::max(worst, std::abs(r.series[0].vtm_mV[i] - v));
      const Actuation a = plant.actuate(t, u, v);
      const int sub = 100 * static_cast<int>(std::lround(Tc / h));
      const double hh = Tc / sub;
      auto f = [&](double x) { return plant.derivative(plant.time_terms(t), x, a, quiet); };
      const double d2 = (f(v + 1.0) - 2 * f(v) + f(v - 1.0)) / 1.0;  // per mV^2, over +-1 mV
      bound_rate = std::max(bound_rate, std::abs(d2));
      fmax = std::max(fmax, std::abs(f(v)));
      for (int j = 0; j < sub; ++j) {
        const double k1 = f(v), k2 = f(v + 0.5 * hh * k1), k3 = f(v + 0.5 * hh * k2), k4 = f(v + hh * k3);
        v += hh / 6 * (k1 + 2 * k2 + 2 * k3 + k4);
      }
    }
    ASSERT_GT(r.series[0].vtm_mV.back(), 500.0);  // the rate changes along the way (V_TM up to 0.75 V)
    const double steps = T / h;
    EXPECT_LT(worst, 2 * steps * bound_rate * fmax * fmax * h * h * h / 6 + 1e-9) << "curvature " << bound_rate;
  }
  // Saturation: asking for more than the LED can give delivers its maximum.
  const Actuation big = plant.actuate(0, 1e6, 0.0);
  EXPECT_DOUBLE_EQ(big.power_W, 1000e-9);
}

// The photoemission plant's per-mode tables (cubic Hermite on exact values and slopes every
// 0.25 mV over +-5 V) against the model itself: the rate to 1e-10 of the mode's largest rate, the
// slopes to 1e-6 of their largest (measured: 3e-12, 6e-8); a closed loop on the tabulated plant against the one calling
// the model at every step.
TEST(Control, PhotoemissionPlantTablesMatchTheModel) {
  AbsorptionTable t;
  t.wavelength_bins_nm = {246, 250, 254};
  t.surfaces = {{"tm", Body::test_mass, Electrode::ground, 0.0127},
                {"zb", Body::housing, Electrode::bias_pos, 2e-4},
                {"zn", Body::housing, Electrode::bias_neg, 2e-4},
                {"inj", Body::housing, Electrode::injection, 3e-4}};
  t.pairs = {{"zb", 2e-4, 2e-4, 3.5e-3}, {"zn", 2e-4, 2e-4, 3.5e-3}, {"inj", 3e-4, 3e-4, 2.9e-3}};
  auto src = [](const std::string& name, double tm, double h) {
    SourceAbsorption s;
    s.name = name;
    s.center_nm = 250;
    for (const char* p : {"zb", "zn", "inj"}) s.pairs.push_back({p, tm, h, 0, 0, {0.3 * tm, 0.5 * tm, 0.2 * tm}, {0.3 * h, 0.5 * h, 0.2 * h}});
    return s;
  };
  t.sources = {src("led_tm", 0.3, 0.05), src("led_eh", 0.05, 0.4)};
  for (bool cosine : {false, true}) {
    emission::EmissionConfig ec;
    ec.tm_coupling = emission::TmCoupling::none;
    ec.tm_capacitance_F = 34.2e-12;
    ec.injection_amplitude_V = 5.0;
    if (cosine) ec.test_mass.angular_distribution = ec.housing.angular_distribution = emission::AngularDistribution::cosine;
    auto model = std::make_shared<const emission::PhotoemissionModel>(t, ec);
    const PhotoemissionPlant tab(model, 1.0, 1000e-9, Environment{}), exact(model, 1.0, 1000e-9, Environment{}, false);
    for (int mode : {0, 1}) {
      double rmax = 0, smax = 0, bmax = 0, er = 0, es = 0, eb = 0;
      for (int i = 0; i <= 200000; ++i) {
        const double v = -4.99 + 9.98 * i / 200000.0 + 1e-7 * std::sin(i);  // off the nodes
        const auto a = tab.mode_rate_per_W(mode, v, true), b = exact.mode_rate_per_W(mode, v, true);
        rmax = std::max(rmax, std::abs(b.rate));
        smax = std::max(smax, std::abs(b.slope));
        bmax = std::max(bmax, std::abs(b.bias_slope));
        er = std::max(er, std::abs(a.rate - b.rate));
        es = std::max(es, std::abs(a.slope - b.slope));
        eb = std::max(eb, std::abs(a.bias_slope - b.bias_slope));
      }
      EXPECT_LT(er, 1e-10 * rmax) << "mode " << mode << " cosine " << cosine;
      std::printf("mode %d cosine %d: rate %.2g, slope %.2g, bias slope %.2g of their largest\n", mode, cosine, er / rmax, es / smax, eb / bmax);
      EXPECT_LT(es, 1e-6 * smax) << "mode " << mode << " cosine " << cosine;
      EXPECT_LT(eb, 1e-6 * bmax) << "mode " << mode << " cosine " << cosine;
      // Outside the tables: the model itself.
      EXPECT_EQ(tab.mode_rate_per_W(mode, 6.0, true).rate, exact.mode_rate_per_W(mode, 6.0, true).rate);
    }
    SimulationConfig sc = config(200.0, 1e-3, 1e-3, 1.0);
    sc.reference.levels_mV = {-14.0, -12.0, -10.0};
    sc.reference.hold_s = 50.0;
    sc.reference.repeat = 2;
    const std::vector<ControllerConfig> ks = {controller(PidParams{1.0, 0.04}), controller(SmcParams{sliding(10.0, 2.0)})};
    const auto ra = simulate(tab, sc, ks), rb = simulate(exact, sc, ks);
    for (std::size_t c = 0; c < ks.size(); ++c)
      for (std::size_t i = 0; i < ra.series[c].vtm_mV.size(); ++i)
        ASSERT_NEAR(ra.series[c].vtm_mV[i], rb.series[c].vtm_mV[i], 1e-6) << "controller " << c << " sample " << i;
  }
}

TEST(Control, RejectsBadConfigurations) {
  const LinearPlant plant(0, 0.2, 34.2e-12, 0, Environment{});
  SimulationConfig c = config(1);
  c.control_period_s = 0.5e-3;
  EXPECT_THROW(simulate(plant, c, {controller(PidParams{})}), InputError);
  c = config(1);
  c.reference.levels_mV.clear();
  EXPECT_THROW(simulate(plant, c, {controller(PidParams{})}), InputError);
  // Invalid parameters are refused by the controller, naming the parameter.
  auto refused = [&](const ControllerConfig& k, const std::string& name) {
    try {
      (void)simulate(plant, config(1), {k});
      ADD_FAILURE() << "accepted " << name;
    } catch (const InputError& e) {
      EXPECT_NE(std::string(e.what()).find(name), std::string::npos) << e.what();
    }
  };
  refused(controller(PidParams{-1.0}), "kp_per_s");
  refused(controller(DosmcParams{sliding(1, 1), AssumedModel{0, 1}, -5.0}), "K1_per_s2");
  refused(controller(DosmcParams{sliding(1, 1), AssumedModel{60, 1}, 1e4, 50}), "K2_per_s");
  refused(controller(DosmcParams{sliding(1, 1), AssumedModel{0, 0}}), "model_B");
  refused(controller(DosmcParams{sliding(1, 1), AssumedModel{0, 1}, 1e4, 1e9}), "observer gains");  // T K2 = 1e6
  SlidingLaw tanh_without_layer = sliding(1, 1);
  tanh_without_layer.switching = Switching::tanh;
  refused(controller(SmcParams{tanh_without_layer}), "boundary_mV");
  ControllerConfig no_authority = controller(SmcParams{sliding(1, 1)});
  no_authority.u_max_mV_per_s = 0;
  refused(no_authority, "u_max_mV_per_s");
}

TEST(Control, SchedulesReferenceAndStairs) {
  Schedule tab;
  tab.kind = Schedule::Kind::table;
  tab.t_s = {0, 10, 20};
  tab.value = {1.0, 0.5, 0.25};
  EXPECT_DOUBLE_EQ(tab(-1), 1.0);
  EXPECT_DOUBLE_EQ(tab(5), 0.75);
  EXPECT_DOUBLE_EQ(tab(15), 0.375);
  EXPECT_DOUBLE_EQ(tab(30), 0.25);
  Schedule ex;
  ex.kind = Schedule::Kind::exponential;
  ex.final_fraction = 0.3;
  ex.tau_s = 3000;
  EXPECT_DOUBLE_EQ(ex(0), 1.0);
  EXPECT_NEAR(ex(3000), 0.3 + 0.7 * std::exp(-1.0), 1e-15);
  Reference r;
  r.levels_mV = {-14, -12, -10};
  r.hold_s = 500;
  r.repeat = 2;
  EXPECT_EQ(r(0), -14);
  EXPECT_EQ(r(700), -12);
  EXPECT_EQ(r(1600), -14);
  EXPECT_EQ(r(5000), -10);  // after the end: the last level
  const Stairs st{{20, 200, 3200}, 1500};
  EXPECT_EQ(st(0), 20);
  EXPECT_EQ(st(1500), 200);
  EXPECT_EQ(st(99999), 3200);
}

TEST(Control, AffineRk4StepIsTheFourStageRk4) {
  // The linear plant's step as V' = P V + G_u u + G_0 against the generic four-stage RK4 of
  // Plant (dV/dt evaluated at each stage), with a V-dependent charging term and both noises.
  Environment env;
  env.charging_slope_e_per_s_per_V = -35;
  env.disturbance_mV_per_s = {0.05, 0.01, 100};
  env.charging_e_per_s = {{20, 80000}, 0.5};
  const LinearPlant plant(3.13e-7 + 2.0, 0.2, 34.2e-12, 0.7, env);  // a large A makes z = h alpha matter
  for (double h : {1e-3, 0.1, 0.4}) {
    const TimeTerms t0{1.0, 0.3}, th{0.9, -0.2}, t1{0.8, 0.5};
    const PlantNoise n{1234.0, 2e-6};
    AffineStep s;
    ASSERT_TRUE(plant.affine_rk4(t0, th, t1, h, n, s));
    for (double v : {-14.0, 0.0, 3.0})
      for (double u : {-2.0, 0.0, 5.0}) {
        Actuation a;
        a.u_mV_per_s = u;
        const double generic = plant.Plant::rk4_step(t0, th, t1, v, h, a, n);
        EXPECT_NEAR(s.apply(v, u), generic, 1e-13 * (1 + std::abs(generic))) << h << " " << v << " " << u;
      }
  }
}

TEST(Control, ScheduleFillAndTimeTermsGridMatchPointEvaluation) {
  Schedule ex;
  ex.kind = Schedule::Kind::exponential;
  ex.final_fraction = 0.3;
  ex.tau_s = 3000;
  Schedule tab;
  tab.kind = Schedule::Kind::table;
  tab.t_s = {0, 10, 20};
  tab.value = {1.0, 0.5, 0.25};
  const std::size_t n = 1025;
  std::vector<double> a(n), b(n);
  ex.fill(4000.0, 5e-4, n, a.data());
  tab.fill(9.9, 0.0005, n, b.data());
  for (std::size_t j = 0; j < n; ++j) {
    const double t = 4000.0 + static_cast<double>(j) * 5e-4;
    EXPECT_NEAR(a[j], ex(t), 1e-13);  // n multiplications: at most ~n ulp
    EXPECT_EQ(b[j], tab(9.9 + static_cast<double>(j) * 0.0005));
  }
  Environment env;
  env.uv_power = ex;
  env.quantum_yield = tab;
  env.charging_e_per_s = {{20, 200}, 4000.1};
  env.disturbance_mV_per_s = {0.05, 0.01, 100};
  const LinearPlant plant(3.13e-7, 0.2, 34.2e-12, 1.0, env);
  std::vector<TimeTerms> g(n);
  plant.time_terms_grid(4000.0, 5e-4, n, g.data());
  for (std::size_t j = 0; j < n; j += 7) {
    const TimeTerms p = plant.time_terms(4000.0 + static_cast<double>(j) * 5e-4);
    EXPECT_NEAR(g[j].actuator_scale, p.actuator_scale, 1e-13);
    EXPECT_NEAR(g[j].environment_mV_per_s, p.environment_mV_per_s, 1e-13);
  }
}

TEST(Control, StairsFillIsThePointwiseValueAndLeftLimitOnEveryRange) {
  // fill() writes one value when both ends of the range sit on one stair: check it against the
  // pointwise values on ranges inside a stair, across boundaries, ending exactly on a boundary
  // (where the left limit differs), before the first and beyond the last stair.
  const Stairs st{{20, 200, 3200, 16000}, 1500};
  const double starts[] = {-3.0, 0.0, 1000.0, 1499.488, 1499.5, 2999.744, 4000.0, 4499.744, 5999.0, 9000.0};
  for (double t0 : starts)
    for (double dt : {5e-4, 1e-3, 0.25})
      for (std::size_t n : {std::size_t{1}, std::size_t{513}, std::size_t{1025}}) {
        std::vector<double> v(n), l(n);
        st.fill(t0, dt, n, false, v.data());
        st.fill(t0, dt, n, true, l.data());
        for (std::size_t j = 0; j < n; ++j) {
          const double t = t0 + static_cast<double>(j) * dt;
          ASSERT_EQ(v[j], st(t)) << t0 << " " << dt << " " << j;
          ASSERT_EQ(l[j], st.left(t)) << t0 << " " << dt << " " << j;
        }
      }
  // The grid's left limits, with and without a sinusoidal disturbance.
  for (double amplitude : {0.0, 0.01}) {
    Environment env;
    env.charging_e_per_s = st;
    env.disturbance_mV_per_s = {0.05, amplitude, 100};
    const LinearPlant plant(3.13e-7, 0.2, 34.2e-12, 1.0, env);
    std::vector<TimeTerms> g(1025);
    plant.time_terms_grid(1499.744, 5e-4, g.size(), g.data());
    for (std::size_t j = 0; j < g.size(); ++j) {
      const TimeTerms p = plant.time_terms(1499.744 + static_cast<double>(j) * 5e-4);
      ASSERT_EQ(g[j].environment_mV_per_s, p.environment_mV_per_s) << j;
      ASSERT_EQ(g[j].environment_left_mV_per_s, p.environment_left_mV_per_s) << j;
    }
  }
}

TEST(Control, MracFollowsItsReferenceModelAndAdaptsAwayAMismatch) {
  // Matched model, no adaptation: u = (am / B)(r - y) held over each period makes
  // V_{k+1} = r + (V_k - r)(1 - am Tc) on dV/dt = B u exactly.
  const double am = 0.5, B = 0.2, Tc = 1e-3, r = -12.0;
  MracParams mp{AssumedModel{0, B}, am};
  ControllerConfig m = controller(mp);
  SimulationConfig c = config(20, Tc, Tc, 0.1);
  c.reference.levels_mV = {r};
  {
    const LinearPlant plant(0, B, 34.2e-12, 0, Environment{});
    const auto res = simulate(plant, c, {m});
    for (std::size_t i = 0; i < res.t_s.size(); i += 10) {
      const double k = std::round(res.t_s[i] / Tc);
      EXPECT_NEAR(res.series[0].vtm_mV[i], r - r * std::pow(1 - am * Tc, k), 1e-9) << res.t_s[i];
    }
  }
  // The plant's gain is half the model's and a constant disturbance f pushes: without adaptation
  // the loop settles where A V + B_true (theta_v V + theta_r r) + f = 0, i.e. V = r + f / (am B_true / B).
  Environment env;
  const double f = 0.05;
  env.disturbance_mV_per_s.bias = f;
  const LinearPlant weak(0, 0.5 * B, 34.2e-12, 0, env);
  SimulationConfig lc = config(400, Tc, Tc, 1.0);
  lc.reference.levels_mV = {r};
  const auto fixed = simulate(weak, lc, {m});
  EXPECT_NEAR(fixed.series[0].vtm_mV.back(), r + f / (0.5 * am), 1e-6);
  EXPECT_NEAR(fixed.metrics[0].steady_error_max_mV, f / (0.5 * am), 1e-6);
  // With adaptation of every parameter (gamma_f B ~ am^2 / 4: a critically damped bias loop)
  // the error goes to zero; theta_v and theta_r then share the offset with theta_f, so -B theta_f
  // alone is not the disturbance.
  mp.gamma_f_per_s2 = 0.6;
  mp.gamma_v_per_mV2_s2 = mp.gamma_r_per_mV2_s2 = 1e-3;
  m.law = mp;
  const auto adapted = simulate(weak, lc, {m});
  EXPECT_LT(adapted.metrics[0].steady_error_max_mV, 1e-4);
  EXPECT_LT(adapted.metrics[0].steady_error_max_mV, 1e-3 * fixed.metrics[0].steady_error_max_mV);
  // Adapting theta_f alone (theta_v, theta_r at their matching values): at V = r the control is
  // u = theta_f = -f / B_true, so -B_model theta_f converges to the lumped disturbance the model
  // sees, dV/dt - B_model u = B_model f / B_true = 2 f.
  mp.gamma_v_per_mV2_s2 = mp.gamma_r_per_mV2_s2 = 0;
  m.law = mp;
  const auto bias_only = simulate(weak, lc, {m});
  EXPECT_LT(bias_only.metrics[0].steady_error_max_mV, 1e-4);
  EXPECT_NEAR(bias_only.series[0].fhat_mV_per_s.back(), 2 * f, 1e-3 * 2 * f);
  EXPECT_LT(bias_only.metrics[0].observer_error_rms_mV_per_s, 1e-2 * 2 * f);
  // Bad gains are refused.
  mp.am_per_s = 0;
  m.law = mp;
  EXPECT_THROW(Controller(m, Tc), InputError);
  mp.am_per_s = am;
  mp.gamma_f_per_s2 = -1;
  m.law = mp;
  EXPECT_THROW(Controller(m, Tc), InputError);
}

TEST(Control, ADivergingLoopIsStoppedAndFlaggedWhileTheOthersRunOn) {
  // dV/dt = B u with u = 2e5 mV/s: |V| passes the 1e6 mV limit at t = 1e6 / (B u) = 5 s.
  const LinearPlant plant(0, 1.0, 34.2e-12, 0, Environment{});
  ControllerConfig runaway = controller(ConstantParams{2e5});
  runaway.name = "runaway";
  const ControllerConfig pid = controller(PidParams{1, 0.04});
  SimulationConfig c = config(20, 1e-3, 1e-3, 0.5);
  c.reference.levels_mV = {-1.0};
  const auto r = simulate(plant, c, {runaway, pid});
  const auto& m = r.metrics[0];
  ASSERT_TRUE(m.diverged());
  EXPECT_NEAR(m.diverged_at_s, 5.0, 2e-3);
  EXPECT_TRUE(std::isnan(m.steady_error_max_mV));
  EXPECT_TRUE(std::isnan(m.iae_mV_s));
  for (std::size_t i = 0; i < r.t_s.size(); ++i) {
    if (r.t_s[i] < 5.0 - 1e-9) EXPECT_NEAR(r.series[0].vtm_mV[i], 2e5 * r.t_s[i], 1e-6 * (1 + 2e5 * r.t_s[i]));
    if (r.t_s[i] > 5.0 + 1e-3) EXPECT_TRUE(std::isnan(r.series[0].vtm_mV[i])) << r.t_s[i];
  }
  EXPECT_EQ(r.series[0].vtm_mV.size(), r.t_s.size());
  EXPECT_FALSE(r.metrics[1].diverged());
  EXPECT_LT(r.metrics[1].steady_error_max_mV, 0.05);
}

TEST(Control, RiseTimeAndOvershootMatchTheAnalyticStepResponses) {
  // dV/dt = B u. P control: V = r (1 - exp(-B kp t)), 10-90 % rise ln(9) / (B kp), no overshoot.
  const double B = 0.5;
  const LinearPlant plant(0, B, 34.2e-12, 0, Environment{});
  SimulationConfig c = config(60, 1e-3, 1e-3, 1.0);
  c.reference.levels_mV = {-2.0, 2.0};
  c.reference.hold_s = 30;
  const PidParams pp{2};
  const ControllerConfig p = controller(pp);
  // PI: closed loop (B kp s + B ki) / (s^2 + B kp s + B ki) = (2 zeta w s + w^2) / (s^2 + 2 zeta w s + w^2),
  // step response y = 1 - exp(-zeta w t) (cos wd t - zeta w / wd sin wd t).
  const PidParams pip{1.2, 2.0};
  ControllerConfig pi = controller(pip);
  pi.name = "pi";
  const auto r = simulate(plant, c, {p, pi});
  const double rise_p = std::log(9.0) / (B * pp.kp_per_s);
  EXPECT_NEAR(r.metrics[0].rise_time_s, rise_p, 2e-3);
  EXPECT_NEAR(r.metrics[0].overshoot_max_percent, 0.0, 1e-9);
  const double w = std::sqrt(B * pip.ki_per_s2), zeta = B * pip.kp_per_s / (2 * w), wd = w * std::sqrt(1 - zeta * zeta);
  double peak = 0, t10 = -1, t90 = -1;
  for (double t = 0; t < 30; t += 1e-4) {
    const double y = 1 - std::exp(-zeta * w * t) * (std::cos(wd * t) - zeta * w / wd * std::sin(wd * t));
    peak = std::max(peak, y);
    if (t10 < 0 && y >= 0.1) t10 = t;
    if (t90 < 0 && y >= 0.9) t90 = t;
  }
  // Both steps (0 -> -2 and -2 -> +2 mV) are the same normalised response (the integrator
  // starts each hold at rest up to exp(-zeta w 30 s) ~ 1e-6).
  EXPECT_NEAR(r.metrics[1].overshoot_percent, 100 * (peak - 1), 0.05);
  EXPECT_NEAR(r.metrics[1].overshoot_max_percent, 100 * (peak - 1), 0.05);
  EXPECT_NEAR(r.metrics[1].rise_time_s, t90 - t10, 3e-3);
}

// The sampled PI loop against its exact discrete-time solution (zero-order hold, what Octave's
// c2d would give): between samples u is held, so V(t + Tc) = e^(A Tc) V + (e^(A Tc) - 1) / A
// (B u + f); the controller takes e_k = r_k - V_k, I_k = I_(k-1) + e_k Tc (the integral includes
// the current error) and u_k = kp e_k + ki I_k. A stable plant (A = -0.01 1/s) so that the
// exponential matters; the RK4 steps (10 per sample) are exact to (A h)^5 ~ 1e-20.
TEST(Control, PiLoopMatchesTheExactZeroOrderHoldRecursion) {
  const double A = -0.01, B = 0.2, f = 0.05, kp = 0.8, ki = 0.03, Tc = 0.1, h = 0.01;
  Environment env;
  env.disturbance_mV_per_s.bias = f;
  const LinearPlant plant(A, B, 34.2e-12, 0, env);
  SimulationConfig c = config(400, h, Tc, Tc);
  c.reference.levels_mV = {-14.0, -12.0, -10.0};
  c.reference.hold_s = 50;
  c.reference.repeat = 3;
  c.reference.initial_mV = 1.0;
  const ControllerConfig p = controller(PidParams{kp, ki});
  const auto r = simulate(plant, c, {p});
  const double Phi = std::exp(A * Tc), Gam = std::expm1(A * Tc) / A;
  double V = 1.0, I = 0;
  double worst = 0;
  const std::size_t n = r.t_s.size();
  ASSERT_GT(n, 3000u);
  for (std::size_t k = 0; k + 1 < n; ++k) {
    ASSERT_NEAR(r.t_s[k], static_cast<double>(k) * Tc, 1e-9);
    worst = std::max(worst, std::abs(r.series[0].vtm_mV[k] - V));
    const double t = static_cast<double>(k) * Tc;
    // The reference of the hold the sample falls in (the first sample of a hold takes the new level).
    const long idx = static_cast<long>(std::floor(t / 50 + 1e-9));
    const double ref = t < 450 ? c.reference.levels_mV[static_cast<std::size_t>(idx) % 3] : -10.0;
    const double e = ref - V;
    I += e * Tc;
    const double u = kp * e + ki * I;
    EXPECT_NEAR(r.series[0].u_mV_per_s[k], u, 1e-9 * (1 + std::abs(u))) << t;
    V = Phi * V + Gam * (B * u + f);
  }
  EXPECT_LT(worst, 1e-9);
}

// A charging stair that starts on a step boundary does not leak into the step before it: the
// RK4 step takes the left limit at its end point. With A = 0 and no control, V(t) is the
// integral of the charging: 0 up to the stair at 1 s, then k (t - 1) (k = e / C in mV/s per e/s).
// Evaluating the stair at the end point's right value would add h/6 of the new rate (here
// 1.6e-3 mV) to V(1 s).
TEST(Control, AChargingStairOnAStepBoundaryDoesNotLeakIntoThePreviousStep) {
  Environment env;
  env.charging_e_per_s.values = {0.0, 1000.0};
  env.charging_e_per_s.stair_s = 1.0;
  const double C = 34.2e-12, k = 1.602176634e-19 / C * 1e3;
  const LinearPlant plant(0, 1.0, C, 0, env);
  const ControllerConfig u = controller(ConstantParams{0});
  const auto r = simulate(plant, config(3, 0.1, 0.1, 0.1), {u});
  for (std::size_t i = 0; i < r.t_s.size(); ++i) {
    const double t = r.t_s[i];
    const double exact = t <= 1.0 + 1e-12 ? 0.0 : k * 1000.0 * (t - 1.0);
    EXPECT_NEAR(r.series[0].vtm_mV[i], exact, 1e-12 + 1e-12 * std::abs(exact)) << t;
  }
  Stairs s;
  s.values = {1.0, 2.0};
  s.stair_s = 1500.0;
  EXPECT_EQ(s(1500.0), 2.0);
  EXPECT_EQ(s.left(1500.0), 1.0);
  EXPECT_EQ(s.left(1500.0 + 1e-3), 2.0);
  EXPECT_EQ(s.left(1499.0), 1.0);
}

// Seed eq. 30: rho+ for e > 0, rho- for e < 0; the three switching functions; the boundary layer.
TEST(Control, SmcLawWithAsymmetricRhoAndEverySwitchingFunction) {
  SmcParams sp{sliding(0.05, 0)};
  sp.law.rho_pos_mV_per_s = 0.4;
  sp.law.rho_neg_mV_per_s = 0.1;
  ControllerConfig c = controller(sp);
  auto u = [&](double e) {  // r = e, y = 0; the SMC has no state
    c.law = sp;
    const Controller k(c, 1e-3);
    ControllerState x = k.initial_state();
    return k.update(x, e, 0.0);
  };
  EXPECT_DOUBLE_EQ(u(2.0), 0.05 * 2.0 + 0.4);
  EXPECT_DOUBLE_EQ(u(-2.0), -0.05 * 2.0 - 0.1);
  EXPECT_DOUBLE_EQ(u(0.0), 0.0);
  sp.law.switching = Switching::tanh;
  sp.law.boundary_mV = 0.5;
  EXPECT_DOUBLE_EQ(u(0.2), 0.05 * 0.2 + 0.4 * std::tanh(0.2 / 0.5));
  EXPECT_DOUBLE_EQ(u(-0.2), -0.05 * 0.2 - 0.1 * std::tanh(0.2 / 0.5));
  sp.law.switching = Switching::saturation;
  EXPECT_DOUBLE_EQ(u(0.2), 0.05 * 0.2 + 0.4 * 0.4);   // inside the layer: linear
  EXPECT_DOUBLE_EQ(u(-3.0), -0.05 * 3.0 - 0.1);       // outside: the sign
  c.u_max_mV_per_s = 0.2;
  EXPECT_DOUBLE_EQ(u(-30.0), -0.2);                    // clipped
}

// Super-twisting on dV/dt = B u + f (f unknown, constant): u = kp e + k1 sqrt|e| sgn e + w,
// dw/dt = k2 sgn e. On the sliding set the integral term must cancel the disturbance, so w
// converges to -f / B and the error to zero (to within the chattering of one sampled step).
// With k2 > |f| / B and k1 large enough the loop converges (Levant's conditions).
TEST(Control, SuperTwistingCancelsAConstantDisturbanceWithItsIntegralTerm) {
  Environment env;
  env.disturbance_mV_per_s.bias = 0.05;
  const double B = 0.2;
  const LinearPlant plant(0, B, 34.2e-12, 0, env);
  SuperTwistingParams sp{0.0, 2.0, 1.0};  // k2 > |f| / B = 0.25
  ControllerConfig st = controller(sp);
  SimulationConfig c = config(200, 1e-3, 1e-3, 1.0);
  c.reference.levels_mV = {-1.0};
  const auto r = simulate(plant, c, {st});
  // The mean control in the steady half cancels the disturbance: B <u> = -f.
  double su = 0;
  int n = 0;
  for (std::size_t i = r.t_s.size() / 2; i < r.t_s.size(); ++i, ++n) su += r.series[0].u_mV_per_s[i];
  EXPECT_NEAR(B * su / n, -0.05, 0.05 * 0.05);
  EXPECT_LT(r.metrics[0].steady_error_max_mV, 1e-3);
  // Without the integral term (k2 = 0) the disturbance is rejected only by the sqrt term, at an
  // offset where k1 sqrt|e| B = f: e = (f / (B k1))^2.
  sp.k2_mV_per_s2 = 0;
  st.law = sp;
  const auto r0 = simulate(plant, c, {st});
  EXPECT_NEAR(std::abs(r0.series[0].error_mV.back()), std::pow(0.05 / (B * 2.0), 2), 1e-3 * std::pow(0.05 / (B * 2.0), 2));
}

// Anti-windup of the DOSMC observer: it is driven by the input the actuator delivered. With the
// exact model the estimation errors (e_v = V - V^, e_f = f - f^) then obey
//   de_v/dt = (A - K2) e_v + e_f,  de_f/dt = df/dt - K1 e_v,
// whatever the saturation: for a constant f, f^ follows the unsaturated step response
// f (1 - exp(-zeta w t)(cos + ...)), w = sqrt(K1), zeta = K2 / (2 w), so |f^| <= f (1 + exp(-zeta pi
// / sqrt(1 - zeta^2))) = 1.444 f for K1 = 1e4, K2 = 50. Fed the command instead, the observer
// would read the undelivered part B (u - u_delivered) as disturbance and f^ would wind up by it.
TEST(Control, DosmcObserverDoesNotWindUpWhileTheActuatorSaturates) {
  Environment env;
  const double f = 0.1, B = 1.0, cap = 0.5;
  env.disturbance_mV_per_s.bias = f;
  env.u_max_mV_per_s = cap;  // the actuator delivers at most 0.5 mV/s
  const LinearPlant plant(0, B, 34.2e-12, 0, env);
  // rho = 0.2 < cap - f: once there, the sliding mode's chattering stays within the cap.
  const ControllerConfig d = controller(DosmcParams{sliding(10, 0.2), AssumedModel{0, B}});
  SimulationConfig c = config(100, 1e-3, 1e-3, 0.01);
  c.reference.levels_mV = {-10.0};  // 10 mV at (cap - f) = 0.4 mV/s: 25 s at the cap
  const auto r = simulate(plant, c, {d});
  const auto& fh = r.series[0].fhat_mV_per_s;
  double worst = 0;
  for (double v : fh) worst = std::max(worst, std::abs(v));
  const double w = std::sqrt(1e4), zeta = 50 / (2 * w);
  EXPECT_LT(worst, f * (1 + std::exp(-zeta * std::numbers::pi / std::sqrt(1 - zeta * zeta))) * 1.02);
  // At the end, the sampled observer's ripple from the sign chattering (as in the unsaturated case).
  EXPECT_NEAR(fh.back(), f, 1e-2 * f);
  // The saturated fraction: about 25 s of the 100 s at the cap (the step at 0.4 mV/s net).
  EXPECT_NEAR(r.metrics[0].saturated_fraction, 0.25, 0.02);
  EXPECT_LT(r.metrics[0].steady_error_max_mV, 1e-2);
}

namespace {
/// Every number of two runs' results the same bit for bit (NaN equal to NaN).
bool same_bits(double a, double b) { return std::memcmp(&a, &b, sizeof a) == 0; }
void expect_same_run(const SimulationResult& a, const SimulationResult& b, const std::string& what) {
  ASSERT_EQ(a.series.size(), b.series.size()) << what;
  ASSERT_EQ(a.t_s.size(), b.t_s.size()) << what;
  for (std::size_t q = 0; q < a.series.size(); ++q) {
    const auto &x = a.series[q], &y = b.series[q];
    const std::vector<double>* cols[2][4] = {{&x.vtm_mV, &x.u_mV_per_s, &x.error_mV, &x.fhat_mV_per_s},
                                             {&y.vtm_mV, &y.u_mV_per_s, &y.error_mV, &y.fhat_mV_per_s}};
    for (int k = 0; k < 4; ++k) {
      ASSERT_EQ(cols[0][k]->size(), cols[1][k]->size()) << what << " controller " << q << " column " << k;
      std::size_t differ = 0;
      for (std::size_t i = 0; i < cols[0][k]->size(); ++i) differ += !same_bits((*cols[0][k])[i], (*cols[1][k])[i]);
      EXPECT_EQ(differ, 0u) << what << " controller " << q << " column " << k;
    }
    const ControllerMetrics &m = a.metrics[q], &n = b.metrics[q];
    const double mv[] = {m.steady_error_max_mV, m.steady_error_rms_mV, m.steady_error_mean_mV, m.settling_time_s, m.rise_time_s,
                         m.overshoot_percent, m.overshoot_max_percent, m.iae_mV_s, m.ise_mV2_s, m.control_effort_mV,
                         m.switches_per_s, m.saturated_fraction, m.observer_error_rms_mV_per_s, m.diverged_at_s};
    const double nv[] = {n.steady_error_max_mV, n.steady_error_rms_mV, n.steady_error_mean_mV, n.settling_time_s, n.rise_time_s,
                         n.overshoot_percent, n.overshoot_max_percent, n.iae_mV_s, n.ise_mV2_s, n.control_effort_mV,
                         n.switches_per_s, n.saturated_fraction, n.observer_error_rms_mV_per_s, n.diverged_at_s};
    for (std::size_t k = 0; k < std::size(mv); ++k) EXPECT_TRUE(same_bits(mv[k], nv[k])) << what << " controller " << q << " metric " << k << ": " << mv[k] << " vs " << nv[k];
    EXPECT_EQ(m.steps, n.steps);
    EXPECT_EQ(m.settled_steps, n.settled_steps);
    EXPECT_EQ(m.name, n.name);
  }
}
/// Every law of the library, with the paper's noise, on a stepped reference: the lane paths'
/// arithmetic meets every branch (clipping, anti-windup, adaptation pauses, switching laws).
std::vector<ControllerConfig> every_law() {
  std::vector<ControllerConfig> ks;
  PidParams pid{1.0, 0.04, 0.5, 0.01};
  ks.push_back(controller(pid));
  ks.back().u_max_mV_per_s = 1.5;  // the anti-windup's branch
  for (Switching sw : {Switching::sign, Switching::saturation, Switching::tanh}) {
    SlidingLaw s = sliding(10, 2);
    s.rho_neg_mV_per_s = 1.5;
    s.switching = sw;
    s.boundary_mV = sw == Switching::sign ? 0.0 : 0.05;
    ks.push_back(controller(SmcParams{s}));
    ks.back().name += std::to_string(static_cast<int>(sw));
  }
  DosmcParams d;
  d.law = sliding(10, 2);
  d.model = {3.13e-7, 0.2};
  ks.push_back(controller(d));
  ks.push_back(controller(SuperTwistingParams{5, 0.5, 0.2}));
  MracParams m;
  m.model = {3.13e-7, 0.2};
  m.gamma_v_per_mV2_s2 = 1e-3;
  m.gamma_r_per_mV2_s2 = 1e-3;
  m.gamma_f_per_s2 = 1e-2;
  m.leakage_per_s = 1e-4;
  ks.push_back(controller(m));
  ks.back().u_max_mV_per_s = 2.0;  // the adaptation's pause while clipped
  ks.push_back(controller(ConstantParams{0.01}));
  return ks;
}
/// simulate_lanes on both instruction sets (AVX2 where this CPU has it, and SSE2) against one
/// scalar run per seed.
void expect_lanes_equal_scalar_runs(const Plant& plant, const SimulationConfig& c, const std::vector<ControllerConfig>& ks,
                                    const std::vector<uint64_t>& seeds, const std::string& what) {
  for (LaneInstructions isa : {LaneInstructions::automatic, LaneInstructions::sse2}) {
    const std::vector<SimulationResult> lanes = simulate_lanes(plant, c, ks, seeds, nullptr, isa);
    ASSERT_EQ(lanes.size(), seeds.size());
    for (std::size_t i = 0; i < seeds.size(); ++i) {
      SimulationConfig ci = c;
      ci.seed = seeds[i];
      expect_same_run(lanes[i], simulate(plant, ci, ks), what + ", seed " + std::to_string(seeds[i]) + " on " + lanes_instruction_set(isa));
    }
  }
}
SimulationConfig noisy_steps(double duration) {
  SimulationConfig c = config(duration, 1e-3, 2e-3, 0.1);
  c.reference.levels_mV = {-4.0, -2.0, 1.0};
  c.reference.hold_s = duration / 6;
  c.reference.repeat = 2;
  c.shot_noise_e_per_s_rtHz = 20;
  c.charge_noise_fC_rtHz = 1;
  c.voltage_noise_uV_rtHz = 30;
  return c;
}
}  // namespace

TEST(Control, EnsembleLanesEqualScalarRunsBitForBit) {
  // Linear plant: charging stairs, ageing and QY drift, a bounded actuator and a disturbance.
  Environment env;
  env.charging_e_per_s.values = {20, 3200, 80000};
  env.charging_e_per_s.stair_s = 40;
  env.uv_power = Schedule{Schedule::Kind::exponential, 0.3, 60, {}, {}};
  env.quantum_yield = Schedule{Schedule::Kind::exponential, 0.5, 80, {}, {}};
  env.disturbance_mV_per_s.amplitude = 0.05;
  env.disturbance_mV_per_s.period_s = 13;
  env.u_max_mV_per_s = 3;
  env.charging_slope_e_per_s_per_V = -35;
  const LinearPlant linear(3.13e-7, 0.2, 34.2e-12, 1.0, env);
  const SimulationConfig c = noisy_steps(120);
  const std::vector<ControllerConfig> ks = every_law();
  // Six seeds: a full group of four and a short one (its unused lanes repeat the last seed).
  const std::vector<uint64_t> seeds{1, 2, 3, 17, 123456789, 5};
  expect_lanes_equal_scalar_runs(linear, c, ks, seeds, "linear");
}

#pragma GCC diagnostic push
#pragma GCC diagnostic ignored "-Wpsabi"
TEST(Control, PhotoemissionPlantLanesEqualScalarCallsBitForBit) {
  // The photoemission plant's actuation, step and derivative for four realisations against the
  // scalar members, lane by lane and bit for bit, at potentials inside its mode tables, in the
  // cells that hold a corner of the rate (the model there), outside the tables and exactly at the
  // measured potential (the actuation's own lookup reused); commands of both signs, zero, tiny and
  // beyond the power cap; bias noise on some lanes and not on others.
  auto model = two_led_model();
  Environment env;
  env.charging_slope_e_per_s_per_V = -35;
  const PhotoemissionPlant tabulated(model, 1.0, 1000e-9, env), untabulated(model, 1.0, 1000e-9, env, false);
  std::vector<double> v_mV{0.0, -1e4, 8e3, 4999.9, -5000.0};
  for (int s = 0; s < model->source_count(); ++s)
    for (double b : {1.0, -1.0})
      for (double c : model->rate_corners_V(s, b))
        for (double d : {0.0, -1e-5, 2e-4, 3e-4}) v_mV.push_back((c + d) * 1e3);
  uint64_t state = 12345;
  auto uniform = [&state]() {  // a 64-bit LCG: reproducible points in [0, 1)
    state = state * 6364136223846793005ULL + 1442695040888963407ULL;
    return static_cast<double>(state >> 11) * 0x1.0p-53;
  };
  while (v_mV.size() % 4 != 0 || v_mV.size() < 400) v_mV.push_back(-6000 + 12000 * uniform());
  const double rho = std::max(tabulated.rho_pos_mV_per_s(), tabulated.rho_neg_mV_per_s());
  const double us[] = {0.0, 1e-300, -0.3 * rho, 0.5 * rho, 3 * rho, -5 * rho, 1e-3, -2e-3};
  const TimeTerms t0{0.8, 0.02, 0.02}, th{0.79, 0.021, 0.021}, t1{0.78, 0.022, 0.019};
  const double h = 1e-3;
  long compared = 0, led_on = 0, saturated = 0;
  for (std::size_t g = 0; g < 2 * v_mV.size(); g += 4) {
    // The tabulated plant, then the one that calls the model at every point.
    const PhotoemissionPlant& plant = g < v_mV.size() ? tabulated : untabulated;
    lanes::vd u{}, meas{}, v{}, charging{}, bias{};
    for (int l = 0; l < 4; ++l) {
      const std::size_t i = g % v_mV.size() + static_cast<std::size_t>(l);
      v[l] = v_mV[i];
      meas[l] = (i % 3 == 0) ? v[l] : v[l] + (uniform() - 0.5) * 0.02;
      u[l] = us[(i + g / 4) % std::size(us)];
      charging[l] = 50 * (uniform() - 0.5);
      bias[l] = (i % 2 == 0) ? 0.0 : 3e-5 * (uniform() - 0.5);
    }
    LaneActuation la;
    plant.actuate_lanes(u, meas, la);
    const lanes::vd next = plant.rk4_lanes(t0, th, t1, v, h, la, charging, bias);
    const lanes::vd dvdt = plant.derivative_lanes(th, v, la, charging, bias);
    for (int l = 0; l < 4; ++l) {
      Actuation a;
      plant.actuate_into(0.0, u[l], meas[l], a);
      const PlantNoise n{charging[l], bias[l]};
      const std::string at = "v " + std::to_string(v[l]) + " mV, u " + std::to_string(u[l]) + " mV/s";
      EXPECT_EQ(la.mode[l], a.mode) << at;
      EXPECT_TRUE(same_bits(la.power_W[l], a.power_W)) << at;
      EXPECT_TRUE(same_bits(la.applied_mV_per_s[l], a.applied_mV_per_s)) << at;
      EXPECT_EQ(la.saturated[l] != 0, a.saturated) << at;
      EXPECT_TRUE(same_bits(next[l], plant.rk4_step(t0, th, t1, v[l], h, a, n))) << at << ": " << next[l];
      EXPECT_TRUE(same_bits(dvdt[l], plant.derivative(th, v[l], a, n))) << at << ": " << dvdt[l];
      ++compared;
      led_on += a.mode >= 0;
      saturated += a.saturated && a.mode >= 0;
    }
  }
  EXPECT_GE(compared, 800);
  EXPECT_GT(led_on, compared / 3) << "most lanes should drive an LED";
  EXPECT_GT(saturated, 0) << "some lanes should sit at the power cap";
}
#pragma GCC diagnostic pop

TEST(Control, EnsemblesEqualScalarRunsOnThePhotoemissionPlantAndWhenALoopDiverges) {
  auto model = two_led_model();
  Environment env;
  env.charging_e_per_s.values = {200, 40000};
  env.charging_e_per_s.stair_s = 30;
  env.uv_power = Schedule{Schedule::Kind::exponential, 0.3, 60, {}, {}};
  const PhotoemissionPlant plant(model, 1.0, 1000e-9, env);
  const SimulationConfig c = noisy_steps(60);
  const std::vector<ControllerConfig> ks = every_law();
  const std::vector<uint64_t> seeds{7, 8, 9, 10, 11};
  expect_lanes_equal_scalar_runs(plant, c, ks, seeds, "photoemission");

  // A loop that diverges in some seeds and not in others: an open loop (u = 0) random-walks
  // under a strong shot noise past a limit that a PID holding 0 mV never reaches. A diverged
  // loop stops where it diverged in a scalar run, and so does its lane's result.
  const LinearPlant still(0, 0.2, 34.2e-12, 0, Environment{});
  SimulationConfig w = config(60, 1e-3, 1e-3, 0.5);
  w.shot_noise_e_per_s_rtHz = 2000;
  w.divergence_limit_mV = 0.1;
  const std::vector<ControllerConfig> pair{controller(PidParams{1.0, 0.04, 0, 0}), controller(ConstantParams{0.0})};
  std::vector<uint64_t> many(12);
  for (std::size_t i = 0; i < many.size(); ++i) many[i] = 100 + i;
  const std::vector<SimulationResult> wl = simulate_lanes(still, w, pair, many);
  int diverged = 0;
  for (std::size_t i = 0; i < many.size(); ++i) {
    SimulationConfig wi = w;
    wi.seed = many[i];
    const SimulationResult one = simulate(still, wi, pair);
    EXPECT_FALSE(one.metrics[0].diverged());
    diverged += one.metrics[1].diverged();
    expect_same_run(wl[i], one, "diverging, seed " + std::to_string(many[i]));
  }
  EXPECT_GT(diverged, 0) << "the case is meant to diverge in some seeds";
  EXPECT_LT(diverged, static_cast<int>(many.size())) << "and not in all";
}

TEST(Control, FourNoiseGeneratorsAtOnceEqualFourFillsBitForBit) {
  // Seeds with high words set (the Philox key's second word), a start off a block boundary, and
  // enough samples to meet the ziggurat's wedges and tail (1.2 % of them).
  const uint64_t seeds[4] = {1, 0x123456789abcdefULL, 77, ~0ULL};
  const WhiteNoise w0(3.0, 1e-3, seeds[0], 2), w1(3.0, 1e-3, seeds[1], 2), w2(3.0, 1e-3, seeds[2], 2), w3(3.0, 1e-3, seeds[3], 2);
  const WhiteNoise* const four[4] = {&w0, &w1, &w2, &w3};
  const uint64_t k0 = 4093;
  const std::size_t n = 20011, stride = 6;
  for (bool avx2 : {false, true}) {
    if (avx2 && !__builtin_cpu_supports("avx2")) continue;
    std::vector<double> out(stride * n, -1.0), one(n);
    WhiteNoise::fill_four(four, k0, n, out.data(), stride, avx2);
    for (std::size_t l = 0; l < 4; ++l) {
      four[l]->fill(k0, n, one.data());
      std::size_t differ = 0;
      for (std::size_t i = 0; i < n; ++i) differ += !same_bits(out[stride * i + l], one[i]);
      EXPECT_EQ(differ, 0u) << "lane " << l << (avx2 ? " avx2" : " scalar");
    }
    for (std::size_t i = 0; i < n; ++i) ASSERT_EQ(out[stride * i + 4], -1.0) << "wrote outside its lanes";
  }
}
