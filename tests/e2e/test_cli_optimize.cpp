// The real binary: `photocharge optimize`. A one-parameter optimum on the default sensor (the
// elevation of led_tm that puts most of its light on the TM) against a dense sweep of the same
// study (every evaluation is a sweep point: the same seed gives the same row), an active
// constraint, the same answers for any thread count, bad tables refused with their position.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {
const char* kBase =
    "[trace]\nphotons = 20000\nseed = 4\n"
    "[field]\ntransport = \"planar\"\n"
    "[scenarios]\nlinear = []\nphotoemission = []\n";

const char* kParameter =
    "[[optimize.parameter]]\nparameter = \"geometry.sources[led_tm].elevation_deg\"\nmin = 4.0\nmax = 60.0\nstart = 18.0\n";

double d(const std::map<std::string, std::string>& r, const std::string& k) { return std::stod(r.at(k)); }
}  // namespace

TEST(CliOptimize, AnElevationOptimumIsTheDenseSweepsBestInAThirdOfItsEvaluations) {
  const auto dir = test::temp_dir("optimize");
  // The dense sweep: 4..60 degrees in steps of 2 (29 points), the same photons and seed.
  std::string values;
  for (int e = 4; e <= 60; e += 2) values += (values.empty() ? "" : ", ") + std::to_string(e) + ".0";
  test::write_text(dir / "sweep.toml", std::string(kBase) + "[sweeps]\nphotons = 20000\n[[sweep]]\nparameter = \"geometry.sources[led_tm].elevation_deg\"\nvalues = [" + values + "]\n");
  auto r = test::run("run sweep.toml --out sweep --figures none --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto sweep = test::csv_rows(test::read_text(dir / "sweep/sweep/sweep.csv"));
  ASSERT_EQ(sweep.size(), 29u);
  std::size_t best = 0;
  for (std::size_t k = 0; k < sweep.size(); ++k)
    if (d(sweep[k], "led_tm.tm_absorbed") > d(sweep[best], "led_tm.tm_absorbed")) best = k;
  const double step = 2.0, x_sweep = d(sweep[best], "geometry.sources[led_tm].elevation_deg");
  ASSERT_GT(x_sweep, 4.0);  // an interior optimum
  ASSERT_LT(x_sweep, 60.0);

  test::write_text(dir / "study.toml", std::string(kBase) + "[optimize]\nobjective = \"led_tm.tm_absorbed\"\nphotons = 20000\nmax_evaluations = 9\n" + kParameter +
                                           "tolerance = 1.0\n");
  r = test::run("optimize study.toml --out opt --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json oj = json::parse(test::read_text(dir / "opt/optimize.json"));
  EXPECT_LE(oj["evaluations"].get<int>(), 29 / 3);
  const double x = oj["optimum"]["x"][0].get<double>(), f = oj["optimum"]["objective"].get<double>();
  EXPECT_LE(std::abs(x - x_sweep), step) << "optimum " << x << " deg, the sweep's best " << x_sweep << " deg";
  // Not worse than the sweep's best beyond the two Monte Carlo errors.
  const double fs = d(sweep[best], "led_tm.tm_absorbed"), es = d(sweep[best], "led_tm.tm_stderr");
  EXPECT_GE(f, fs - 3 * std::hypot(es, oj["optimum"]["objective_stderr"].get<double>()));
  // Every evaluation is a sweep point: the start (18 deg) has the sweep's row at 18 deg, bit for bit.
  const auto hist = test::csv_rows(test::read_text(dir / "opt/history.csv"));
  ASSERT_EQ(hist.size(), oj["evaluations"].get<std::size_t>());
  EXPECT_EQ(hist[0].at("geometry.sources[led_tm].elevation_deg"), "18");
  EXPECT_EQ(hist[0].at("led_tm.tm_absorbed"), sweep[7].at("led_tm.tm_absorbed"));
  EXPECT_EQ(hist[0].at("rho_pos_mV_per_s"), sweep[7].at("rho_pos_mV_per_s"));
  // best_objective never falls; the optimum is the best row.
  for (std::size_t k = 1; k < hist.size(); ++k) EXPECT_GE(d(hist[k], "best_objective"), d(hist[k - 1], "best_objective"));
  EXPECT_EQ(d(hist.back(), "best_objective"), f);
  // The optimum's own folder holds its design: its absorption table gives the recorded objective.
  const json aj = json::parse(test::read_text(dir / "opt/optimum/absorption.json"));
  bool found = false;
  for (const auto& s : aj["sources"])
    if (s["name"] == "led_tm") {
      found = true;
      EXPECT_NEAR(s["test_mass_absorbed"].get<double>(), f, 1e-9);
    }
  EXPECT_TRUE(found);
  EXPECT_TRUE(std::filesystem::exists(dir / "opt/start/plant.json"));
  EXPECT_TRUE(std::filesystem::exists(dir / "opt/figures/convergence.png") || r.err.find("matplotlib") != std::string::npos);
  const std::string md = test::read_text(dir / "opt/report.md");
  EXPECT_NE(md.find("| `geometry.sources[led_tm].elevation_deg` | 18 |"), std::string::npos) << md;
  EXPECT_NE(md.find("The optimum moves the objective by"), std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(dir / "opt/report.html"));
}

TEST(CliOptimize, AnActiveConstraintBoundsTheOptimumAndTheNumbersDoNotDependOnThreads) {
  const auto dir = test::temp_dir("optimize-constraint");
  // Maximise led_tm's TM share with that share held at most 0.70: the optimum sits on the
  // constraint (the share rises through 0.70 between 20 and 28 degrees).
  test::write_text(dir / "study.toml", std::string(kBase) + "[optimize]\nobjective = \"led_tm.tm_absorbed\"\nphotons = 20000\nmax_evaluations = 20\n" + kParameter +
                                           "tolerance = 0.1\n[[optimize.constraint]]\nquantity = \"led_tm.tm_absorbed\"\nmax = 0.70\n");
  auto r = test::run("optimize study.toml --out one --threads 1 --figures none", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json oj = json::parse(test::read_text(dir / "one/optimize.json"));
  EXPECT_EQ(oj["algorithm"], "cobyla");
  const double f = oj["optimum"]["objective"].get<double>();
  EXPECT_LE(f, 0.70);
  EXPECT_GE(f, 0.69);
  const auto hist = test::csv_rows(test::read_text(dir / "one/history.csv"));
  bool infeasible = false;
  for (const auto& h : hist) {
    const bool over = d(h, "constraint_0_value") > 0.70;
    EXPECT_EQ(h.at("feasible"), over ? "no" : "yes");
    infeasible |= over;
  }
  EXPECT_TRUE(infeasible);  // the search crossed the constraint and came back
  // Two threads: the same evaluations, value for value (the wall times aside).
  r = test::run("optimize study.toml --out two --threads 2 --figures none", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto hist2 = test::csv_rows(test::read_text(dir / "two/history.csv"));
  ASSERT_EQ(hist2.size(), hist.size());
  for (std::size_t k = 0; k < hist.size(); ++k) {
    auto a = hist[k], b = hist2[k];
    a.erase("wall_s");
    b.erase("wall_s");
    EXPECT_EQ(a, b) << "evaluation " << k;
  }
}

// A robust objective over one uniform power: rho- is proportional to led_eh's power, so at every
// evaluation the worst sample's rho- is the nominal's times the smallest sampled power over the
// nominal power, and the 0.2 quantile the nominal's times the powers' 0.2 quantile (type 7).
TEST(CliOptimize, ARobustObjectiveIsTheClosedFormOverTheSamples) {
  const auto dir = test::temp_dir("optimize-robust");
  const std::string study = std::string(kBase) +
                            "[uncertainty]\nsamples = 32\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\n"
                            "distribution = \"uniform\"\nmin = 73.5\nmax = 105.0\n"
                            "[optimize]\nobjective = \"rho_neg_mV_per_s\"\nphotons = 20000\nmax_evaluations = 4\n"
                            "[[optimize.parameter]]\nparameter = \"geometry.sources[led_eh].elevation_deg\"\nmin = 70.0\nmax = 80.0\nstart = 78.0\n";
  for (const char* mode : {"worst", "quantile"}) {
    std::string text = study;
    text.insert(text.find("max_evaluations"), std::string("robust = \"") + mode + "\"\n" + (std::string(mode) == "quantile" ? "robust_quantile = 0.2\n" : ""));
    test::write_text(dir / "study.toml", text);
    const auto r = test::run(std::string("optimize study.toml --out ") + mode + " --threads 2 --figures none", dir);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(r.err.find("taken at nominal inputs"), std::string::npos) << r.err;
    const auto samples = test::csv_rows(test::read_text(dir / mode / "start/uncertainty-samples.csv"));
    ASSERT_EQ(samples.size(), 32u);
    std::vector<double> p;
    for (const auto& s : samples) p.push_back(d(s, "emission.sources.led_eh.power_nW"));
    std::sort(p.begin(), p.end());
    double factor = p.front() / 105.0;
    if (std::string(mode) == "quantile") {
      const double h = 0.2 * (static_cast<double>(p.size()) - 1);
      const auto lo = static_cast<std::size_t>(std::floor(h));
      factor = (p[lo] + (h - static_cast<double>(lo)) * (p[lo + 1] - p[lo])) / 105.0;
    }
    const auto hist = test::csv_rows(test::read_text(dir / mode / "history.csv"));
    ASSERT_GE(hist.size(), 2u);
    for (const auto& h : hist) EXPECT_NEAR(d(h, "objective"), d(h, "nominal_objective") * factor, 1e-9 * d(h, "nominal_objective") + 1e-12) << mode;
    const json oj = json::parse(test::read_text(dir / mode / "optimize.json"));
    EXPECT_EQ(oj["robust"], mode);
    EXPECT_NE(test::read_text(dir / mode / "report.md").find("The objective is robust"), std::string::npos);
  }
}

TEST(CliOptimize, BadTablesAreRefusedWithTheirPlace) {
  const auto dir = test::temp_dir("optimize-bad");
  struct Case {
    std::string table, expect;
  };
  const std::vector<Case> cases = {
      {"[optimize]\nobjective = \"led_tm.tm_absorbed\"\n" + std::string(kParameter) + "algorithm = \"bobyqa\"\n", ""},  // algorithm in the parameter table
      {"[optimize]\nobjective = \"led_tm.tm_absorbed\"\nalgorithm = \"bobyqa\"\n" + std::string(kParameter), "BOBYQA needs two or more parameters"},
      {"[optimize]\nobjective = \"min(led_tm.tm_absorbed)\"\n" + std::string(kParameter), "needs two or more quantities"},
      {"[optimize]\nobjective = \"led tm\"\n" + std::string(kParameter), "is not a quantity name"},
      {"[optimize]\nobjective = \"led_tm.tm_absorbed\"\n[[optimize.parameter]]\nparameter = \"geometry.sources[led_tm].elevation_deg\"\nmin = 4.0\nmax = 60.0\nstart = 70.0\n",
       "must lie in [min, max]"},
      {"[optimize]\nobjective = \"led_tm.tm_absorbed\"\n", "needs at least one [[optimize.parameter]]"},
      {"[optimize]\nobjective = \"led_tm.tm_absorbed\"\ngoal = \"up\"\n" + std::string(kParameter), "must be \"maximise\" or \"minimise\""},
      {"[optimize]\nobjective = \"led_tm.tm_absorbed\"\nmax_evaluations = 0\n" + std::string(kParameter), "must be in [1, 10000]"},
      {"[optimize]\nobjective = \"led_tm.tm_absorbed\"\n" + std::string(kParameter) + "[[optimize.constraint]]\nquantity = \"rho_neg_mV_per_s\"\n",
       "needs min, max or both"},
      {"[optimize]\nobjective = \"led_tm.tm_absorbed\"\n[[optimize.parameter]]\nparameter = \"trace.photons\"\nmin = 1.0\nmax = 2.0\n", "must start with geometry."},
      {"[optimize]\nobjective = \"rho_neg_mV_per_s\"\nrobust = \"worst\"\n" + std::string(kParameter), "the study has no [uncertainty] table"},
      {"[uncertainty]\n[[uncertainty.input]]\nparameter = \"emission.sources.led_eh.power_nW\"\ndistribution = \"normal\"\nmean = 105.0\nsd = 5.0\n"
       "[optimize]\nobjective = \"led_tm.tm_absorbed\"\nrobust = \"worst\"\n" + std::string(kParameter), "a robust objective combines rho_pos_mV_per_s"},
      {"[optimize]\nobjective = \"rho_neg_mV_per_s\"\nrobust_quantile = 0.2\n" + std::string(kParameter), "set robust = \"quantile\" too"},
  };
  for (const auto& cs : cases) {
    test::write_text(dir / "study.toml", std::string(kBase) + cs.table);
    const auto r = test::run("optimize study.toml --out res --figures none", dir);
    EXPECT_EQ(r.exit_code, 2) << cs.table << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_NE(r.err.find("photocharge: error: study.toml:"), std::string::npos) << r.err;
    if (!cs.expect.empty()) EXPECT_NE(r.err.find(cs.expect), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "res")) << cs.table;
  }
  // A quantity no evaluation has: named at the objective's place once the start is evaluated,
  // and nothing written.
  test::write_text(dir / "study.toml", std::string(kBase) + "[optimize]\nobjective = \"led_tm.no_such_column\"\nmax_evaluations = 3\n" + kParameter);
  auto r = test::run("optimize study.toml --out res --figures none --threads 2", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("photocharge: error: study.toml:10:13: the objective's quantity 'led_tm.no_such_column' is no column"), std::string::npos) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "res"));
  // A study without [optimize].
  test::write_text(dir / "study.toml", kBase);
  r = test::run("optimize study.toml --out res", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("has no [optimize] table"), std::string::npos) << r.err;
  // A bound the generator refuses is found before anything runs.
  test::write_text(dir / "study.toml", std::string(kBase) + "[optimize]\nobjective = \"led_tm.tm_absorbed\"\n[[optimize.parameter]]\n"
                                                           "parameter = \"geometry.sources[led_tm].half_angle_deg\"\nmin = -5.0\nmax = 10.0\n");
  r = test::run("optimize study.toml --out res", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("the optimisation bound or start geometry.sources[led_tm].half_angle_deg = -5 is invalid"), std::string::npos) << r.err;
}
