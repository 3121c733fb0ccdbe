// The real binary: [uncertainty] through the plants. One normal input whose effect is known in
// closed form (a source's power: the chosen mode's rate, so its rho, is proportional to it; its
// equilibrium does not move), a yield input (the field plant not propagated), the same numbers for
// any thread count, bad tables refused.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {
const char* kBase =
    "[trace]\nphotons = 20000\nseed = 4\n"
    "[field]\nelectrons = 3000\nvtm_min_V = -1.0\nvtm_step_V = 0.25\nvtm_max_V = 1.0\n"
    "[scenarios]\nlinear = []\nphotoemission = []\n";
}  // namespace

TEST(CliUncertainty, ANormalPowerGivesTheClosedFormIntervalOnBothPlants) {
  const auto dir = test::temp_dir("uncertainty");
  const double mean = 105.0, sd = 5.0;  // led_eh's power, nW (the built-in config's 105 nW)
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[uncertainty]\nsamples = 128\nlevel = 0.9\n[[uncertainty.input]]\n"
                                           "parameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 105.0\nsd = 5.0\n");
  const auto r = test::run("run study.toml --out res --figures none --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("uncertainty (128 samples of 1 input, both plants)"), std::string::npos) << r.err;
  const json un = json::parse(test::read_text(dir / "res/uncertainty.json"));
  const double z = 1.6448536269514722;  // the standard normal's 95 % quantile
  for (const auto& [plant, file] : {std::pair<const char*, const char*>{"planar", "res/plant.json"}, {"field", "res/plant-field.json"}}) {
    const json p = json::parse(test::read_text(dir / file));
    ASSERT_EQ(p["actuator"]["negative_mode"]["source"], "led_eh") << plant;
    const double power = mean;  // the nominal power: the emission config's (checked below)
    const double rho0 = p["actuator"]["rho_neg_mV_per_s"].get<double>();
    const json& q = un[plant]["rho_neg_mV_per_s"];
    // rho- = rho0 P / P0 exactly: its quantiles are the normal's, mapped
    EXPECT_NEAR(q["median"].get<double>(), rho0, 3 * q["median_stderr"].get<double>() + 1e-12) << plant;
    EXPECT_NEAR(q["lo"].get<double>(), rho0 * (mean - z * sd) / power, 3 * q["lo_stderr"].get<double>()) << plant;
    EXPECT_NEAR(q["hi"].get<double>(), rho0 * (mean + z * sd) / power, 3 * q["hi_stderr"].get<double>()) << plant;
    EXPECT_GT(q["hi"].get<double>() - q["lo"].get<double>(), 0.9 * 2 * z * sd / power * rho0) << plant;  // not a collapsed interval
    // A single mode's equilibrium does not depend on its power.
    const json& e = un[plant]["discharging_equilibrium_V"];
    EXPECT_NEAR(e["median"].get<double>(), e["nominal"].get<double>(), 1e-6) << plant;
    EXPECT_NEAR(e["lo"].get<double>(), e["nominal"].get<double>(), 1e-6) << plant;
    EXPECT_NEAR(e["hi"].get<double>(), e["nominal"].get<double>(), 1e-6) << plant;
    EXPECT_EQ(un[plant]["probability"]["discharging_mode_is_nominal"].get<double>(), 1.0) << plant;
    // The charging source's power is not an input: its rho does not move.
    EXPECT_NEAR(un[plant]["rho_pos_mV_per_s"]["lo"].get<double>(), un[plant]["rho_pos_mV_per_s"]["hi"].get<double>(),
                1e-6 * un[plant]["rho_pos_mV_per_s"]["nominal"].get<double>())
        << plant;
  }
  EXPECT_NE(test::read_text(dir / "res/emission.toml").find("[sources.led_eh]\npower_nW = 105.0"), std::string::npos);
  // Sample by sample: rho- = rho0 P_k / P0 on both plants (to rounding), P_k the sampled power.
  const auto rows = test::lines(test::read_text(dir / "res/uncertainty-samples.csv"));
  const auto head = test::split(rows.at(0), ',');
  auto col = [&](const std::string& name) { return static_cast<std::size_t>(std::find(head.begin(), head.end(), name) - head.begin()); };
  ASSERT_LT(col("planar_rho_neg_mV_per_s"), head.size());
  ASSERT_LT(col("field_rho_neg_mV_per_s"), head.size());
  const double rho_planar = json::parse(test::read_text(dir / "res/plant.json"))["actuator"]["rho_neg_mV_per_s"].get<double>();
  const double rho_field = json::parse(test::read_text(dir / "res/plant-field.json"))["actuator"]["rho_neg_mV_per_s"].get<double>();
  for (std::size_t k = 1; k < rows.size(); ++k) {
    const auto c = test::split(rows[k], ',');
    const double P = std::stod(c.at(col("emission.sources.led_eh.power_nW")));
    EXPECT_NEAR(std::stod(c.at(col("planar_rho_neg_mV_per_s"))), rho_planar * P / mean, 1e-9 * rho_planar) << k;
    EXPECT_NEAR(std::stod(c.at(col("field_rho_neg_mV_per_s"))), rho_field * P / mean, 1e-9 * rho_field) << k;
  }
  EXPECT_EQ(test::lines(test::read_text(dir / "res/uncertainty-samples.csv")).size(), 129u);
  EXPECT_NE(test::read_text(dir / "res/report.md").find("## Uncertainty of the plants"), std::string::npos);
  std::filesystem::remove_all(dir);
}

// Sobol indices through the plants: rho- depends on led_eh's power alone and rho+ on led_tm's
// (each the chosen mode's rate, proportional to its source's power), so the other input's indices
// are exactly zero (its column changes nothing) and the own input's first and total indices are 1
// within their bootstrap intervals; a power does not move an equilibrium: no indices.
TEST(CliUncertainty, SobolIndicesOfTwoPowersAreTheClosedFormShares) {
  const auto dir = test::temp_dir("uncertainty-indices");
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[uncertainty]\nsamples = 64\nindices = true\n"
                                           "[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 105.0\nsd = 5.0\n"
                                           "[[uncertainty.input]]\nparameter = \"emission.sources.led_tm.power_nW\"\ndistribution = \"uniform\"\nmin = 20.0\nmax = 30.0\n");
  const auto r = test::run("run study.toml --out res --figures none --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sj = json::parse(test::read_text(dir / "res/uncertainty.json"))["sensitivity"];
  EXPECT_EQ(sj["evaluations"], 64 * 4);
  for (const char* plant : {"planar", "field"}) {
    for (const auto& [out, own] : {std::pair<const char*, int>{"rho_neg_mV_per_s", 0}, {"rho_pos_mV_per_s", 1}}) {
      const json& ix = sj[plant][out];
      ASSERT_TRUE(ix.contains("first")) << plant << " " << out << " " << ix.dump();
      const int other = 1 - own;
      EXPECT_EQ(ix["first"][other].get<double>(), 0.0) << plant << " " << out;
      EXPECT_EQ(ix["total"][other].get<double>(), 0.0) << plant << " " << out;
      for (const char* k : {"first", "total"}) {
        EXPECT_LE(ix[std::string(k) + "_lo"][own].get<double>(), 1.0) << plant << " " << out << " " << k;
        EXPECT_GE(ix[std::string(k) + "_hi"][own].get<double>(), 1.0) << plant << " " << out << " " << k;
      }
      EXPECT_NEAR(ix["total"][own].get<double>(), 1.0, 0.1) << plant << " " << out;
    }
    for (const char* eq : {"charging_equilibrium_V", "discharging_equilibrium_V", "discharging_mode_is_nominal"})
      EXPECT_TRUE(sj[plant][eq].contains("undefined")) << plant << " " << eq << " " << sj[plant][eq].dump();
  }
  EXPECT_NE(test::read_text(dir / "res/report.md").find("### Which inputs matter: Sobol indices"), std::string::npos);
  std::filesystem::remove_all(dir);
}

// A scenario per sample on each plant: with every sample within 1e-9 of the nominal power, each
// controller's steady max error over the samples is the study's own run of that scenario on that
// plant (sim/, sim-field/), and every sample meets a requirement the nominal meets.
TEST(CliUncertainty, AScenarioPerSampleAtTheNominalInputsIsTheStudysOwnRun) {
  const auto dir = test::temp_dir("uncertainty-scenario");
  test::write_text(dir / "study.toml",
                   "[trace]\nphotons = 20000\nseed = 4\n"
                   "[field]\nelectrons = 3000\nvtm_min_V = -1.0\nvtm_step_V = 0.25\nvtm_max_V = 1.0\n"
                   "[scenarios]\nlinear = []\nphotoemission = [\"sensor-variation\"]\nduration_s = 600.0\n"
                   "[uncertainty]\nsamples = 8\nscenario = \"sensor-variation\"\nrequirement_mV = 1000.0\n"
                   "[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"uniform\"\nmin = 105.0\nmax = 105.000000001\n");
  const auto r = test::run("run study.toml --out res --figures none", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sc = json::parse(test::read_text(dir / "res/uncertainty.json"))["scenario"];
  for (const auto& [plant, sim] : {std::pair<const char*, const char*>{"planar", "res/sim/sensor-variation/metrics.json"},
                                   {"field", "res/sim-field/sensor-variation/metrics.json"}}) {
    const json m = json::parse(test::read_text(dir / sim));
    ASSERT_EQ(sc[plant].size(), m["controllers"].size()) << plant;
    for (std::size_t i = 0; i < m["controllers"].size(); ++i) {
      const json& row = sc[plant][i];
      const double nominal = m["controllers"][i]["steady_error_max_mV"].get<double>();
      EXPECT_EQ(row["controller"], m["controllers"][i]["name"]);
      EXPECT_EQ(row["nominal_mV"].get<double>(), nominal);
      EXPECT_NEAR(row["median_mV"].get<double>(), nominal, 1e-6 * nominal + 1e-12) << plant << " " << row["controller"];
      EXPECT_NEAR(row["lo_mV"].get<double>(), nominal, 1e-6 * nominal + 1e-12) << plant;
      EXPECT_NEAR(row["hi_mV"].get<double>(), nominal, 1e-6 * nominal + 1e-12) << plant;
      EXPECT_EQ(row["meets_requirement"].get<double>(), nominal <= 1000.0 ? 1.0 : 0.0) << plant;
      EXPECT_EQ(row["no_loop"].get<double>(), 0.0);
    }
  }
  EXPECT_TRUE(std::filesystem::exists(dir / "res/uncertainty-scenarios/s00007-field-plant.json"));
  EXPECT_NE(test::read_text(dir / "res/report.md").find("### The closed loop over the samples"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(CliUncertainty, AYieldInputLeavesTheFieldPlantUnpropagatedAndSaysWhyTheSameForAnyThreadCount) {
  const auto dir = test::temp_dir("uncertainty-yield");
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[uncertainty]\nsamples = 16\n[[uncertainty.input]]\n"
                                           "parameter = \"emission.photoemission.quantum_yield.housing\"\ndistribution = \"log-normal\"\n"
                                           "median = 1.3e-5\nsigma = 0.3\n");
  const auto r = test::run("run study.toml --out res --figures none --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json un = json::parse(test::read_text(dir / "res/uncertainty.json"));
  // One thread: the same numbers.
  const auto r1 = test::run("run study.toml --out res1 --figures none --threads 1", dir);
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  EXPECT_EQ(test::read_text(dir / "res1/uncertainty.json"), test::read_text(dir / "res/uncertainty.json"));
  EXPECT_EQ(test::read_text(dir / "res1/uncertainty-samples.csv"), test::read_text(dir / "res/uncertainty-samples.csv"));
  EXPECT_FALSE(un.contains("field"));
  EXPECT_NE(un.value("field_not_propagated", std::string()).find("traced rates"), std::string::npos);
  EXPECT_TRUE(un.contains("planar"));
  EXPECT_NE(test::read_text(dir / "res/report.md").find("The field plant is not propagated"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(CliUncertainty, BadTablesGiveOneLineWithTheirPositionAndExit2) {
  const auto dir = test::temp_dir("uncertainty-bad");
  const struct {
    const char* table;
    const char* says;
  } cases[] = {
      {"[uncertainty]\nsamples = 16\n", "without any [[uncertainty.input]]"},
      {"[uncertainty]\nsamples = 4\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 1.0\nsd = 0.1\n",
       "must be in [8, 100000]"},
      {"[uncertainty]\n[[uncertainty.input]]\nparameter = \"trace.photons\"\ndistribution = \"normal\"\nmean = 1.0\nsd = 0.1\n", "must be an emission.*, geometry.* or sensor.* key"},
      {"[uncertainty]\n[[uncertainty.input]]\nparameter = \"geometry.gap_mm\"\ndistribution = \"normal\"\nmean = 1.0\nsd = 0.1\n", "the [uncertainty] sample geometry.gap_mm = "},
      {"[uncertainty]\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"gamma\"\nmean = 1.0\nsd = 0.1\n",
       "must be \"normal\", \"uniform\""},
      {"[uncertainty]\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 100.0\nsd = -1.0\n",
       "sd: must be positive"},
      {"[uncertainty]\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"uniform\"\nmean = 100.0\nsd = 1.0\n",
       "is not a parameter of a uniform distribution"},
      {"[uncertainty]\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 100.0\nsd = 1.0\nsdev = 2.0\n",
       "sdev"},
      {"[uncertainty]\nlevel = 1.5\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 100.0\nsd = 1.0\n",
       "level: must be in [0.5, 0.99]"},
      {"[uncertainty]\nscenario = \"nope\"\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 100.0\nsd = 1.0\n",
       "is not one of the study's photoemission scenarios"},
      // a normal power that reaches below zero: a sample's config is invalid, found before the run
      {"[uncertainty]\nsamples = 64\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 1.0\nsd = 5.0\n",
       "makes the emission config invalid"},
  };
  for (const auto& k : cases) {
    test::write_text(dir / "bad.toml", std::string("[scenarios]\nlinear = []\nphotoemission = []\n") + k.table);
    const auto r = test::run("run bad.toml --out res --figures none", dir);
    EXPECT_EQ(r.exit_code, 2) << k.table;
    EXPECT_NE(r.err.find("bad.toml:"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(k.says), std::string::npos) << r.err;
    EXPECT_EQ(test::lines(r.err).size(), 1u) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "res"));
  }
  std::filesystem::remove_all(dir);
}

// A pointing input retraces every sample: each is the sweep point of its sampled elevation (the
// same photons and seed), so a sweep over the sampled values gives the samples' rho on both plants.
TEST(CliUncertainty, APointingInputRetracesEverySampleAsItsSweepPointWould) {
  const auto dir = test::temp_dir("uncertainty-pointing");
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[uncertainty]\nsamples = 8\nphotons = 20000\n[[uncertainty.input]]\n"
                                           "parameter = \"geometry.sources[led_eh].elevation_deg\"\ndistribution = \"normal\"\nmean = 78.0\nsd = 1.0\n");
  auto r = test::run("run study.toml --out res --figures none --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto rows = test::lines(test::read_text(dir / "res/uncertainty-samples.csv"));
  ASSERT_EQ(rows.size(), 9u);
  const auto head = test::split(rows[0], ',');
  auto col = [&](const std::string& name) { return static_cast<std::size_t>(std::find(head.begin(), head.end(), name) - head.begin()); };
  std::string values;
  for (std::size_t k = 1; k < rows.size(); ++k) values += (values.empty() ? "" : ", ") + test::split(rows[k], ',')[1];
  EXPECT_FALSE(std::filesystem::exists(dir / "res/.uncertainty-points"));
  test::write_text(dir / "sweep.toml", std::string(kBase) + "[sweeps]\nphotons = 20000\n[[sweep]]\nparameter = \"geometry.sources[led_eh].elevation_deg\"\nvalues = [" + values + "]\n");
  r = test::run("run sweep.toml --out sw --figures none --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto srows = test::lines(test::read_text(dir / "sw/sweep/sweep.csv"));
  ASSERT_EQ(srows.size(), 9u);
  const auto shead = test::split(srows[0], ',');
  auto scol = [&](const std::string& name) { return static_cast<std::size_t>(std::find(shead.begin(), shead.end(), name) - shead.begin()); };
  int compared = 0;
  for (std::size_t k = 1; k < rows.size(); ++k) {
    const auto u = test::split(rows[k], ','), s = test::split(srows[k], ',');
    for (const auto& [ucol, swcol] : {std::pair<const char*, const char*>{"planar_rho_neg_mV_per_s", "rho_neg_mV_per_s"},
                                      {"planar_rho_pos_mV_per_s", "rho_pos_mV_per_s"},
                                      {"field_rho_neg_mV_per_s", "field.rho_neg_mV_per_s"},
                                      {"field_rho_pos_mV_per_s", "field.rho_pos_mV_per_s"}}) {
      const std::string a = u.at(col(ucol)), b = s.at(scol(swcol));
      if (a.empty()) {  // no such mode at this sample: the sweep point has none either (its rho 0)
        EXPECT_TRUE(b.empty() || std::stod(b) == 0.0) << "sample " << k - 1 << " " << ucol << ": " << b;
        continue;
      }
      EXPECT_NEAR(std::stod(a), std::stod(b), 1e-9 * std::abs(std::stod(a))) << "sample " << k - 1 << " " << ucol;
      ++compared;
    }
  }
  EXPECT_GE(compared, 24);
  // A pointing input with a per-sample scenario is refused at its place.
  test::write_text(dir / "bad.toml", "[scenarios]\nlinear = []\n[uncertainty]\nscenario = \"sensor-normal\"\n[[uncertainty.input]]\n"
                                     "parameter = \"geometry.sources[led_eh].elevation_deg\"\ndistribution = \"normal\"\nmean = 78.0\nsd = 1.0\n");
  r = test::run("run bad.toml --out bad --figures none", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("bad.toml:6:13: uncertainty.input.parameter: a geometry or sensor input retraces every sample"), std::string::npos) << r.err;
}
