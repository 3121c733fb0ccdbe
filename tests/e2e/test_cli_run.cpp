// The real binary: a reduced end-to-end study and a two-point sweep; the chain must be consistent
// and the report's numbers must be the stage files' numbers.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
#include <set>
#include <sstream>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {
std::string pct(double f) {
  char b[32];
  std::snprintf(b, sizeof b, "%.2f", 100 * f);
  return b;
}
std::string g3(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.3g", v);
  return b;
}

/// The report's "| rho+ mV/s | <planar> | <field ± error> |" rows: the field plant's rho with its
/// Monte Carlo error e sigma_rate / C_T, sigma_rate the chosen mode's traced error at V_TM = 0
/// (rates.csv), to the digits that error warrants.
void expect_field_rhos_quoted(const std::string& report, const std::filesystem::path& res, const json& plant, const json& fplant) {
  const std::string rates = test::read_text(res / "electrons/rates.csv");
  for (const char* sign : {"pos", "neg"}) {
    const json& mode = fplant["actuator"][sign[0] == 'p' ? "positive_mode" : "negative_mode"];
    ASSERT_TRUE(mode.is_object()) << fplant["actuator"].dump();
    const std::string row = mode["source"].get<std::string>() + (mode["bias_V"].get<double>() > 0 ? " +," : " -,");
    double stderr_e_per_s = -1;
    for (const auto& line : test::lines(rates))
      if (line.rfind(row, 0) == 0 && std::stod(test::split(line, ',')[3]) == 0.0) stderr_e_per_s = std::stod(test::split(line, ',')[5]);
    ASSERT_GT(stderr_e_per_s, 0) << row;
    const double err_mV = 1.602176634e-19 * stderr_e_per_s / (fplant["capacitance_pF"].get<double>() * 1e-12) / 1e-3;
    const std::string key = std::string("rho_") + sign + "_mV_per_s";
    EXPECT_TRUE(test::quotes_with_error(report, fplant["actuator"][key].get<double>(), err_mV,
                                        std::string("| rho") + (sign[0] == 'p' ? "+" : "-") + " mV/s | " + g3(plant["actuator"][key].get<double>()) + " | "))
        << key;
  }
}
const char* kStudy =
    "[trace]\nphotons = 20000\nseed = 2\n"
    "[emission]\nbias_V = [-1.0, 0.0, 1.0]\nvtm_min_V = -2.0\nvtm_step_V = 0.01\nvtm_max_V = 2.0\n"
    "[scenarios]\nduration_s = 60.0\nhold_s = 10.0\n"
    "[field]\nelectrons = 3000\nvtm_min_V = -1.0\nvtm_step_V = 0.5\nvtm_max_V = 1.0\n"
    "[[sweep]]\nparameter = \"geometry.sources[led_tm].elevation_deg\"\nvalues = [15.0, 25.0]\nphotons = 5000\nduration_s = 20.0\n";
}  // namespace

TEST(CliRun, ReducedStudyIsConsistentAndItsReportQuotesTheStageFiles) {
  const auto dir = test::temp_dir("run");
  test::write_text(dir / "study.toml", kStudy);
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("report: res/report.md"), std::string::npos) << r.err;
  const auto res = dir / "res";
  for (const char* f : {"sensor/sensor.toml", "absorption.json", "absorption-map.ply", "map/map.json", "map/density.npy", "absorption.csv", "absorption.md", "emission/curves.csv", "emission/equilibria.json",
                        "emission/switching.csv", "plant.json", "plant-coupled.json", "plant-decoupled.json", "capacitance.json", "study.json", "report.md", "sweep/sweep.csv", "sim/normal/metrics.json",
                        "sim/sensor-variation/timeseries.csv"})
    EXPECT_TRUE(std::filesystem::exists(res / f)) << f;
  const std::string report = test::read_text(res / "report.md");
  // The self-contained page: every figure (palette PNGs), three.js and the view's data deflated,
  // within 2 MB (the default study's page is measured in docs/performance.md).
  ASSERT_TRUE(std::filesystem::exists(res / "report.html"));
  EXPECT_LE(std::filesystem::file_size(res / "report.html"), 2000000u);
  const json abs = json::parse(test::read_text(res / "absorption.json"));
  for (const auto& s : abs["sources"]) {
    EXPECT_NE(report.find("| " + s["name"].get<std::string>() + " | " + pct(s["test_mass_absorbed"].get<double>())), std::string::npos)
        << s["name"];
    EXPECT_NE(report.find(pct(s["housing_absorbed"].get<double>())), std::string::npos);
  }
  // PLANT.json's rates equal the discharge curve at the operating point (0 V).
  const json plant = json::parse(test::read_text(res / "plant.json"));
  std::istringstream csv(test::read_text(res / "emission/curves.csv"));
  std::string line;
  std::getline(csv, line);
  int matched = 0;
  while (std::getline(csv, line)) {
    std::stringstream ls(line);
    std::string src, b, v, rate;
    std::getline(ls, src, ',');
    std::getline(ls, b, ',');
    std::getline(ls, v, ',');
    std::getline(ls, rate, ',');
    if (std::stod(v) != 0.0) continue;
    for (const auto& m : plant["modes"])
      if (m["source"] == src && m["bias_V"].get<double>() == std::stod(b)) {
        EXPECT_NEAR(m["rate_e_per_s"].get<double>(), std::stod(rate), 1e-8 * std::abs(std::stod(rate)));
        EXPECT_NE(report.find(g3(m["rate_e_per_s"].get<double>())), std::string::npos);
        ++matched;
      }
  }
  EXPECT_EQ(matched, 4);
  // The field capacitance: in the report beside the parallel-plate estimate and LPF's 34.2 pF, and
  // the actuator with the decoupled and the coupled TM side by side.
  const json cap = json::parse(test::read_text(res / "capacitance.json"));
  EXPECT_TRUE(test::quotes_with_error(report, cap["C_T_pF"].get<double>(), cap["C_T_stderr_pF"].get<double>(), "C_T = ")) << report;
  EXPECT_NE(report.find("parallel-plate estimate " + g3(cap["parallel_plate_pF"].get<double>())), std::string::npos);
  EXPECT_NE(report.find("34.2 pF"), std::string::npos);
  const json coupled = json::parse(test::read_text(res / "plant-coupled.json"));
  const json decoupled = json::parse(test::read_text(res / "plant-decoupled.json"));
  EXPECT_EQ(coupled["tm_coupling"]["mode"], "capacitive");
  EXPECT_EQ(decoupled["tm_coupling"]["mode"], "none");
  EXPECT_NEAR(coupled["capacitance_pF"].get<double>(), cap["C_T_pF"].get<double>(), 1e-9);
  // No [emission] config: the sensor's own physics (its C_T, the TM coupled to the electrodes).
  EXPECT_EQ(plant["tm_coupling"]["mode"], "capacitive");
  EXPECT_NEAR(plant["capacitance_pF"].get<double>(), cap["C_T_pF"].get<double>(), 1e-9);
  EXPECT_EQ(plant["actuator"], coupled["actuator"]);
  EXPECT_NE(report.find("| rho+ mV/s | " + g3(decoupled["actuator"]["rho_pos_mV_per_s"].get<double>()) + " | " +
                        g3(coupled["actuator"]["rho_pos_mV_per_s"].get<double>()) + " |"),
            std::string::npos);
  EXPECT_NE(report.find("## Warnings"), std::string::npos);
  // Both columns are what linearize computes from the run's files with the paper's emission
  // values and either coupling.
  std::string paper = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml");
  paper.erase(paper.find("tm_capacitance_pF"), paper.find('\n', paper.find("tm_capacitance_pF")) - paper.find("tm_capacitance_pF"));
  test::write_text(dir / "none.toml", paper);
  const std::string coupling = "tm_coupling = \"none\"";
  test::write_text(dir / "capacitive.toml", paper.replace(paper.find(coupling), coupling.size(), "tm_coupling = \"capacitive\""));
  for (const auto& [mode, expected] : {std::pair<std::string, const json*>{"none", &decoupled}, {"capacitive", &coupled}}) {
    SCOPED_TRACE(mode);
    const auto lr = test::run("linearize res/absorption.json --config " + mode + ".toml --capacitance res/capacitance.json --out lin-" + mode + ".json", dir);
    ASSERT_EQ(lr.exit_code, 0) << lr.err;
    const json lin = json::parse(test::read_text(dir / ("lin-" + mode + ".json")));
    EXPECT_EQ(lin["actuator"], (*expected)["actuator"]);
    EXPECT_EQ(lin["tm_coupling"]["mode"], mode);
  }
  // Closed-loop numbers in the report are the metrics files' (the sensor's scenarios on both plants).
  for (const std::string sc : {"normal", "variation", "sensor-normal", "sensor-variation", "sensor-disturbance-noisy", "field:sensor-normal",
                               "field:sensor-variation", "field:sensor-disturbance-noisy"}) {
    const bool field = sc.rfind("field:", 0) == 0;
    const json m = json::parse(test::read_text(res / (field ? "sim-field" : "sim") / sc.substr(field ? 6 : 0) / "metrics.json"));
    for (const auto& c : m["controllers"]) {
      const std::string row = "| " + sc.substr(field ? 6 : 0) + " | " + c["name"].get<std::string>() + " | " +
                              (c["steady_error_max_mV"].is_number() ? g3(c["steady_error_max_mV"].get<double>()) : "-") + " | " +
                              (c["steady_error_rms_mV"].is_number() ? g3(c["steady_error_rms_mV"].get<double>()) : "-") + " |";
      EXPECT_NE(report.find(row), std::string::npos) << row;
    }
  }
  // The field transport beside the planar one: its files, the plant `linearize` builds from the
  // study's own emission-field.toml, and the report's side-by-side rows from those files.
  for (const char* f : {"field/field.json", "field/field.vtu", "electrons/electrons.json", "electrons/rates.csv", "electrons/fates.md",
                        "emission-field.toml", "emission-field/curves.csv", "plant-field.json", "sim-field/sensor-normal/metrics.json"})
    EXPECT_TRUE(std::filesystem::exists(res / f)) << f;
  EXPECT_TRUE(std::filesystem::exists(res / "sim-field/sensor-normal-noisy/metrics.json")) << "every sensor scenario runs on the field plant";
  const json fplant = json::parse(test::read_text(res / "plant-field.json"));
  {
    const auto lr = test::run("linearize res/absorption.json --config res/emission-field.toml --capacitance res/capacitance.json --out lin-field.json", dir);
    ASSERT_EQ(lr.exit_code, 0) << lr.err;
    const json lin = json::parse(test::read_text(dir / "lin-field.json"));
    EXPECT_EQ(lin["actuator"], fplant["actuator"]);
  }
  EXPECT_NE(report.find("## Photoelectrons through the field: planar and field transport side by side"), std::string::npos);
  expect_field_rhos_quoted(report, res, plant, fplant);
  {
    // Each mode's traced rate at V_TM = 0 with its error, as rates.csv has it, and the plant's rate equal to it.
    std::istringstream rc(test::read_text(res / "electrons/rates.csv"));
    std::string l;
    std::getline(rc, l);
    int rows = 0;
    while (std::getline(rc, l)) {
      std::vector<std::string> c;
      std::stringstream ls(l);
      for (std::string x; std::getline(ls, x, ',');) c.push_back(x);
      ASSERT_EQ(c.size(), 8u) << l;  // the study's field names its coarse resolution: the discretisation column
      if (std::stod(c[3]) != 0.0) continue;
      EXPECT_NE(report.find(" V, e/s | "), std::string::npos);
      EXPECT_TRUE(test::quotes_with_error(report, std::stod(c[4]), std::stod(c[5]))) << l;
      for (const auto& m : fplant["modes"])
        if (m["source"] == c[1] && m["bias_V"].get<double>() == std::stod(c[2])) {
          EXPECT_NEAR(m["rate_e_per_s"].get<double>(), std::stod(c[4]), 1e-9 * std::abs(std::stod(c[4])) + 1e-9) << l;
          ++rows;
        }
    }
    EXPECT_EQ(rows, 4);
  }
  {
    // The estimator the field column used, and its gain over the counts, as electrons.json has them.
    const json ej = json::parse(test::read_text(res / "electrons/electrons.json"));
    ASSERT_EQ(ej["control"], "planar");
    double lo = 1e300, hi = 0;
    for (const auto& m : ej["modes"]) {
      lo = std::min(lo, m["variance_reduction"].get<double>());
      hi = std::max(hi, m["variance_reduction"].get<double>());
    }
    EXPECT_GT(lo, 1.0) << "the planar control shrinks every mode's variance";
    EXPECT_NE(report.find("corrected by the planar model's escape"), std::string::npos);
    EXPECT_NE(report.find("the control makes their variance " + g3(lo) + " to " + g3(hi) + " times smaller than the counts' alone"), std::string::npos);
  }
  for (const char* sc : {"sensor-normal", "sensor-variation", "sensor-disturbance"}) {
    const json a = json::parse(test::read_text(res / "sim" / sc / "metrics.json"));
    const json b = json::parse(test::read_text(res / "sim-field" / sc / "metrics.json"));
    for (std::size_t i = 0; i < a["controllers"].size(); ++i) {
      auto v = [](const json& c) { return c["steady_error_max_mV"].is_number() ? g3(c["steady_error_max_mV"].get<double>()) : std::string("-"); };
      const std::string row = std::string("| ") + sc + " | " + a["controllers"][i]["name"].get<std::string>() + " | " + v(a["controllers"][i]) + " | " +
                              v(b["controllers"][i]) + " |";
      EXPECT_NE(report.find(row), std::string::npos) << row;
    }
  }
  {
    const json ej = json::parse(test::read_text(res / "electrons/electrons.json"));
    for (const auto& rule : ej["sign_rule"]["sources"]) {
      const std::string verdict = std::string("the rule ") + (rule["field_holds"].get<bool>() ? "holds" : "does not hold") + " on this sensor through the field";
      EXPECT_NE(report.find(verdict), std::string::npos) << verdict;
    }
    // The rule is tested for exactly the sources that light mostly the housing (by absorbed light,
    // absorption.json), each with its shares in the report.
    const json aj = json::parse(test::read_text(res / "absorption.json"));
    std::set<std::string> housing_lit, tested;
    for (const auto& src : aj["sources"])
      if (src["housing_absorbed"].get<double>() > src["test_mass_absorbed"].get<double>()) housing_lit.insert(src["name"].get<std::string>());
    for (const auto& rule : ej["sign_rule"]["sources"]) {
      tested.insert(rule["source"].get<std::string>());
      EXPECT_NE(report.find(rule["source"].get<std::string>() + " lights mostly the housing (" + pct(rule["housing_absorbed"].get<double>()) +
                            " % of its light is absorbed there"),
                std::string::npos);
    }
    EXPECT_EQ(tested, housing_lit);
    EXPECT_NE(report.find("conserved to " + g3(ej["energy"]["max_error_eV"].get<double>()) + " eV"), std::string::npos);
  }
  // The sweep table: a header and two points.
  std::istringstream sw(test::read_text(res / "sweep/sweep.csv"));
  int rows = 0;
  for (std::string l; std::getline(sw, l);) ++rows;
  EXPECT_EQ(rows, 3);
  const json study = json::parse(test::read_text(res / "study.json"));
  EXPECT_EQ(study["trace"]["seed"], 2);
  EXPECT_GT(study["stages"].size(), 5u);
  // One worker thread instead of all cores: the same numbers (every simulation is serial, the
  // trace is reduced in chunk order).
  const auto r1 = test::run("run study.toml --out res1 --threads 1", dir);
  ASSERT_EQ(r1.exit_code, 0) << r1.err;
  for (const auto& e : std::filesystem::directory_iterator(res / "sim")) {
    const auto name = e.path().filename();
    SCOPED_TRACE(name.string());
    EXPECT_EQ(test::read_text(e.path() / "timeseries.csv"), test::read_text(dir / "res1/sim" / name / "timeseries.csv"));
    const json a = json::parse(test::read_text(e.path() / "metrics.json"));
    const json b = json::parse(test::read_text(dir / "res1/sim" / name / "metrics.json"));
    EXPECT_EQ(a["controllers"], b["controllers"]);
  }
  EXPECT_EQ(abs["sources"], json::parse(test::read_text(dir / "res1/absorption.json"))["sources"]);
  // The field transport too: the same traced rates and the same closed loops on one thread.
  EXPECT_EQ(test::read_text(res / "electrons/rates.csv"), test::read_text(dir / "res1/electrons/rates.csv"));
  for (const auto& e : std::filesystem::directory_iterator(res / "sim-field"))
    EXPECT_EQ(test::read_text(e.path() / "timeseries.csv"), test::read_text(dir / "res1/sim-field" / e.path().filename() / "timeseries.csv")) << e.path();
  // The scenario files are the run's record: the study reads them back through the reader that
  // `simulate` uses, so simulating a recorded file reproduces the study's numbers bit for bit.
  int replayed = 0;
  for (const auto& e : std::filesystem::directory_iterator(res / "scenarios")) {
    const std::string name = e.path().stem().string();
    SCOPED_TRACE(name);
    const auto rr = test::run("simulate res/scenarios/" + name + ".toml --out replay-" + name, dir);
    ASSERT_EQ(rr.exit_code, 0) << rr.err;
    EXPECT_EQ(test::read_text(dir / ("replay-" + name) / "timeseries.csv"), test::read_text(res / "sim" / name / "timeseries.csv"));
    const json a = json::parse(test::read_text(res / "sim" / name / "metrics.json"));
    const json b = json::parse(test::read_text(dir / ("replay-" + name) / "metrics.json"));
    EXPECT_EQ(a["controllers"], b["controllers"]);
    ++replayed;
  }
  EXPECT_GE(replayed, 5);
  // Figures exist when matplotlib does (Debian's python3-matplotlib is in scripts/setup).
  if (std::system("/usr/bin/python3 -c 'import matplotlib' >/dev/null 2>&1") == 0) {
    for (const char* f : {"fig2_discharge_curves.png", "fig3_4_switching.png", "absorption_bars.png", "map_led_tm.png", "map_led_eh_linear.png", "map_total.png",
                          "closed_loop_variation.png", "fig7_variation.png", "sweep.png"})
      EXPECT_TRUE(std::filesystem::exists(res / "figures" / f)) << f;
  }
  std::filesystem::remove_all(dir);
}

TEST(CliRun, ScenarioListsNameTheScenariosToRun) {
  // The README's form: [scenarios] linear = [...], photoemission = [...] (an empty list runs none).
  const auto dir = test::temp_dir("run-lists");
  const std::string normal = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/paper/normal.toml");
  test::write_text(dir / "mine.toml", normal);
  test::write_text(dir / "study.toml",
                   "[trace]\nphotons = 5000\n[scenarios]\nlinear = [\"mine.toml\"]\nphotoemission = []\nduration_s = 30.0\nhold_s = 5.0\n"
                   "[field]\ntransport = \"planar\"\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_TRUE(std::filesystem::exists(dir / "res/sim/mine/metrics.json"));
  std::size_t n = 0;
  for (const auto& e : std::filesystem::directory_iterator(dir / "res/sim")) n += e.is_directory();
  EXPECT_EQ(n, 1u);
  const std::string report = test::read_text(dir / "res/report.md");
  EXPECT_NE(report.find("| mine | dosmc |"), std::string::npos);
  // Every sentence is about what ran: no other scenario, no noise, MRAC or sensor-plant text.
  for (const char* other : {"normal", "variation", "disturbance", "noisy", "mrac", "sensor-", "-saturated", "This sensor's plant"})
    EXPECT_EQ(report.find(other), std::string::npos) << other;
  EXPECT_NE(report.find("The paper's plant"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(CliRun, ListScenariosNamesEveryBuiltInScenarioWithItsDuration) {
  const auto r = test::run("run --list-scenarios", test::temp_dir("run-list"));
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* n : {"normal", "variation", "disturbance", "normal-noisy", "mrac", "mrac-noisy", "sensor-normal", "sensor-variation",
                        "sensor-disturbance", "sensor-normal-noisy", "sensor-disturbance-saturated"})
    EXPECT_NE(r.out.find("\n  " + std::string(n) + " "), std::string::npos) << n;
  // The paper's scenarios run 9000 s (examples/paper/normal.toml [simulation] duration_s).
  EXPECT_NE(r.out.find("  normal                            9000 s; controllers pid smc dosmc\n"), std::string::npos) << r.out;
}

TEST(CliRun, BadStudyFilesGiveOneLineAndExit2) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"[trace]\nphotons = 0\n", "photons: must be in 1..1e12"},
      {"[ensemble]\nseeds = 0\n", "ensemble.seeds: must be in 1..100000"},
      {"[ensemble]\nseeds = 4\nthreads = 2\n", "unknown key 'ensemble.threads'"},
      {"[trace]\nphotonz = 10\n", "unknown key 'trace.photonz'"},
      {"[[sweep]]\nparameter = \"laser.power\"\nvalues = [1.0]\n", "must start with geometry."},
      {"[geometry]\nconfig = \"missing.toml\"\n", "missing.toml"},
      {"[scenarios]\nlinear = [1.0]\n", "scenarios.linear: expected a string"},
      {"[scenarios]\nlinear = \"a.toml\"\n", "scenarios.linear: expected an array of strings"},
      {"[[sweep]]\nparameter = \"emission.photoemission.work_function_eV\"\nvalues = []\n", "'values' must be a non-empty array"},
      {"[scenarios]\nphotoemission = [\"sensor-nromal\"]\n",
       "'sensor-nromal' names neither a file nor a built-in photoemission scenario (photocharge run --list-scenarios lists them)"},
      {"[scenarios]\nlinear = [\"sensor-normal\"]\n", "'sensor-normal' names neither a file nor a built-in linear scenario"},
      {"[sweeps]\nrequirement_mV = 0.0\n", "sweeps.requirement_mV: must be in (0, 1e6] mV"},
      {"[sweeps]\nrequirement_mV = nan\n", "sweeps.requirement_mV: must be finite"},
      {"[sweeps]\nrequirement_mV = 2e6\n", "sweeps.requirement_mV: must be in (0, 1e6] mV"},
      {"[field]\ntransport = \"field\"\n", "field.transport: must be \"both\""},
      {"[field]\norder = 3\n", "field.order: must be 1 or 2"},
      {"[field]\nelectrons = 10\n", "field.electrons: must be in 100..1e9"},
      {"[field]\nvtm_step_V = 0.0\n", "need vtm_step_V > 0"},
      {"[field]\nvtm_min_V = nan\n", "field.vtm_min_V: must be finite"},
      {"[field]\nvtm_min_V = 0.5\nvtm_max_V = 1.0\n", "operating_point_V 0 V lies outside the field's V_TM grid"},
      {"[field]\nvtm_min_V = -1.0\nvtm_step_V = 1e-4\nvtm_max_V = 1.0\n", "the V_TM grid must have 2..1001 points"},
      {"[field]\nmax_edge_mm = -1.0\n", "field.max_edge_mm: must be in [0, 1e6] mm"},
      {"[field]\nmax_edge_mm = nan\n", "field.max_edge_mm: must be finite"},
      {"[field]\nelectronz = 1000\n", "unknown key 'field.electronz'"},
  };
  for (const auto& [text, what] : cases) {
    SCOPED_TRACE(text);
    const auto dir = test::temp_dir("run-bad");
    test::write_text(dir / "study.toml", text);
    const auto r = test::run("run study.toml --out res", dir);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(what), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "res/report.md"));
    std::filesystem::remove_all(dir);
  }
}

// A sensor other than the default (a TianQin-like 50 mm TM with 5 mm gaps, generated, then read
// back as an imported mesh): the paper's conditions run on its own plant, and its numbers are not
// the default sensor's.
TEST(CliRun, ANonDefaultSensorRunsThePaperConditionsOnItsOwnPlant) {
  const auto dir = test::temp_dir("run-tq");
  std::string grs = test::run("geometry --print-default-config", dir).out;
  ASSERT_NE(grs.find("size_mm = 46.0"), std::string::npos);
  grs.replace(grs.find("size_mm = 46.0"), 14, "size_mm = 50.0");
  for (const char* g : {"x_mm = 4.0", "y_mm = 2.9", "z_mm = 3.5"}) grs.replace(grs.find(g), std::string(g).size(), std::string(g).substr(0, 7) + "5.0");
  test::write_text(dir / "tq.toml", grs);
  ASSERT_EQ(test::run("geometry --config tq.toml --out tq", dir).exit_code, 0);
  const char* reduced = "[trace]\nphotons = 20000\nseed = 2\n[emission]\nbias_V = [-1.0, 1.0]\n[scenarios]\nduration_s = 60.0\nhold_s = 10.0\nlinear = []\n"
                        "[field]\ntransport = \"planar\"\n";
  test::write_text(dir / "tq-study.toml", std::string("[geometry]\nsensor = \"tq/sensor.toml\"\n") + reduced);
  test::write_text(dir / "lpf-study.toml", reduced);
  auto r = test::run("run tq-study.toml --out tqres", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("run lpf-study.toml --out lpfres", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json cap_tq = json::parse(test::read_text(dir / "tqres/capacitance.json"));
  const json cap_lpf = json::parse(test::read_text(dir / "lpfres/capacitance.json"));
  EXPECT_LT(cap_tq["parallel_plate_pF"].get<double>(), cap_lpf["parallel_plate_pF"].get<double>());  // 6 eps0 a^2 / g: smaller
  int compared = 0;
  for (const char* sc : {"sensor-normal", "sensor-variation", "sensor-disturbance"}) {
    const json a = json::parse(test::read_text(dir / "tqres/sim" / sc / "metrics.json"));
    const json b = json::parse(test::read_text(dir / "lpfres/sim" / sc / "metrics.json"));
    EXPECT_EQ(a["plant"], "photoemission");
    for (std::size_t k = 0; k < a["controllers"].size(); ++k) {
      const json &x = a["controllers"][k]["steady_error_rms_mV"], &y = b["controllers"][k]["steady_error_rms_mV"];
      if (x.is_number() && y.is_number()) {
        EXPECT_NE(x.get<double>(), y.get<double>()) << sc;
        ++compared;
      }
    }
  }
  EXPECT_GE(compared, 6);
  const std::string report = test::read_text(dir / "tqres/report.md");
  EXPECT_NE(report.find("This sensor's plant (photoemission model of `"), std::string::npos);
  EXPECT_NE(report.find("tq/sensor.toml"), std::string::npos);
  EXPECT_EQ(report.find("The paper's plant"), std::string::npos);  // no linear scenario ran
  std::filesystem::remove_all(dir);
}

TEST(CliRun, AStudyEnsembleRunsTheNoisyScenariosOverSeedsAndReportsTheirSpread) {
  // [ensemble] seeds = 3 in STUDY.toml: every scenario with noise runs 3 realisations (its own
  // [ensemble] wins); scenarios without noise run once. metrics.json, the report and the
  // scenario file the study records show it; the statistics are those of the realisations.
  const auto dir = test::temp_dir("run-ensemble");
  test::write_text(dir / "quiet.toml", test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/paper/normal.toml"));
  test::write_text(dir / "noisy.toml", test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/paper/normal-noisy.toml"));
  test::write_text(dir / "study.toml",
                   "[trace]\nphotons = 5000\n[scenarios]\nlinear = [\"quiet.toml\", \"noisy.toml\"]\nphotoemission = []\nduration_s = 40.0\n"
                   "hold_s = 10.0\n[ensemble]\nseeds = 3\n[field]\ntransport = \"planar\"\n");
  const auto r = test::run("run study.toml --out res --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto quiet = nlohmann::json::parse(test::read_text(dir / "res/sim/quiet/metrics.json"));
  const auto noisy = nlohmann::json::parse(test::read_text(dir / "res/sim/noisy/metrics.json"));
  EXPECT_FALSE(quiet.contains("ensemble"));
  ASSERT_TRUE(noisy.contains("ensemble"));
  EXPECT_EQ(noisy["ensemble"]["realisations"], 3);
  EXPECT_NE(test::read_text(dir / "res/scenarios/noisy.toml").find("seeds = 3"), std::string::npos);
  // The recorded scenario replays to the same statistics.
  const auto rr = test::run("simulate res/scenarios/noisy.toml --out replay", dir);
  ASSERT_EQ(rr.exit_code, 0) << rr.err;
  const auto replay = nlohmann::json::parse(test::read_text(dir / "replay/metrics.json"));
  EXPECT_EQ(replay["ensemble"]["controllers"].dump(), noisy["ensemble"]["controllers"].dump());
  // Three different realisations: the noise changes the rms error from seed to seed.
  const auto& rms = noisy["ensemble"]["controllers"][0]["metrics"]["steady_error_rms_mV"];
  EXPECT_NE(rms["values"][0], rms["values"][1]);
  EXPECT_GT(rms["std"].get<double>(), 0.0);
  const std::string report = test::read_text(dir / "res/report.md");
  EXPECT_NE(report.find("ensembles of 3 seeds"), std::string::npos);
  char cell[64];
  std::snprintf(cell, sizeof cell, "%.3g ± ", rms["mean"].get<double>());
  EXPECT_NE(report.find(cell), std::string::npos) << cell;
  std::filesystem::remove_all(dir);
}

// A design whose housing emits nothing (its quantum yield 0) has no discharging mode: a finding
// of the study, not an error. run writes its report with the modes found and the scenarios it
// skipped; no output names the run's staging folder; linearize and emission warn.
TEST(CliRun, ADesignWithoutADischargingModeIsReportedNotRefused) {
  const auto dir = test::temp_dir("run-nomode");
  test::write_text(dir / "em.toml",
                   "[photoemission]\nwork_function_eV = 4.2\nquantum_yield.test_mass = 3.1e-5\nquantum_yield.housing = 0.0\n"
                   "[electrodes]\nbias_V = 1.0\n[sources.led_tm]\npower_nW = 25.0\n[sources.led_eh]\npower_nW = 105.0\n");
  test::write_text(dir / "study.toml",
                   "[trace]\nphotons = 20000\nseed = 2\n[emission]\nconfig = \"em.toml\"\nbias_V = [-1.0, 1.0]\n"
                   "[scenarios]\nduration_s = 60.0\nhold_s = 10.0\nlinear = []\n[field]\ntransport = \"planar\"\n");
  auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("no discharging mode"), std::string::npos) << r.err;
  const std::string report = test::read_text(dir / "res/report.md");
  EXPECT_NE(report.find("no discharging mode at V_TM = 0 V"), std::string::npos) << report;
  EXPECT_NE(report.find("the loop cannot close on this sensor's plant"), std::string::npos) << report;
  EXPECT_NE(report.find("## Warnings"), std::string::npos);
  for (const char* sc : {"sensor-normal", "sensor-variation", "sensor-disturbance"}) {
    EXPECT_NE(report.find(sc), std::string::npos) << sc;  // named among the skipped scenarios
    EXPECT_FALSE(std::filesystem::exists(dir / "res/sim" / sc)) << sc;
  }
  // The plant the report states has the modes found: a charging one and no discharging one.
  const json plant = json::parse(test::read_text(dir / "res/plant.json"));
  EXPECT_TRUE(plant["actuator"]["positive_mode"].is_object()) << plant["actuator"];
  EXPECT_TRUE(plant["actuator"]["negative_mode"].is_null()) << plant["actuator"];
  EXPECT_EQ(r.err.find(".staging"), std::string::npos) << r.err;
  for (const auto& e : std::filesystem::recursive_directory_iterator(dir / "res"))
    if (e.is_regular_file() && e.path().extension() != ".png" && e.path().extension() != ".npy")
      EXPECT_EQ(test::read_text(e.path()).find(".staging"), std::string::npos) << e.path();
  r = test::run("linearize res/absorption.json --config em.toml --out p.json", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: the actuator has no discharging mode at V_TM = 0 V"), std::string::npos) << r.err;
  r = test::run("emission res/absorption.json --config em.toml --bias -1,1 --out e", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("no discharging mode"), std::string::npos) << r.err;
  std::filesystem::remove_all(dir);
}

// The field plant is the design basis: with the housing LED straight up the wall (elevation 90°)
// the planar gap model has no discharging mode, the field plant has one (its light lands on housing
// beyond the TM's footprint, whose photoelectrons the field carries to the TM). The sensor's
// scenarios run on the field plant, the report's headline section is its closed loop, and the
// planar plant's missing mode is named as the verdicts' difference.
TEST(CliRun, TheFieldPlantRunsTheSensorsScenariosWhereThePlanarPlantHasNoDischargingMode) {
  const auto dir = test::temp_dir("run-basis");
  std::string grs = test::run("geometry --print-default-config", dir).out;
  const auto at = grs.find("elevation_deg = 78.0");
  ASSERT_NE(at, std::string::npos);
  grs.replace(at, 20, "elevation_deg = 90.0");
  test::write_text(dir / "grs.toml", grs);
  test::write_text(dir / "study.toml",
                   "[geometry]\nconfig = \"grs.toml\"\n[trace]\nphotons = 20000\nseed = 2\n"
                   "[scenarios]\nduration_s = 60.0\nhold_s = 10.0\nlinear = []\nphotoemission = [\"sensor-normal\", \"sensor-normal-noisy\"]\n"
                   "[field]\nelectrons = 3000\nvtm_min_V = -1.0\nvtm_step_V = 0.5\nvtm_max_V = 1.0\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto res = dir / "res";
  const json plant = json::parse(test::read_text(res / "plant.json"));
  const json fplant = json::parse(test::read_text(res / "plant-field.json"));
  ASSERT_TRUE(plant["actuator"]["negative_mode"].is_null()) << plant["actuator"].dump();
  ASSERT_TRUE(fplant["actuator"]["negative_mode"].is_object()) << fplant["actuator"].dump();
  EXPECT_NE(r.err.find("this sensor's planar plant has no discharging mode"), std::string::npos) << r.err;
  const std::string report = test::read_text(res / "report.md");
  const auto headline = report.find("### This sensor's plant through its field (the design basis)");
  const auto planar = report.find("### This sensor's planar gap plant (the seed's model, beside the field plant)");
  ASSERT_NE(headline, std::string::npos) << report;
  ASSERT_NE(planar, std::string::npos) << report;
  EXPECT_LT(headline, planar);
  for (const char* sc : {"sensor-normal", "sensor-normal-noisy"}) {
    EXPECT_FALSE(std::filesystem::exists(res / "sim" / sc)) << sc;  // skipped on the planar plant
    const json m = json::parse(test::read_text(res / "sim-field" / sc / "metrics.json"));
    for (const auto& c : m["controllers"]) {
      const std::string row = std::string("| ") + sc + " | " + c["name"].get<std::string>() + " | " +
                              (c["steady_error_max_mV"].is_number() ? g3(c["steady_error_max_mV"].get<double>()) : "-") + " |";
      const auto found = report.find(row, headline);
      EXPECT_TRUE(found != std::string::npos && found < planar) << row;
      EXPECT_NE(report.find(std::string("| ") + sc + " | " + c["name"].get<std::string>() + " | not run | "), std::string::npos) << sc;
    }
  }
  EXPECT_NE(report.find("Not run: sensor-normal, sensor-normal-noisy. The planar plant's actuator has no discharging mode", planar), std::string::npos);
  EXPECT_NE(report.find("The two plants' verdicts differ (the field plant is the design basis):\n\n- the planar plant has no discharging mode\n"),
            std::string::npos);
  const json sj = json::parse(test::read_text(res / "study.json"));
  EXPECT_EQ(sj["field"]["design_basis"], "field");
  EXPECT_EQ(sj["field"]["verdicts_differ"], json::array({"the planar plant has no discharging mode"}));
  std::filesystem::remove_all(dir);
}

namespace {
/// A cube TM (20 mm) in a cube housing (28 mm) whose +z wall is missing: five electrode walls.
std::string open_box_obj() {
  std::string s = "o tm\n";
  auto v = [&](double x, double y, double z) { s += "v " + std::to_string(x) + " " + std::to_string(y) + " " + std::to_string(z) + "\n"; };
  const int faces[6][2][3] = {{{1, 3, 2}, {1, 4, 3}}, {{5, 6, 7}, {5, 7, 8}}, {{1, 2, 6}, {1, 6, 5}},
                              {{2, 3, 7}, {2, 7, 6}}, {{3, 4, 8}, {3, 8, 7}}, {{4, 1, 5}, {4, 5, 8}}};
  auto cube = [&](double h) {
    for (int k = 0; k < 8; ++k) v((k == 1 || k == 2 || k == 5 || k == 6) ? h : -h, (k == 2 || k == 3 || k == 6 || k == 7) ? h : -h, k >= 4 ? h : -h);
  };
  cube(10);
  for (const auto& f : faces)
    for (const auto& t : f) s += "f " + std::to_string(t[0]) + " " + std::to_string(t[1]) + " " + std::to_string(t[2]) + "\n";
  cube(14);
  // The housing's faces, wound toward the cavity: -z, (no +z), -y, +x, +y, -x.
  const char* names[6] = {"zn", "", "yn", "xp", "yp", "xn"};
  for (int f = 0; f < 6; ++f) {
    if (!*names[f]) continue;
    s += std::string("o ") + names[f] + "\n";
    for (const auto& t : faces[f]) s += "f " + std::to_string(8 + t[0]) + " " + std::to_string(8 + t[2]) + " " + std::to_string(8 + t[1]) + "\n";
  }
  return s;
}

const char* kOpenBoxSensor =
    "[mesh]\nfile = \"open.obj\"\nunit = \"mm\"\n\n"
    "[materials.gold]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\n\n"
    "[[surfaces]]\nname = \"tm\"\nbody = \"test_mass\"\nmaterial = \"gold\"\n\n"
    "[[surfaces]]\nname = \"xp\"\nbody = \"housing\"\nelectrode = \"bias_pos\"\nmaterial = \"gold\"\n\n"
    "[[surfaces]]\nname = \"xn\"\nbody = \"housing\"\nelectrode = \"bias_neg\"\nmaterial = \"gold\"\n\n"
    "[[surfaces]]\nname = \"yp\"\nbody = \"housing\"\nelectrode = \"injection\"\nmaterial = \"gold\"\n\n"
    "[[surfaces]]\nname = \"yn\"\nbody = \"housing\"\nelectrode = \"injection\"\nmaterial = \"gold\"\n\n"
    "[[surfaces]]\nname = \"zn\"\nbody = \"housing\"\nelectrode = \"ground\"\nmaterial = \"gold\"\n\n"
    // led_tm lights the -x wall from the gap (the TM by reflection); led_eh shines out of the open top.
    "[[sources]]\nname = \"led_tm\"\nposition_mm = [-12.0, 0.0, 0.0]\ndirection = [-1.0, 0.0, 0.0]\nprofile = \"cone\"\n"
    "half_angle_deg = 20.0\ncenter_nm = 250.0\nfwhm_nm = 0.0\n\n"
    "[[sources]]\nname = \"led_eh\"\nposition_mm = [0.0, 0.0, 12.0]\ndirection = [0.0, 0.0, 1.0]\nprofile = \"cone\"\n"
    "half_angle_deg = 10.0\ncenter_nm = 250.0\nfwhm_nm = 0.0\n";
}  // namespace

// Three sensors with a STUDY.toml of a few lines and no [emission] (the default sensor, a
// TianQin-like generated one, an imported open box with a source that shines out): every
// sentence of the report that states a number must be the run's own (escape, port sizes, C_T,
// coupling), LPF's numbers appear only on the default sensor, and every warning printed is in
// the report.
TEST(CliRun, TheReportsOfThreeSensorsSayNothingTheirRunsDidNotCompute) {
  const auto dir = test::temp_dir("run-three");
  std::string grs = test::run("geometry --print-default-config", dir).out;
  grs.replace(grs.find("size_mm = 46.0"), 14, "size_mm = 50.0");
  for (const char* g : {"x_mm = 4.0", "y_mm = 2.9", "z_mm = 3.5"}) grs.replace(grs.find(g), std::string(g).size(), std::string(g).substr(0, 7) + "5.0");
  grs.replace(grs.find("follow = \"absolute\""), 19, "follow = \"walls\"");
  test::write_text(dir / "tq.toml", grs);
  test::write_text(dir / "open.obj", open_box_obj());
  test::write_text(dir / "open.toml", kOpenBoxSensor);
  const std::string common =
      "[trace]\nphotons = 20000\nseed = 3\n[scenarios]\nduration_s = 60.0\nhold_s = 10.0\nlinear = []\n"
      "photoemission = [\"sensor-normal\", \"sensor-disturbance\"]\n[field]\nelectrons = 2000\nvtm_min_V = -1.0\nvtm_step_V = 0.5\nvtm_max_V = 1.0\n";
  test::write_text(dir / "default.toml", common);
  test::write_text(dir / "tianqin.toml", "[geometry]\nconfig = \"tq.toml\"\n" + common);
  test::write_text(dir / "imported.toml", "[geometry]\nsensor = \"open.toml\"\n" + common);
  for (const std::string name : {"default", "tianqin", "imported"}) {
    SCOPED_TRACE(name);
    const auto r = test::run("run " + name + ".toml --out " + name, dir);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const auto res = dir / name;
    const std::string report = test::read_text(res / "report.md");
    const json cap = json::parse(test::read_text(res / "capacitance.json"));
    const json plant = json::parse(test::read_text(res / "plant.json"));
    const json abs = json::parse(test::read_text(res / "absorption.json"));
    // The plant: the sensor's own C_T, coupled to the electrodes.
    EXPECT_NEAR(plant["capacitance_pF"].get<double>(), cap["C_T_pF"].get<double>(), 1e-9);
    EXPECT_EQ(plant["tm_coupling"]["mode"], "capacitive");
    EXPECT_NE(report.find("has C_T = " + g3(cap["C_T_pF"].get<double>()) + " pF"), std::string::npos);
    EXPECT_NE(report.find("TM coupling capacitive"), std::string::npos);
    if (name == "imported") {
      // ... and it is what `photocharge capacitance` finds for the sensor on its own (another
      // seed: within three combined standard errors).
      const auto cr = test::run("capacitance open.toml --seed 7 --target-stderr 0.005 --quiet --out own-cap.json", dir);
      ASSERT_EQ(cr.exit_code, 0) << cr.err;
      const json own = json::parse(test::read_text(dir / "own-cap.json"));
      EXPECT_NEAR(plant["capacitance_pF"].get<double>(), own["C_T_pF"].get<double>(),
                  3 * std::hypot(cap["C_T_stderr_pF"].get<double>(), own["C_T_stderr_pF"].get<double>()));
    }
    // Escape and the TM's share, per source, with the flag only where most light leaves.
    for (const auto& s : abs["sources"]) {
      const double tm = s["test_mass_absorbed"].get<double>(), h = s["housing_absorbed"].get<double>(), esc = s["escaped"].get<double>();
      const std::string line = s["name"].get<std::string>() + ": " + pct(esc) + " % escapes, the TM takes " + (tm + h > 0 ? pct(tm / (tm + h)) : "-");
      const auto at = report.find(line);
      ASSERT_NE(at, std::string::npos) << line;
      const std::string sentence = report.substr(at, report.find('\n', at) - at);
      EXPECT_EQ(sentence.find("most of this source's light leaves") != std::string::npos, esc > 0.5) << sentence;
    }
    // The openings: the generator's ports with their sizes, or the imported mesh.
    if (name == "imported") {
      EXPECT_NE(report.find("The sensor is an imported mesh"), std::string::npos);
      EXPECT_EQ(report.find("ports"), std::string::npos);
      EXPECT_GT(abs["sources"][1]["escaped"].get<double>(), 0.5);  // led_eh shines out
    } else {
      EXPECT_NE(report.find("The generated cavity's openings: "), std::string::npos);
      EXPECT_EQ(report.find("imported mesh"), std::string::npos);
      // The ports as built: the configured 1.6 x 1.6 mm, which follow = "walls" scales per axis
      // with the housing's inner size over the reference's (TM 50 mm + 2 x 5 mm over 46 mm + 2 x
      // (4.0, 2.9, 3.5) mm).
      const auto at = report.find("The generated cavity's openings: ");
      const std::string line = report.substr(at, report.find('\n', at) - at);
      std::set<std::string> allowed;
      if (name == "tianqin")
        for (double ref_gap : {4.0, 2.9, 3.5}) allowed.insert(g3(1.6 * 60.0 / (46.0 + 2 * ref_gap)));
      else
        allowed.insert("1.6");
      int sizes = 0;
      for (std::size_t p = line.find(" x "); p != std::string::npos; p = line.find(" x ", p + 3)) {
        const std::size_t b = line.rfind(' ', p - 1) + 1, e = line.find(' ', p + 3);
        EXPECT_TRUE(allowed.count(line.substr(b, p - b))) << line;
        EXPECT_TRUE(allowed.count(line.substr(p + 3, e - p - 3))) << line;
        ++sizes;
      }
      EXPECT_EQ(sizes, 2) << line;
    }
    // LPF's numbers on the default sensor only.
    const bool lpf = name == "default";
    for (const char* n : {"34.2", "paper TM %", "the paper's Geant4 table"}) EXPECT_EQ(report.find(n) != std::string::npos, lpf) << n;
    // The authority sentence says "cannot" exactly where the metrics say it cannot, in each plant's
    // section (the field plant's, the design basis, first where it ran).
    const bool field_ran = std::filesystem::exists(res / "sim-field/sensor-normal/metrics.json");
    EXPECT_EQ(report.find("### This sensor's plant through its field (the design basis)") != std::string::npos, field_ran);
    for (const auto& [sc, sim] : {std::pair<const char*, const char*>{"sensor-normal", "sim"}, {"sensor-disturbance", "sim"},
                                  {"sensor-normal", "sim-field"}, {"sensor-disturbance", "sim-field"}}) {
      if (std::string(sim) == "sim-field" && !field_ran) continue;
      const json m = json::parse(test::read_text(res / sim / sc / "metrics.json"));
      const json& a = m["actuator_authority"];
      const auto section = std::string(sim) == "sim" ? report.find(field_ran ? "### This sensor's planar gap plant" : "### This sensor's plant")
                                                     : report.find("### This sensor's plant through its field");
      ASSERT_NE(section, std::string::npos) << sim;
      const auto at = report.find(std::string("- ") + sc + ": within", section);
      ASSERT_NE(at, std::string::npos) << sc;
      const std::string line = report.substr(at, report.find('\n', at) - at);
      EXPECT_EQ(line.find("it can cancel both throughout the run") != std::string::npos, a["cancels_at_end"].get<bool>()) << line;
      EXPECT_NE(line.find(g3(a["demand_discharging_e_per_s"].get<double>()) + " e/s to cancel"), std::string::npos) << line;
    }
    // The field transport: side by side where it ran, the reason where it could not.
    const json sj = json::parse(test::read_text(res / "study.json"));
    ASSERT_TRUE(sj.contains("field")) << sj.dump();
    EXPECT_NE(report.find("## Photoelectrons through the field"), std::string::npos);
    if (sj["field"]["ran"].get<bool>()) {
      const json fp = json::parse(test::read_text(res / "plant-field.json"));
      expect_field_rhos_quoted(report, res, plant, fp);
    } else {
      EXPECT_NE(report.find("Not computed: " + sj["field"]["not_run"].get<std::string>()), std::string::npos) << sj["field"];
      EXPECT_FALSE(std::filesystem::exists(res / "plant-field.json"));
    }
    if (name != "imported") EXPECT_TRUE(sj["field"]["ran"].get<bool>()) << sj["field"];
    // Every warning the run printed is in the report (as Markdown text: its markup characters
    // backslash-escaped, read here as a renderer does).
    std::string shown;
    for (std::size_t i = 0; i < report.size(); ++i) {
      if (report[i] == '\\' && i + 1 < report.size() && std::ispunct(static_cast<unsigned char>(report[i + 1]))) ++i;
      shown += report[i];
    }
    for (const auto& l : test::lines(r.err)) {
      const std::string w = "photocharge: warning: ";
      if (l.rfind(w, 0) == 0) EXPECT_NE(shown.find("- " + l.substr(w.size())), std::string::npos) << l;
    }
  }
  std::filesystem::remove_all(dir);
}

// The built-in emission config gives powers to the paper's two LEDs: a sensor whose LEDs have
// other names needs the study to say how bright they are, and the message names the study
// (not a file of the unfinished run).
TEST(CliRun, ASensorWithOtherLedNamesAsksForAnEmissionConfig) {
  const auto dir = test::temp_dir("run-names");
  test::write_text(dir / "open.obj", open_box_obj());
  std::string s = kOpenBoxSensor;
  s.replace(s.find("name = \"led_tm\""), 15, "name = \"uv_1\"");
  test::write_text(dir / "open.toml", s);
  test::write_text(dir / "study.toml", "[geometry]\nsensor = \"open.toml\"\n[trace]\nphotons = 2000\n[scenarios]\nlinear = []\n");
  const auto r = test::run("run study.toml --out res", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  const auto last = test::lines(r.err).back();
  EXPECT_EQ(last.rfind("photocharge: error: study.toml: the sensor's source 'uv_1' has no power", 0), 0u) << r.err;
  EXPECT_NE(last.find("give [emission] config = \"EMISSION.toml\" with [sources.uv_1] power_nW"), std::string::npos) << last;
  EXPECT_FALSE(std::filesystem::exists(dir / "res"));
  std::filesystem::remove_all(dir);
}

// run --figures summary | none: the report shows exactly the figures that were drawn.
TEST(CliRun, FiguresSummaryAndNoneReportOnlyTheFiguresDrawn) {
  const auto dir = test::temp_dir("run-figures");
  test::write_text(dir / "study.toml",
                   "[trace]\nphotons = 5000\nseed = 2\n[scenarios]\nduration_s = 30.0\nhold_s = 5.0\nlinear = [\"normal\", \"variation\"]\n"
                   "photoemission = [\"sensor-normal\"]\n[field]\ntransport = \"planar\"\n");
  auto referenced = [](const std::string& report) {
    std::vector<std::string> out;
    for (std::size_t at = report.find("](figures/"); at != std::string::npos; at = report.find("](figures/", at + 1))
      out.push_back(report.substr(at + 2, report.find(')', at) - at - 2));
    return out;
  };
  for (const std::string mode : {"summary", "none"}) {
    SCOPED_TRACE(mode);
    const auto r = test::run("run study.toml --out " + mode + " --figures " + mode, dir);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    const std::string report = test::read_text(dir / mode / "report.md");
    for (const auto& f : referenced(report)) EXPECT_TRUE(std::filesystem::exists(dir / mode / f)) << f;
    EXPECT_FALSE(std::filesystem::exists(dir / mode / "figures/closed_loop_normal.png"));
    EXPECT_FALSE(std::filesystem::exists(dir / mode / "figures/map_total.png"));
    if (mode == "none") {
      EXPECT_TRUE(referenced(report).empty());
      EXPECT_NE(report.find("(figures not drawn: --figures none.)"), std::string::npos);
    } else if (std::system("/usr/bin/python3 -c 'import matplotlib' >/dev/null 2>&1") == 0) {
      EXPECT_TRUE(std::filesystem::exists(dir / mode / "figures/fig2_discharge_curves.png"));
      EXPECT_FALSE(referenced(report).empty());
      EXPECT_NE(report.find("Summary figures only"), std::string::npos);
    }
  }
  const auto bad = test::run("run study.toml --out bad --figures some", dir);
  EXPECT_EQ(bad.exit_code, 2) << bad.err;
  EXPECT_EQ(test::line_count(bad.err), 1) << bad.err;
  EXPECT_NE(bad.err.find("--figures must be all, summary or none"), std::string::npos) << bad.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "bad"));
  std::filesystem::remove_all(dir);
}

// A combined mode on both plants: `eh_pair` is led_eh with a millionth of its power from led_tm
// (shares 1e6 : 1) at led_eh's power, so on the field plant its rate is led_eh's within a
// fraction of their Monte Carlo errors: the discharging choice between them is a tie, and the
// report names both. Every plant file lists the combined modes, and the scenarios run.
TEST(CliRun, ACombinedModeWithinItsErrorsOfASingleOneIsReportedAsATie) {
  const auto dir = test::temp_dir("run-tie");
  std::string em = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml");
  em += "\n[combinations.eh_pair]\nsources = { led_eh = 1000000.0, led_tm = 1.0 }\npower_nW = 105.0\n";
  test::write_text(dir / "em.toml", em);
  test::write_text(dir / "study.toml", std::string("[emission]\nconfig = \"em.toml\"\n") +
                                           "[trace]\nphotons = 20000\nseed = 2\n[scenarios]\nduration_s = 60.0\nhold_s = 10.0\nlinear = []\n"
                                           "photoemission = [\"sensor-normal\"]\n"
                                           "[field]\nelectrons = 3000\nvtm_min_V = -1.0\nvtm_step_V = 0.5\nvtm_max_V = 1.0\n"
                                           "[[sweep]]\nparameter = \"emission.electrodes.bias_V\"\nvalues = [1.0]\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // sweep.csv names the point's tied modes (the one not chosen of led_eh and eh_pair at -1 V).
  const auto rows = test::lines(test::read_text(dir / "res/sweep/sweep.csv"));
  ASSERT_EQ(rows.size(), 2u);
  const auto head = test::split(rows[0], ','), row = test::split(rows[1], ',');
  const auto col = std::find(head.begin(), head.end(), "field.discharging_tied_with");
  ASSERT_NE(col, head.end()) << rows[0];
  const std::string tied = row[static_cast<std::size_t>(col - head.begin())];
  EXPECT_TRUE(tied == "eh_pair -1 V" || tied == "led_eh -1 V") << tied;
  const auto cc = std::find(head.begin(), head.end(), "field.charging_tied_with");
  ASSERT_NE(cc, head.end());
  for (const char* f : {"plant.json", "plant-field.json"}) {
    int pair = 0;
    const json plant = json::parse(test::read_text(dir / "res" / f));
    for (const auto& m : plant["modes"]) pair += m["source"] == "eh_pair";
    EXPECT_EQ(pair, 2) << f;
  }
  const std::string report = test::read_text(dir / "res/report.md");
  const auto at = report.find("The field plant's discharging choice is a tie: ");
  ASSERT_NE(at, std::string::npos) << report.substr(report.find("## Photoelectrons through the field"), 3000);
  const std::string line = report.substr(at, report.find('\n', at) - at);
  EXPECT_NE(line.find("led\\_eh at -1 V"), std::string::npos) << line;
  EXPECT_NE(line.find("eh\\_pair at -1 V"), std::string::npos) << line;
  EXPECT_TRUE(std::filesystem::exists(dir / "res/sim/sensor-normal/metrics.json"));
  std::filesystem::remove_all(dir);
}
