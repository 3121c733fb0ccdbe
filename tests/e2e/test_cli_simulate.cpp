// The real binary: `simulate` output contract and bad scenario files.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <nlohmann/json.hpp>
#include <sstream>

#include "support.hpp"

using namespace photocharge;

namespace {
const std::string kScenario =
    "[simulation]\nduration_s = 20.0\nstep_s = 0.001\ncontrol_period_s = 0.01\nrecord_period_s = 0.5\nseed = 4\n"
    "[reference]\nlevels_mV = [-2.0, -1.0]\nhold_s = 5.0\nrepeat = 2\n"
    "[plant]\nmodel = \"linear\"\nA_per_s = 3.13e-7\nB = 0.2\ncapacitance_pF = 34.2\n"
    "[environment]\ncharging_e_per_s = [20.0, 200.0]\nstair_s = 10.0\nshot_noise_e_per_s_rtHz = 20.0\n"
    "[measurement]\ncharge_noise_fC_rtHz = 0.1\n"
    "[[controllers]]\nname = \"p\"\ntype = \"pid\"\nkp_per_s = 1.0\nki_per_s2 = 0.04\n"
    "[[controllers]]\nname = \"d\"\ntype = \"dosmc\"\nkp_per_s = 1.0\nrho_mV_per_s = 1.0\nK1_per_s2 = 100.0\nK2_per_s = 10.0\n";
std::string replace(std::string s, const std::string& a, const std::string& b) {
  const auto p = s.find(a);
  return p == std::string::npos ? s : s.replace(p, a.size(), b);
}
}  // namespace

TEST(CliSimulate, WritesTimeseriesAndMetrics) {
  const auto dir = test::temp_dir("simulate");
  test::write_text(dir / "s.toml", kScenario);
  const auto r = test::run("simulate s.toml --out out", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::istringstream csv(test::read_text(dir / "out/timeseries.csv"));
  std::string header;
  std::getline(csv, header);
  EXPECT_EQ(header.rfind("t_s,reference_mV,p.vtm_mV,p.u_mV_per_s", 0), 0u) << header;
  EXPECT_NE(header.find("d.vtm_mV,d.u_mV_per_s"), std::string::npos);
  int rows = 0;
  for (std::string line; std::getline(csv, line);) ++rows;
  EXPECT_EQ(rows, 41);  // 0 .. 20 s every 0.5 s
  const auto m = nlohmann::json::parse(test::read_text(dir / "out/metrics.json"));
  ASSERT_EQ(m["controllers"].size(), 2u);
  for (const auto& c : m["controllers"])
    for (const char* k : {"name", "type", "steady_error_max_mV", "steady_error_rms_mV", "settling_time_s", "iae_mV_s", "ise_mV2_s",
                          "control_effort_mV", "switches_per_s"})
      EXPECT_TRUE(c.contains(k)) << k;
  EXPECT_EQ(m["seed"], 4);
  EXPECT_TRUE(m["controllers"][1]["observer_error_rms_mV_per_s"].is_number());
  // Same seed, same numbers.
  ASSERT_EQ(test::run("simulate s.toml --out out2", dir).exit_code, 0);
  EXPECT_EQ(test::read_text(dir / "out/timeseries.csv"), test::read_text(dir / "out2/timeseries.csv"));
  std::filesystem::remove_all(dir);
}

TEST(CliSimulate, BadScenariosGiveOneLineAndExit2) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {replace(kScenario, "type = \"pid\"", "type = \"fuzzy\""), "unknown controller type 'fuzzy'"},
      {replace(kScenario, "ki_per_s2 = 0.04", "ki_per_s2 = 0.04\nkq = 1.0"), "unknown key 'controllers.kq'"},
      {replace(kScenario, "step_s = 0.001", "step_s = -0.001"), "step_s: must be positive"},
      {replace(kScenario, "control_period_s = 0.01", "control_period_s = 0.0005"), "must not be smaller than step_s"},
      {replace(kScenario, "levels_mV = [-2.0, -1.0]", "levels_mV = []"), "levels_mV: must not be empty"},
      {replace(kScenario, "[plant]", "[plants]"), "missing required table [plant]"},
      {replace(kScenario, "type = \"pid\"\nkp_per_s = 1.0\nki_per_s2 = 0.04", "type = \"mrac\"\ngamma_f_per_s2 = -0.3"),
       "gamma_f_per_s2 must be >= 0"},
      {replace(kScenario, "type = \"pid\"\nkp_per_s = 1.0\nki_per_s2 = 0.04", "type = \"mrac\"\nam_per_s = 0.0"), "am_per_s must be positive"},
  };
  for (const auto& [text, what] : cases) {
    SCOPED_TRACE(what);
    const auto dir = test::temp_dir("simulate-bad");
    test::write_text(dir / "s.toml", text);
    const auto r = test::run("simulate s.toml --out out", dir);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_EQ(r.err.rfind("photocharge: error: s.toml:", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(what), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "out/metrics.json"));
    std::filesystem::remove_all(dir);
  }
}

TEST(CliSimulate, TheDesignExampleRunsAndFlagsItsDivergingLoop) {
  // DESIGN.md's SCENARIO.toml example verbatim: the paper's observer gains (poles at 100 rad/s)
  // sampled every 0.1 s make the DOSMC loop unstable. The run completes, warns, and reports the
  // divergence instead of numbers.
  const std::string design = test::read_text(PHOTOCHARGE_SOURCE_DIR "/docs/DESIGN.md");
  const auto a = design.find("```toml", design.find("### SCENARIO.toml"));
  ASSERT_NE(a, std::string::npos);
  const auto b = design.find("```", a + 7);
  const auto dir = test::temp_dir("design-scenario");
  test::write_text(dir / "s.toml", design.substr(a + 7, b - a - 7));
  const auto r = test::run("simulate s.toml --out out", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: dosmc diverged at t = "), std::string::npos) << r.err;
  const auto m = nlohmann::json::parse(test::read_text(dir / "out/metrics.json"));
  ASSERT_EQ(m["controllers"].size(), 1u);
  EXPECT_TRUE(m["controllers"][0]["diverged_at_s"].is_number());
  EXPECT_TRUE(m["controllers"][0]["steady_error_max_mV"].is_null());
  EXPECT_NE(test::read_text(dir / "out/timeseries.csv").find(",nan,"), std::string::npos);
  // At a 1 ms control period the same controller holds.
  std::string fast = replace(design.substr(a + 7, b - a - 7), "step_s = 0.01", "step_s = 0.001");
  fast = replace(fast, "control_period_s = 0.1", "control_period_s = 0.001");
  test::write_text(dir / "f.toml", fast);
  const auto rf = test::run("simulate f.toml --out outf", dir);
  ASSERT_EQ(rf.exit_code, 0) << rf.err;
  const auto mf = nlohmann::json::parse(test::read_text(dir / "outf/metrics.json"));
  EXPECT_TRUE(mf["controllers"][0]["diverged_at_s"].is_null());
  EXPECT_LT(mf["controllers"][0]["steady_error_max_mV"].get<double>(), 0.1);
  std::filesystem::remove_all(dir);
}

TEST(CliSimulate, PaperScenariosParse) {
  for (const char* name : {"normal", "variation", "disturbance", "normal-noisy", "variation-noisy", "disturbance-noisy", "mrac", "mrac-noisy"}) {
    SCOPED_TRACE(name);
    const auto dir = test::temp_dir("paper");
    const std::string src = PHOTOCHARGE_SOURCE_DIR "/examples/paper/" + std::string(name) + ".toml";
    std::string text = test::read_text(src);
    text = replace(text, "duration_s = 9000.0", "duration_s = 30.0");
    text = replace(text, "hold_s = 500.0", "hold_s = 5.0");
    test::write_text(dir / "s.toml", text);
    const auto r = test::run("simulate s.toml --out out", dir);
    EXPECT_EQ(r.exit_code, 0) << r.err;
    // Controllers with a disturbance estimate (dosmc, mrac) get an fhat column.
    if (std::string(name).rfind("mrac", 0) == 0) {
      const std::string csv = test::read_text(dir / "out/timeseries.csv");
      EXPECT_NE(csv.find("mrac.fhat_mV_per_s"), std::string::npos);
      EXPECT_NE(csv.find("dosmc.fhat_mV_per_s"), std::string::npos);
    }
    std::filesystem::remove_all(dir);
  }
}

// A PI loop on an integrating plant dV/dt = B u under white measurement noise n (two-sided PSD
// S0 = a^2 / 2 for the one-sided ASD a): V = T(s) n with T = B (kp s + ki) / (s^2 + B kp s + B ki),
// and for T = (b1 s + b0) / (s^2 + a1 s + a0) the variance integral (1/2pi) S0 int |T|^2 dw is
// S0 (b1^2 a0 + b0^2) / (2 a0 a1) = S0 (B kp^2 + ki) / (2 kp). The steady window (the second half
// of every 500 s hold) starts 250 s after a step, 14 slowest time constants (1/0.055 s): no
// transient is left. Each realisation's steady_error_rms^2 estimates the variance (the error's
// mean, set by the 20 e/s charging, is integrated away); the ensemble mean must match it within
// four of its standard errors, and the statistics must not depend on the thread count.
TEST(CliSimulate, AnEnsembleOfAPiLoopMatchesTheAnalyticVarianceUnderMeasurementNoise) {
  const auto dir = test::temp_dir("ensemble");
  const double kp = 1.0, ki = 0.04, B = 0.2, C = 34.2e-12, q_asd = 1e-15;
  const std::string scenario =
      "[simulation]\nduration_s = 4500.0\nstep_s = 0.001\ncontrol_period_s = 0.001\nrecord_period_s = 5.0\nseed = 11\n"
      "[reference]\nlevels_mV = [-14.0, -12.0, -10.0]\nhold_s = 500.0\nrepeat = 3\n"
      "[plant]\nmodel = \"linear\"\nA_per_s = 0.0\nB = 0.2\ncapacitance_pF = 34.2\n"
      "[environment]\ncharging_e_per_s = [20.0]\n"
      "[measurement]\ncharge_noise_fC_rtHz = 1.0\n"
      "[[controllers]]\nname = \"pid\"\ntype = \"pid\"\nkp_per_s = 1.0\nki_per_s2 = 0.04\n"
      "[ensemble]\nseeds = 16\n";
  test::write_text(dir / "s.toml", scenario);
  const auto r1 = test::run("simulate s.toml --out one --threads 1", dir);
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  const auto r2 = test::run("simulate s.toml --out two --threads 2", dir);
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  auto m1 = nlohmann::json::parse(test::read_text(dir / "one/metrics.json"));
  auto m2 = nlohmann::json::parse(test::read_text(dir / "two/metrics.json"));
  m1["provenance"].erase("wall_time_s");
  m2["provenance"].erase("wall_time_s");
  EXPECT_EQ(m1.dump(), m2.dump());
  const auto& e = m1["ensemble"];
  ASSERT_EQ(e["realisations"], 16);
  EXPECT_EQ(e["seeds"][0], 11);
  EXPECT_EQ(e["seeds"][15], 26);
  const auto& rms = e["controllers"][0]["metrics"]["steady_error_rms_mV"];
  ASSERT_EQ(rms["n"], 16);
  // The first realisation is the scenario's own seed: the "controllers" block.
  EXPECT_EQ(rms["values"][0], m1["controllers"][0]["steady_error_rms_mV"]);
  std::vector<double> v2;
  for (const auto& v : rms["values"]) v2.push_back(v.get<double>() * v.get<double>());
  double mean = 0, ss = 0;
  for (double v : v2) mean += v / static_cast<double>(v2.size());
  for (double v : v2) ss += (v - mean) * (v - mean);
  const double sem = std::sqrt(ss / static_cast<double>(v2.size() - 1) / static_cast<double>(v2.size()));
  const double a_mV = q_asd / C * 1e3, S0 = a_mV * a_mV / 2;
  const double analytic = S0 * (B * kp * kp + ki) / (2 * kp);
  EXPECT_NEAR(mean, analytic, 4 * sem) << "analytic " << analytic << " mV^2, ensemble " << mean << " +- " << sem;
  EXPECT_LT(sem, 0.1 * analytic);  // the test has power: the ensemble's error is < 10 % of the value
  // The statistics against the values: mean, sample std, quantiles (NumPy's linear rule).
  std::vector<double> vals;
  for (const auto& v : rms["values"]) vals.push_back(v.get<double>());
  double m = 0;
  for (double v : vals) m += v / 16;
  EXPECT_NEAR(rms["mean"].get<double>(), m, 1e-15);
  std::sort(vals.begin(), vals.end());
  EXPECT_NEAR(rms["q50"].get<double>(), 0.5 * (vals[7] + vals[8]), 1e-15);
  EXPECT_NEAR(rms["q05"].get<double>(), vals[0] + 0.75 * (vals[1] - vals[0]), 1e-15);
  EXPECT_NEAR(rms["q95"].get<double>(), vals[14] + 0.25 * (vals[15] - vals[14]), 1e-15);
  // Bad ensembles.
  for (const auto& [text, what] : std::vector<std::pair<std::string, std::string>>{
           {"[ensemble]\nseeds = 0\n", "ensemble.seeds: must be in 1..100000"},
           {"[ensemble]\nseeds = 2.5\n", "ensemble.seeds: expected an integer"},
           {"[ensemble]\nseeds = 4\nthreads = 2\n", "unknown key 'ensemble.threads'"}}) {
    std::string bad = scenario.substr(0, scenario.find("[ensemble]")) + text;
    test::write_text(dir / "bad.toml", bad);
    const auto rb = test::run("simulate bad.toml --out bad", dir);
    EXPECT_EQ(rb.exit_code, 2) << text;
    EXPECT_NE(rb.err.find(what), std::string::npos) << rb.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "bad"));
  }
  std::filesystem::remove_all(dir);
}

TEST(CliSimulate, BenchEnsembleTimesOneRealisationAgainstTheLanesAndChecksTheFirstSeed) {
  const auto dir = test::temp_dir("bench-ensemble");
  test::write_text(dir / "s.toml", kScenario);
  const auto r = test::run("bench ensemble s.toml --seeds 6", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["seeds"], 6);
  EXPECT_EQ(j["threads"], 1);
  const std::string lanes = j["lanes"];
  EXPECT_TRUE(lanes == "avx2" || lanes == "sse2") << lanes;
  EXPECT_EQ(j["seed_0_identical_to_the_single_run"], true);
  EXPECT_GT(j["one_realisation_s"].get<double>(), 0);
  EXPECT_GT(j["ensemble_s"].get<double>(), 0);
  for (const char* bad : {"--seeds 0", "--seeds 100001", "--seeds two"}) {
    const auto rb = test::run(std::string("bench ensemble s.toml ") + bad, dir);
    EXPECT_EQ(rb.exit_code, 2) << bad;
    EXPECT_EQ(std::count(rb.err.begin(), rb.err.end(), '\n'), 1) << rb.err;
    EXPECT_NE(rb.err.find("--seeds"), std::string::npos) << rb.err;
  }
  std::filesystem::remove_all(dir);
}

// The actuator's reach: a reference of -400 mV on the default sensor's photoemission plant lies
// below the lowest potential its discharging mode can hold against the 20 e/s of charging at
// its 250 nW cap. metrics.json says so (references_within_reach false, holds_down_to_mV the
// balance), and the closed loop itself confirms the number: saturated at full power, every
// controller's TM settles at that potential (to 0.1 %, the exponential approach after 4000 s).
TEST(CliSimulate, AReferenceBeyondTheDischargingModesReachIsNamedAndWhereTheTmSettles) {
  const auto dir = test::temp_dir("simulate-reach");
  std::string sc = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/photoemission/normal.toml");
  sc = replace(sc, "levels_mV = [-14.0, -12.0, -10.0]", "levels_mV = [-400.0]");
  sc = replace(sc, "hold_s = 500.0", "hold_s = 4000.0");
  sc = replace(sc, "repeat = 6", "repeat = 1");
  sc = replace(sc, "duration_s = 9000.0", "duration_s = 4000.0");
  for (std::size_t p = sc.find("\"../"); p != std::string::npos; p = sc.find("\"../")) sc.replace(p, 4, "\"" PHOTOCHARGE_SOURCE_DIR "/examples/");
  test::write_text(dir / "far.toml", sc);
  const auto r = test::run("simulate far.toml --out sim", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const nlohmann::json a = nlohmann::json::parse(test::read_text(dir / "sim/metrics.json"))["actuator_authority"];
  EXPECT_FALSE(a["references_within_reach_at_start"].get<bool>());
  EXPECT_EQ(a["reference_min_mV"].get<double>(), -400.0);
  const double lo = a["holds_down_to_mV_start"].get<double>();
  EXPECT_GT(lo, -400.0);
  EXPECT_LT(lo, -10.0);
  const auto rows = test::lines(test::read_text(dir / "sim/timeseries.csv"));
  const auto head = test::split(rows.front(), ','), last = test::split(rows.back(), ',');
  int checked = 0;
  for (std::size_t i = 0; i < head.size(); ++i)
    if (head[i].size() > 7 && head[i].compare(head[i].size() - 7, 7, ".vtm_mV") == 0) {
      EXPECT_NEAR(std::stod(last[i]), lo, 1e-3 * std::abs(lo)) << head[i];
      ++checked;
    }
  EXPECT_EQ(checked, 3);
  std::filesystem::remove_all(dir);
}
