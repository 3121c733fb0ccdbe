// The real binary: `photocharge sensitivity`. Two source powers whose effects are known in closed
// form (ρ− is led_eh's mode alone, proportional to its power; ρ+ led_tm's), the design's points
// with the Saltelli structure, the closed loop's steady errors indexed, every index recomputed
// from the design's raw values by the estimators' formulas, bad tables refused.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {
const char* kStudy =
    "[trace]\nphotons = 20000\nseed = 4\n"
    "[field]\nelectrons = 3000\nvtm_min_V = -1.0\nvtm_step_V = 0.25\nvtm_max_V = 1.0\n"
    "[scenarios]\nlinear = []\nphotoemission = [\"sensor-variation\"]\nduration_s = 300.0\n"
    "[uncertainty]\nsamples = 16\nscenario = \"sensor-variation\"\n"
    "[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"uniform\"\nmin = 80.0\nmax = 130.0\n"
    "[[uncertainty.input]]\nparameter = \"emission.sources.led_tm.power_nW\"\ndistribution = \"uniform\"\nmin = 60.0\nmax = 100.0\n";


/// Saltelli's first-order and Jansen's total index of input i from the design's values
/// f[0 .. (d + 2) n): A, B, then A with column j from B for each j.
std::pair<double, double> indices_by_hand(const std::vector<double>& f, std::size_t n, std::size_t i) {
  double mean = 0;
  for (std::size_t k = 0; k < 2 * n; ++k) mean += f[k];
  mean /= static_cast<double>(2 * n);
  double var = 0;
  for (std::size_t k = 0; k < 2 * n; ++k) var += (f[k] - mean) * (f[k] - mean);
  var /= static_cast<double>(2 * n - 1);
  double s = 0, st = 0;
  for (std::size_t k = 0; k < n; ++k) {
    const double fa = f[k], fb = f[n + k], fab = f[(2 + i) * n + k];
    s += (fb - mean) * (fab - fa);
    st += (fa - fab) * (fa - fab);
  }
  return {s / static_cast<double>(n) / var, st / static_cast<double>(n) / (2 * var)};
}
}  // namespace

TEST(CliSensitivity, TwoPowersGiveTheClosedFormIndicesAndTheSteadyErrorsAreIndexedByTheEstimatorsFormulas) {
  const auto dir = test::temp_dir("sensitivity");
  test::write_text(dir / "study.toml", kStudy);
  const auto r = test::run("sensitivity study.toml --out res --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json un = json::parse(test::read_text(dir / "res/uncertainty.json"));
  ASSERT_TRUE(un.contains("sensitivity"));
  const json& sj = un["sensitivity"];
  EXPECT_EQ(sj["rows"], 16);
  EXPECT_EQ(sj["evaluations"], 64);
  EXPECT_EQ(sj["scenario"], "sensor-variation");
  ASSERT_TRUE(sj.contains("field"));
  for (const char* plant : {"planar", "field"}) {
    // rho- depends on led_eh's power alone (input 0), rho+ on led_tm's (input 1): the other
    // input's indices are exactly 0, the own one's 1 within its interval.
    for (const auto& [out, own] : {std::pair<const char*, int>{"rho_neg_mV_per_s", 0}, {"rho_pos_mV_per_s", 1}}) {
      const json& ix = sj[plant][out];
      ASSERT_TRUE(ix.contains("first")) << plant << " " << out << ": " << ix.dump();
      const int other = 1 - own;
      EXPECT_EQ(ix["first"][other].get<double>(), 0.0) << plant << out;
      EXPECT_EQ(ix["total"][other].get<double>(), 0.0) << plant << out;
      EXPECT_LE(ix["first_lo"][own].get<double>(), 1.0) << plant << out;
      EXPECT_GE(ix["first_hi"][own].get<double>(), 1.0) << plant << out;
      EXPECT_LE(ix["total_lo"][own].get<double>(), 1.0) << plant << out;
      EXPECT_GE(ix["total_hi"][own].get<double>(), 1.0) << plant << out;
    }
  }
  // The design's points: A, B, and A with each column from B (the Saltelli structure); rho- at
  // every point is the nominal's scaled by led_eh's power (the closed form of a single mode).
  const auto pts = test::csv_rows(test::read_text(dir / "res/uncertainty-design.csv"));
  ASSERT_EQ(pts.size(), 64u);
  const std::string p0 = "emission.sources.led_eh.power_nW", p1 = "emission.sources.led_tm.power_nW";
  for (std::size_t k = 0; k < 16; ++k) {
    const auto &a = pts[k], &b = pts[16 + k], &ab0 = pts[32 + k], &ab1 = pts[48 + k];
    EXPECT_EQ(ab0.at(p0), b.at(p0));
    EXPECT_EQ(ab0.at(p1), a.at(p1));
    EXPECT_EQ(ab1.at(p1), b.at(p1));
    EXPECT_EQ(ab1.at(p0), a.at(p0));
  }
  const json plant = json::parse(test::read_text(dir / "res/plant.json"));
  ASSERT_NE(test::read_text(dir / "res/emission.toml").find("[sources.led_eh]\npower_nW = 105.0"), std::string::npos);
  const double rho0 = plant["actuator"]["rho_neg_mV_per_s"].get<double>(), power0 = 105.0;
  for (const auto& pt : pts)
    EXPECT_NEAR(std::stod(pt.at("planar_rho_neg_mV_per_s")), rho0 * std::stod(pt.at(p0)) / power0, 1e-9 * rho0);
  // Every steady-error index equals the estimators' formulas on the design's raw values.
  int checked = 0;
  for (const char* pl : {"planar", "field"})
    for (const auto& [name, ix] : sj[pl].items()) {
      const std::string suffix = ".steady_error_max_mV";
      if (name.size() < suffix.size() || name.compare(name.size() - suffix.size(), suffix.size(), suffix) != 0 || ix.contains("undefined")) continue;
      std::vector<double> f;
      for (const auto& pt : pts) f.push_back(std::stod(pt.at(std::string(pl) + "_" + name)));
      for (std::size_t i = 0; i < 2; ++i) {
        const auto [s, st] = indices_by_hand(f, 16, i);
        EXPECT_NEAR(ix["first"][i].get<double>(), s, 1e-9 + 1e-9 * std::abs(s)) << pl << " " << name << " input " << i;
        EXPECT_NEAR(ix["total"][i].get<double>(), st, 1e-9 + 1e-9 * std::abs(st)) << pl << " " << name << " input " << i;
      }
      ++checked;
    }
  EXPECT_GE(checked, 2) << sj.dump();
  // The table, the figure and the report.
  const auto rows = test::csv_rows(test::read_text(dir / "res/sensitivity.csv"));
  bool smc = false;
  for (const auto& row : rows) smc |= row.at("output") == "smc.steady_error_max_mV" && row.at("input") == p1;
  EXPECT_TRUE(smc);
  EXPECT_TRUE(std::filesystem::exists(dir / "res/figures/sensitivity.png") || r.err.find("matplotlib") != std::string::npos);
  const std::string md = test::read_text(dir / "res/report.md");
  EXPECT_NE(md.find("### Which inputs matter: Sobol indices"), std::string::npos);
  EXPECT_NE(md.find("`smc.steady_error_max_mV` | `emission.sources.led_tm.power_nW`"), std::string::npos) << md;
  EXPECT_TRUE(std::filesystem::exists(dir / "res/sensitivity.json"));
  EXPECT_FALSE(std::filesystem::exists(dir / "res/.uncertainty-design"));
}

TEST(CliSensitivity, BadTablesAreRefusedBeforeAnythingRuns) {
  const auto dir = test::temp_dir("sensitivity-bad");
  test::write_text(dir / "study.toml", "[trace]\nphotons = 2000\n");
  auto r = test::run("sensitivity study.toml --out res", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("has no [uncertainty] table"), std::string::npos) << r.err;
  // 30000 rows of two inputs: 120000 plant evaluations, above the bound (indices = false in the table).
  std::string big = kStudy;
  big.replace(big.find("samples = 16"), 12, "samples = 30000");
  test::write_text(dir / "study.toml", big);
  r = test::run("sensitivity study.toml --out res", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("study.toml:14:11: uncertainty.samples: with Sobol indices, samples x (inputs + 2) is at most 100000"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "res"));
  // A design point that makes the emission config invalid (a power below zero), found before
  // anything runs.
  std::string neg = kStudy;
  neg.replace(neg.find("min = 60.0"), 10, "min = -60.0");
  test::write_text(dir / "study.toml", neg);
  r = test::run("sensitivity study.toml --out res", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("makes the emission config invalid"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "res"));
}
