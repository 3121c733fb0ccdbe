// The real binary: study sweeps as a designer uses them — a grid of two parameters, one column per
// metric, the trace reused when only emission or scenario keys change, sensor.* keys on an imported
// sensor, and the generator's layout that follows the TM and the gaps.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <map>
#include <nlohmann/json.hpp>
#include <sstream>
#include <vector>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {

const char* kBase =
    "[trace]\nphotons = 20000\nseed = 2\n"
    "[emission]\nbias_V = [-1.0, 1.0]\nvtm_min_V = -1.0\nvtm_step_V = 0.05\nvtm_max_V = 1.0\n"
    "[scenarios]\nduration_s = 40.0\nhold_s = 10.0\n"
    // A sweep point runs the planar plant; the study's own field pass is tested in test_cli_run.
    "[field]\ntransport = \"planar\"\n";

struct Csv {
  std::vector<std::string> head;
  std::vector<std::vector<std::string>> rows;
  std::string at(std::size_t row, const std::string& col) const {
    for (std::size_t i = 0; i < head.size(); ++i)
      if (head[i] == col) return i < rows[row].size() ? rows[row][i] : "";
    ADD_FAILURE() << "no column " << col;
    return "";
  }
  bool has(const std::string& col) const { return std::find(head.begin(), head.end(), col) != head.end(); }
};

Csv read_csv(const std::string& text) {
  Csv c;
  std::istringstream in(text);
  std::string line;
  auto split = [](const std::string& l) {  // RFC 4180: quoted cells may hold commas and doubled quotes
    std::vector<std::string> out(1);
    bool q = false;
    for (std::size_t i = 0; i < l.size(); ++i) {
      const char ch = l[i];
      if (q && ch == '"' && i + 1 < l.size() && l[i + 1] == '"') out.back() += '"', ++i;
      else if (ch == '"') q = !q;
      else if (ch == ',' && !q) out.emplace_back();
      else out.back() += ch;
    }
    return out;
  };
  std::getline(in, line);
  c.head = split(line);
  while (std::getline(in, line)) c.rows.push_back(split(line));
  return c;
}

}  // namespace

// A 2 x 3 grid of an emission key and a scenario key: six rows holding the product of the values
// (the last block fastest), one column per metric per controller, and one trace for the whole study.
TEST(CliSweep, GridOfEmissionAndScenarioKeysHasSixRowsAndTracesOnce) {
  const auto dir = test::temp_dir("sweep-grid");
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[sweeps]\ncombine = \"grid\"\nduration_s = 30.0\n"
                                           "[[sweep]]\nparameter = \"emission.electrodes.bias_V\"\nvalues = [0.5, 1.5]\n"
                                           "[[sweep]]\nparameter = \"scenario.reference.initial_mV\"\nvalues = [0.0, 1.0, 2.0]\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Csv c = read_csv(test::read_text(dir / "res/sweep/sweep.csv"));
  ASSERT_EQ(c.rows.size(), 6u);
  const char* bias[] = {"0.5", "0.5", "0.5", "1.5", "1.5", "1.5"};
  const char* v0[] = {"0", "1", "2", "0", "1", "2"};
  for (std::size_t i = 0; i < 6; ++i) {
    EXPECT_EQ(c.at(i, "emission.electrodes.bias_V"), bias[i]) << i;
    EXPECT_EQ(c.at(i, "scenario.reference.initial_mV"), v0[i]) << i;
    EXPECT_EQ(c.at(i, "trace"), "study") << i;
    EXPECT_FALSE(c.at(i, "charging_mode_source").empty());
    EXPECT_EQ(std::stod(c.at(i, "charging_mode_bias_V")) * (i < 3 ? 1.0 / 0.5 : 1.0 / 1.5), std::stod(c.at(i, "charging_mode_bias_V")) > 0 ? 1.0 : -1.0);
  }
  for (const char* ctrl : {"pid", "smc", "dosmc"})
    for (const char* m : {"steady_error_max_mV", "steady_error_rms_mV", "settling_time_s", "overshoot_percent", "saturated_fraction"})
      EXPECT_TRUE(c.has(std::string(ctrl) + "." + m)) << ctrl << "." << m;
  for (const char* col : {"rho_pos_mV_per_s", "rho_neg_mV_per_s", "k_p_per_s", "discharging_mode_source", "led_tm.tm_absorbed", "led_tm.tm_stderr"})
    EXPECT_TRUE(c.has(col)) << col;
  // The bias moves the actuator: rho+ differs between the two bias rows at the same start.
  EXPECT_NE(c.at(0, "rho_pos_mV_per_s"), c.at(3, "rho_pos_mV_per_s"));
  // The absorption is the study's at every point: the trace ran once.
  for (std::size_t i = 1; i < 6; ++i) EXPECT_EQ(c.at(i, "led_tm.tm_absorbed"), c.at(0, "led_tm.tm_absorbed"));
  const json s = json::parse(test::read_text(dir / "res/study.json"));
  EXPECT_EQ(s["traces"], 1);
  EXPECT_EQ(s["sweep"]["points"], 6);
  EXPECT_EQ(s["sweep"]["combine"], "grid");
  const std::string report = test::read_text(dir / "res/report.md");
  EXPECT_NE(report.find("| `emission.electrodes.bias_V` | `scenario.reference.initial_mV` |"), std::string::npos);
  std::filesystem::remove_all(dir);
}

// sensor.* keys on an imported sensor, zipped with an emission key: each point traces its own
// edited sensor (the user's mesh by absolute path) and the light follows the edit.
TEST(CliSweep, SensorKeysSweepAnImportedSensorZippedWithAnEmissionKey) {
  const auto dir = test::temp_dir("sweep-sensor");
  ASSERT_EQ(test::run("geometry --out mine", dir).exit_code, 0);
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[geometry]\nsensor = \"mine/sensor.toml\"\n"
                                           "[sweeps]\ncombine = \"zip\"\nphotons = 5000\nduration_s = 20.0\n"
                                           "[[sweep]]\nparameter = \"sensor.sources[led_tm].direction\"\nvalues = [[0.0, 0.0, 1.0], [0.0, 0.7, 0.7]]\n"
                                           "[[sweep]]\nparameter = \"emission.sources.led_tm.power_nW\"\nvalues = [5.0, 10.0]\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Csv c = read_csv(test::read_text(dir / "res/sweep/sweep.csv"));
  ASSERT_EQ(c.rows.size(), 2u);
  EXPECT_EQ(c.at(0, "sensor.sources[led_tm].direction"), "[0 0 1]");
  EXPECT_EQ(c.at(1, "emission.sources.led_tm.power_nW"), "10");
  EXPECT_EQ(c.at(0, "trace"), "point");
  EXPECT_EQ(c.at(0, "photons_per_source"), "5000");
  // Only a source moves: the mesh is the study's (its hash), so is the field solution.
  const json cap = json::parse(test::read_text(dir / "res/capacitance.json"));
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(c.at(i, "field"), "study") << i;
    EXPECT_NEAR(std::stod(c.at(i, "C_T_pF")), cap["C_T_pF"].get<double>(), 1e-9 * cap["C_T_pF"].get<double>()) << i;  // %.10g
    const json pc = json::parse(test::read_text(dir / ("res/sweep/point_" + std::to_string(i) + "/capacitance.json")));
    EXPECT_EQ(pc["C_T_pF"], cap["C_T_pF"]);
    EXPECT_EQ(pc["provenance"]["field"], "the study's solution (the same mesh, sha256)");
  }
  EXPECT_NE(c.at(0, "led_tm.tm_absorbed"), c.at(1, "led_tm.tm_absorbed"));
  const std::string edited = test::read_text(dir / "res/sweep/point_1/sensor/sensor.toml");
  EXPECT_NE(edited.find("0.69999999999999996"), std::string::npos) << edited;  // 0.7 as toml++ writes it
  EXPECT_NE(edited.find((dir / "mine").string()), std::string::npos) << "the mesh is named by absolute path";
  EXPECT_EQ(json::parse(test::read_text(dir / "res/study.json"))["traces"], 3);
  // A geometry.* key needs the generator; an unknown sensor key is refused before any stage.
  test::write_text(dir / "bad.toml", std::string(kBase) + "[geometry]\nsensor = \"mine/sensor.toml\"\n"
                                                         "[[sweep]]\nparameter = \"sensor.sources[led_tm].no_such_key\"\nvalues = [1.0]\n");
  const auto b = test::run("run bad.toml --out res2", dir);
  EXPECT_EQ(b.exit_code, 2);
  EXPECT_EQ(test::line_count(b.err), 1) << b.err;
  EXPECT_NE(b.err.find("bad.toml:"), std::string::npos) << b.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "res2"));
  test::write_text(dir / "bad2.toml", std::string(kBase) + "[sweeps]\ncombine = \"zip\"\n"
                                                          "[[sweep]]\nparameter = \"emission.electrodes.bias_V\"\nvalues = [1.0, 2.0]\n"
                                                          "[[sweep]]\nparameter = \"emission.sources.led_tm.power_nW\"\nvalues = [1.0]\n");
  const auto b2 = test::run("run bad2.toml --out res2", dir);
  EXPECT_EQ(b2.exit_code, 2);
  EXPECT_NE(b2.err.find("every block needs 2 values"), std::string::npos) << b2.err;
  std::filesystem::remove_all(dir);
}

// [layout] follow = "walls": the electrodes and ports given for the 46 mm reference housing keep
// their places relative to the walls of a 36 mm TM's housing (as given they leave their walls).
TEST(CliSweep, GeneratorLayoutFollowsTheTmAndTheGaps) {
  const auto dir = test::temp_dir("layout");
  test::write_text(dir / "abs.toml", "[test_mass]\nsize_mm = 36.0\n");
  const auto a = test::run("geometry --config abs.toml --out a", dir);
  EXPECT_EQ(a.exit_code, 2);
  EXPECT_NE(a.err.find("leaves its"), std::string::npos) << a.err;
  test::write_text(dir / "walls.toml", "[test_mass]\nsize_mm = 36.0\n[gaps]\nx_mm = 3.0\n[layout]\nfollow = \"walls\"\n");
  ASSERT_EQ(test::run("geometry --config walls.toml --out w", dir).exit_code, 0);
  const auto r = test::run("inspect w/sensor.toml --json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json j = json::parse(r.out);
  // An x electrode (14.5 x 36.0 mm on the reference's 51.8 x 53 mm y-z wall) scales with the
  // housing's inner size along y (36 + 2 x 2.9) and z (36 + 2 x 3.5).
  double area = -1;
  for (const auto& s : j["surfaces"])
    if (s["name"] == "x_pos_sense_1") area = s["area_m2"].get<double>() * 1e6;
  const double sy = (36 + 2 * 2.9) / (46 + 2 * 2.9), sz = (36 + 2 * 3.5) / (46 + 2 * 3.5);
  EXPECT_NEAR(area, 14.5 * sy * 36.0 * sz, 0.01 * area);
  test::write_text(dir / "badlayout.toml", "[layout]\nfollow = \"elastic\"\n");
  const auto b = test::run("geometry --config badlayout.toml --out b", dir);
  EXPECT_EQ(b.exit_code, 2);
  EXPECT_NE(b.err.find("badlayout.toml:2:"), std::string::npos) << b.err;
  std::filesystem::remove_all(dir);
}

// A design point whose actuator cannot close the loop (the housing LED aimed away: no
// discharging mode) is a result, not the end of the study: its row says why, the others run.
TEST(CliSweep, APointThatCannotCloseTheLoopIsRecordedAndTheSweepGoesOn) {
  const auto dir = test::temp_dir("sweep-fail");
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[sweeps]\nphotons = 5000\nduration_s = 20.0\n"
                                           "[[sweep]]\nparameter = \"geometry.sources[led_eh].elevation_deg\"\nvalues = [-30.0, 78.0]\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("sweep point 0: its closed loop did not run"), std::string::npos) << r.err;
  const Csv c = read_csv(test::read_text(dir / "res/sweep/sweep.csv"));
  ASSERT_EQ(c.rows.size(), 2u);
  EXPECT_EQ(c.at(0, "closed_loop").rfind("failed: ", 0), 0u) << c.at(0, "closed_loop");
  EXPECT_EQ(c.at(0, "discharging_mode_source"), "");
  EXPECT_EQ(c.at(1, "closed_loop"), "ok");
  EXPECT_FALSE(c.at(1, "dosmc.steady_error_max_mV").empty());
  EXPECT_NE(test::read_text(dir / "res/report.md").find("the closed loop could not run"), std::string::npos);
  std::filesystem::remove_all(dir);
}

// combine = "separate": each block on its own, as 1-D sweeps one after the other; a row leaves
// the parameters it does not set empty.
TEST(CliSweep, SeparateBlocksRunOneAfterTheOther) {
  const auto dir = test::temp_dir("sweep-separate");
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[sweeps]\ncombine = \"separate\"\nduration_s = 20.0\n"
                                           "[[sweep]]\nparameter = \"emission.electrodes.bias_V\"\nvalues = [0.5, 1.5]\n"
                                           "[[sweep]]\nparameter = \"scenario.reference.initial_mV\"\nvalues = [2.0]\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Csv c = read_csv(test::read_text(dir / "res/sweep/sweep.csv"));
  ASSERT_EQ(c.rows.size(), 3u);
  EXPECT_EQ(c.at(0, "emission.electrodes.bias_V"), "0.5");
  EXPECT_EQ(c.at(0, "scenario.reference.initial_mV"), "");
  EXPECT_EQ(c.at(1, "emission.electrodes.bias_V"), "1.5");
  EXPECT_EQ(c.at(2, "emission.electrodes.bias_V"), "");
  EXPECT_EQ(c.at(2, "scenario.reference.initial_mV"), "2");
  const json s = json::parse(test::read_text(dir / "res/study.json"));
  EXPECT_EQ(s["sweep"]["combine"], "separate");
  EXPECT_EQ(s["traces"], 1);
  std::filesystem::remove_all(dir);
}

// Issue 16 end to end: an LED-wavelength sweep with a Fowler yield held at 253.7 nm (each point
// traced anew) loses actuator authority towards the 295 nm threshold by at least Fowler's
// monochromatic factor; a pulsed, Fowler-DuBridge/cosine emission point closes the loop too, the
// pulse lit in the negative half of the drive.
TEST(CliSweep, LedWavelengthWithAFowlerYieldAndAPulsedPointCloseTheLoop) {
  const auto dir = test::temp_dir("sweep-wavelength");
  test::write_text(dir / "study.toml", std::string(kBase) +
                                           "[emission]\nconfig = \"" PHOTOCHARGE_SOURCE_DIR "/examples/emission-wavelength.toml\"\n"
                                           "[sweeps]\ncombine = \"zip\"\nphotons = 5000\nduration_s = 20.0\n"
                                           "[[sweep]]\nparameter = \"geometry.sources[led_tm].center_nm\"\nvalues = [250.0, 285.0]\n"
                                           "[[sweep]]\nparameter = \"geometry.sources[led_eh].center_nm\"\nvalues = [250.0, 285.0]\n");
  // kBase has its own [emission] table: merge by putting config first.
  std::string text = test::read_text(dir / "study.toml");
  const std::string cfg = "config = \"" PHOTOCHARGE_SOURCE_DIR "/examples/emission-wavelength.toml\"\n";
  text.erase(text.find("[emission]\n" + cfg), 11 + cfg.size());
  text.replace(text.find("[emission]\n"), 11, "[emission]\n" + cfg);
  test::write_text(dir / "study.toml", text);
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Csv c = read_csv(test::read_text(dir / "res/sweep/sweep.csv"));
  ASSERT_EQ(c.rows.size(), 2u);
  for (std::size_t i = 0; i < 2; ++i) {
    EXPECT_EQ(c.at(i, "trace"), "point");
    EXPECT_EQ(c.at(i, "closed_loop"), "ok");
    EXPECT_NE(c.at(i, "dosmc.steady_error_max_mV"), "");
  }
  // Fowler at the centre wavelengths: ((hc/285 nm - 4.2 eV) / (hc/250 nm - 4.2 eV))^2 = 0.039; the
  // 11 nm spectrum's short-wavelength tail only adds (the law is convex), the absorption moves by
  // a few per cent at 5000 photons.
  const double ratio = std::stod(c.at(1, "rho_neg_mV_per_s")) / std::stod(c.at(0, "rho_neg_mV_per_s"));
  EXPECT_GT(ratio, 0.039 * 0.9);
  EXPECT_LT(ratio, 0.1);

  test::write_text(dir / "pulse.toml", std::string(kBase) +
                                           "[sweeps]\nduration_s = 20.0\n"
                                           "[[sweep]]\nparameter = \"emission.sources.led_eh.pulse.duty\"\nvalues = [0.5]\n"
                                           "[[sweep]]\nparameter = \"emission.sources.led_eh.pulse.phase_deg\"\nvalues = [180.0]\n"
                                           "[[sweep]]\nparameter = \"emission.photoemission.energy_distribution\"\nvalues = [\"fowler_dubridge\"]\n"
                                           "[[sweep]]\nparameter = \"emission.photoemission.angular_distribution\"\nvalues = [\"cosine\"]\n");
  const auto p = test::run("run pulse.toml --out pres", dir);
  ASSERT_EQ(p.exit_code, 0) << p.err;
  const Csv pc = read_csv(test::read_text(dir / "pres/sweep/sweep.csv"));
  ASSERT_EQ(pc.rows.size(), 1u);
  EXPECT_EQ(pc.at(0, "trace"), "study");
  EXPECT_EQ(pc.at(0, "closed_loop"), "ok");
  const json plant = json::parse(test::read_text(dir / "pres/plant.json"));
  // Lit only while the injection electrodes are negative, the discharging LED at half its mean
  // power discharges faster than under continuous light (docs/figures/phase_scan.png).
  EXPECT_GT(std::stod(pc.at(0, "rho_neg_mV_per_s")), plant["actuator"]["rho_neg_mV_per_s"].get<double>());
  std::filesystem::remove_all(dir);
}

// A requirement: sweep.csv names the scenario, its duration and the requirement; a controller
// meets it exactly where its steady max error is within it (and the loop did not diverge), the
// best point per criterion is the smallest value, and the report says both — each checked
// against sweep.csv's own numbers.
TEST(CliSweep, ARequirementMarksThePointsThatMeetItAndTheBestPointPerCriterion) {
  const auto dir = test::temp_dir("sweep-req");
  std::string base = kBase;
  base.replace(base.find("hold_s = 10.0"), 13, "hold_s = 60.0");  // long enough to reach the references
  test::write_text(dir / "study.toml", base +
                                           "[sweeps]\nscenario = \"sensor-normal\"\nduration_s = 360.0\nrequirement_mV = 0.5\n"
                                           "[[sweep]]\nparameter = \"emission.electrodes.bias_V\"\nvalues = [0.25, 0.5, 1.0, 2.0]\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Csv c = read_csv(test::read_text(dir / "res/sweep/sweep.csv"));
  ASSERT_EQ(c.rows.size(), 4u);
  const std::string report = test::read_text(dir / "res/report.md");
  EXPECT_NE(report.find("Every point runs the closed loop of `sensor-normal` for 360 s; the requirement is a steady maximum error of at most 0.5 mV"),
            std::string::npos)
      << report;
  int met = 0;
  for (const char* ctrl : {"pid", "smc", "dosmc"}) {
    SCOPED_TRACE(ctrl);
    const std::string max_col = std::string(ctrl) + ".steady_error_max_mV";
    std::size_t best = 0;
    std::string points;
    int n = 0;
    for (std::size_t i = 0; i < 4; ++i) {
      EXPECT_EQ(c.at(i, "scenario"), "sensor-normal");
      EXPECT_EQ(c.at(i, "duration_s"), "360");
      EXPECT_EQ(c.at(i, "requirement_mV"), "0.5");
      const std::string v = c.at(i, max_col);
      const bool ok = !v.empty() && c.at(i, std::string(ctrl) + ".diverged_at_s").empty() && std::stod(v) <= 0.5;
      EXPECT_EQ(c.at(i, std::string(ctrl) + ".meets_requirement"), ok ? "yes" : "no") << i << ": " << v;
      if (ok) {
        points += (points.empty() ? "" : ", ") + std::to_string(i);
        ++n;
      }
      if (!v.empty() && (c.at(best, max_col).empty() || std::stod(v) < std::stod(c.at(best, max_col)))) best = i;
    }
    const std::string lo = c.at(best, max_col);
    met += n;
    EXPECT_NE(report.find("- " + std::string(ctrl) + " meets the requirement at " +
                          (n ? std::to_string(n) + " of 4 points (" + points + ")" : std::string("no point"))),
              std::string::npos)
        << report;
    // The best point under this controller's steady max error carries the criterion.
    for (std::size_t i = 0; i < 4; ++i)
      EXPECT_EQ((";" + c.at(i, "best_for") + ";").find(";" + max_col + ";") != std::string::npos, c.at(i, max_col) == lo) << i;
    EXPECT_NE(report.find("- " + std::string(ctrl) + ", steady max error: point " + std::to_string(best) + " (`emission.electrodes.bias_V` = " +
                          c.at(best, "emission.electrodes.bias_V") + ")"),
              std::string::npos)
        << report;
  }
  EXPECT_GT(met, 0);  // the requirement is one some design meets
  std::filesystem::remove_all(dir);
}

// The field plant at every point: a sweep of the housing LED's elevation flies each point's own
// photoelectrons (from its own trace) through the study's field (the same mesh), with the study's
// seed. `photocharge electrons` run on a point's absorption table, the study's field and the
// point's emission config gives the same rates within 3 sigma (they are the same computation: the
// same seed and sites), the two points' led_eh rates differ (no point reuses another's), and a
// point that changes a scenario key only reuses the study's rates.
TEST(CliSweep, FieldPlantAtEveryPointFromItsOwnElectrons) {
  const auto dir = test::temp_dir("sweep-field");
  const std::string base = std::string(kBase).substr(0, std::string(kBase).find("[field]")) +
                           "[field]\nelectrons = 3000\nvtm_min_V = -1.0\nvtm_step_V = 0.5\nvtm_max_V = 1.0\n";
  test::write_text(dir / "study.toml", base +
                                           "[sweeps]\ncombine = \"separate\"\nphotons = 20000\nduration_s = 20.0\n"
                                           "[[sweep]]\nparameter = \"geometry.sources[led_eh].elevation_deg\"\nvalues = [70.0, 90.0]\n"
                                           "[[sweep]]\nparameter = \"scenario.reference.initial_mV\"\nvalues = [1.0]\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const Csv c = read_csv(test::read_text(dir / "res/sweep/sweep.csv"));
  ASSERT_EQ(c.rows.size(), 3u);
  auto rates = [](const std::string& text) {
    std::map<std::string, std::pair<double, double>> m;  // "mode@vtm" -> (rate, stderr)
    std::istringstream in(text);
    std::string line;
    std::getline(in, line);
    while (std::getline(in, line)) {
      std::vector<std::string> f;
      std::stringstream ss(line);
      for (std::string x; std::getline(ss, x, ',');) f.push_back(x);
      m[f[0] + "@" + f[3]] = {std::stod(f[4]), std::stod(f[5])};
    }
    return m;
  };
  std::vector<std::map<std::string, std::pair<double, double>>> points;
  for (int k = 0; k < 2; ++k) {
    const std::string p = "res/sweep/point_" + std::to_string(k);
    EXPECT_EQ(c.at(k, "field_plant"), "ok") << k;
    EXPECT_EQ(c.at(k, "field.field"), "study") << k;
    EXPECT_EQ(c.at(k, "field.electrons"), "point") << k;
    EXPECT_GT(std::stod(c.at(k, "field.rho_pos_stderr_mV_per_s")), 0.0) << k;
    EXPECT_FALSE(c.at(k, "verdicts").empty());
    const auto e = test::run("electrons " + p + "/absorption.json --field res/field/field.json --config " + p + "/emission.toml --sensor " + p +
                                 "/sensor/sensor.toml --electrons 3000 --seed 2 --vtm -1:0.5:1 --trajectories 0 --out e" + std::to_string(k),
                             dir);
    ASSERT_EQ(e.exit_code, 0) << e.err;
    const auto mine = rates(test::read_text(dir / (p + "/electrons/rates.csv")));
    const auto own = rates(test::read_text(dir / ("e" + std::to_string(k) + "/rates.csv")));
    ASSERT_EQ(mine.size(), own.size());
    ASSERT_EQ(mine.size(), 4u * 5u);
    for (const auto& [key, v] : own) {
      const auto& m = mine.at(key);
      EXPECT_LE(std::abs(m.first - v.first), 3 * std::hypot(m.second, v.second) + 1e-9 * std::abs(v.first)) << k << " " << key;
    }
    points.push_back(mine);
  }
  // The housing LED's rates are the point's own: at 70 and 90 degrees they differ beyond their errors.
  int differ = 0;
  for (const auto& [key, v] : points[0])
    if (key.rfind("led_eh", 0) == 0 && std::abs(v.first - points[1].at(key).first) > 5 * std::hypot(v.second, points[1].at(key).second)) ++differ;
  EXPECT_GE(differ, 5);
  EXPECT_EQ(c.at(2, "field.electrons"), "study");
  EXPECT_EQ(test::read_text(dir / "res/sweep/point_2/electrons/rates.csv"), test::read_text(dir / "res/electrons/rates.csv"));
  const std::string report = test::read_text(dir / "res/report.md");
  EXPECT_NE(report.find("field ρ− (mV/s)"), std::string::npos);
  EXPECT_NE(report.find("on the field plant"), std::string::npos);
  std::filesystem::remove_all(dir);
}
