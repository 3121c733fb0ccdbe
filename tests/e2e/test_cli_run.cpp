// The real binary: a reduced end-to-end study and a two-point sweep; the chain must be consistent
// and the report's numbers must be the stage files' numbers.
#include <gtest/gtest.h>

#include <cmath>
#include <cstdio>
#include <nlohmann/json.hpp>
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
const char* kStudy =
    "[trace]\nphotons = 20000\nseed = 2\n"
    "[emission]\nbias_V = [-1.0, 0.0, 1.0]\nvtm_min_V = -2.0\nvtm_step_V = 0.01\nvtm_max_V = 2.0\n"
    "[scenarios]\nduration_s = 60.0\nhold_s = 10.0\n"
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
                        "emission/switching.csv", "plant.json", "plant-coupled.json", "capacitance.json", "study.json", "report.md", "sweep/sweep.csv", "sim/normal/metrics.json",
                        "sim/sensor-variation/timeseries.csv"})
    EXPECT_TRUE(std::filesystem::exists(res / f)) << f;
  const std::string report = test::read_text(res / "report.md");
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
  EXPECT_NE(report.find("C_T = " + g3(cap["C_T_pF"].get<double>()) + " ± " + g3(cap["C_T_stderr_pF"].get<double>()) + " pF"), std::string::npos);
  EXPECT_NE(report.find("parallel-plate estimate " + g3(cap["parallel_plate_pF"].get<double>())), std::string::npos);
  EXPECT_NE(report.find("34.2 pF"), std::string::npos);
  const json coupled = json::parse(test::read_text(res / "plant-coupled.json"));
  EXPECT_EQ(coupled["tm_coupling"]["mode"], "capacitive");
  EXPECT_NEAR(coupled["capacitance_pF"].get<double>(), cap["C_T_pF"].get<double>(), 1e-9);
  EXPECT_EQ(plant["tm_coupling"]["mode"], "none");  // the paper's configuration
  EXPECT_NE(report.find("| rho+ mV/s | " + g3(plant["actuator"]["rho_pos_mV_per_s"].get<double>()) + " | " +
                        g3(coupled["actuator"]["rho_pos_mV_per_s"].get<double>()) + " |"),
            std::string::npos);
  // Closed-loop numbers in the report are the metrics files'.
  for (const char* sc : {"normal", "variation", "sensor-normal", "sensor-variation", "sensor-disturbance-noisy"}) {
    const json m = json::parse(test::read_text(res / "sim" / sc / "metrics.json"));
    for (const auto& c : m["controllers"]) {
      const std::string row = std::string("| ") + sc + " | " + c["name"].get<std::string>() + " | " +
                              (c["steady_error_max_mV"].is_number() ? g3(c["steady_error_max_mV"].get<double>()) : "-") + " | " +
                              (c["steady_error_rms_mV"].is_number() ? g3(c["steady_error_rms_mV"].get<double>()) : "-") + " |";
      EXPECT_NE(report.find(row), std::string::npos) << row;
    }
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
                   "[trace]\nphotons = 5000\n[scenarios]\nlinear = [\"mine.toml\"]\nphotoemission = []\nduration_s = 30.0\nhold_s = 5.0\n");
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
  const char* reduced = "[trace]\nphotons = 20000\nseed = 2\n[emission]\nbias_V = [-1.0, 1.0]\n[scenarios]\nduration_s = 60.0\nhold_s = 10.0\nlinear = []\n";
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
                   "hold_s = 10.0\n[ensemble]\nseeds = 3\n");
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
