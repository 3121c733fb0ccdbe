// The real binary: `trace --systematics` — a zero perturbation changes nothing, a constant
// reflectance's shift is the derived one, bad [systematics] tables are refused.
#include <gtest/gtest.h>

#include <cmath>
#include <filesystem>
#include <nlohmann/json.hpp>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {
// A 20 mm plate 10 mm above an LED shining up: every photon meets the plate once; what it
// reflects leaves the scene.
const char* kPlateObj = "o plate\nv -10 -10 10\nv 10 -10 10\nv 10 10 10\nv -10 10 10\nf 1 2 3\nf 1 3 4\n";
std::string plate_sensor(const std::string& material) {
  return "[mesh]\nfile = \"plate.obj\"\nunit = \"mm\"\n\n" + material +
         "\n[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nmaterial = \"m\"\n\n"
         "[[sources]]\nname = \"led\"\nposition_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\nprofile = \"cone\"\n"
         "half_angle_deg = 10.0\ncenter_nm = 250.0\nfwhm_nm = 11.0\n";
}
const json& run_of(const json& sy, const std::string& pert, const std::string& variant) {
  for (const auto& r : sy["runs"])
    if (r["perturbation"] == pert && r["variant"] == variant) return r;
  static const json none;
  ADD_FAILURE() << "no run " << pert << " " << variant;
  return none;
}
}  // namespace

TEST(CliSystematics, AZeroPerturbationChangesNothing) {
  const auto dir = test::temp_dir("syst-zero");
  test::write_text(dir / "plate.obj", kPlateObj);
  test::write_text(dir / "s.toml", plate_sensor("[materials.m]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\n"));
  test::write_text(dir / "z.toml",
                   "[systematics]\noptical_constants_scale = 0.0\ndiffuse_fraction = 0.0\nreflectance_delta = 0.0\nsource_aim_deg = 0.0\n"
                   "source_position_mm = 0.0\n");
  const auto r = test::run("trace s.toml --photons 20000 --out a.json --systematics z.toml --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sy = json::parse(test::read_text(dir / "a.json"))["systematics"];
  ASSERT_EQ(sy["runs"].size(), 2u + 1u + 2u + 4u + 4u);
  for (const auto& run : sy["runs"])
    for (const auto& s : run["sources"])
      for (const char* f : {"test_mass", "housing", "housing_paired", "housing_unpaired", "escaped"})
        EXPECT_EQ(s[f]["shift"].get<double>(), 0.0) << run["perturbation"] << " " << run["variant"] << " " << f;
  EXPECT_NE(test::read_text(dir / "a.md").find("## Systematic uncertainty"), std::string::npos);
  EXPECT_TRUE(std::filesystem::exists(dir / "a.systematics.csv"));
  std::filesystem::remove_all(dir);
}

// Constant reflectance R: each photon deposits 1 - R on the plate and the rest escapes, so
// R +- d shifts the housing's fraction by -+d and the escaped one by +-d, exactly.
TEST(CliSystematics, AConstantReflectanceShiftsAsDerived) {
  const auto dir = test::temp_dir("syst-const");
  test::write_text(dir / "plate.obj", kPlateObj);
  test::write_text(dir / "s.toml", plate_sensor("[materials.m]\nreflection = \"constant\"\nreflectance = 0.3\nscattering = \"specular\"\n"));
  test::write_text(dir / "d.toml", "[systematics]\nreflectance_delta = 0.1\n");
  const auto r = test::run("trace s.toml --photons 20000 --out a.json --systematics d.toml --quiet", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json a = json::parse(test::read_text(dir / "a.json"));
  EXPECT_NEAR(a["sources"][0]["housing_absorbed"].get<double>(), 0.7, 1e-12);
  const json& sy = a["systematics"];
  const json& up = run_of(sy, "reflectance_delta", "+")["sources"][0];
  const json& down = run_of(sy, "reflectance_delta", "-")["sources"][0];
  EXPECT_NEAR(up["housing"]["shift"].get<double>(), -0.1, 1e-12);
  EXPECT_NEAR(up["escaped"]["shift"].get<double>(), 0.1, 1e-12);
  EXPECT_NEAR(down["housing"]["shift"].get<double>(), 0.1, 1e-12);
  EXPECT_NEAR(down["escaped"]["shift"].get<double>(), -0.1, 1e-12);
  EXPECT_NEAR(sy["summary"][0]["fractions"][1]["max_shift"]["reflectance_delta"].get<double>(), 0.1, 1e-12);
  // The table shows it beside the statistical error (zero here: every photon deposits 1 - R).
  const auto t = test::run("table a.json", dir);
  EXPECT_NE(t.out.find("| housing | 0.7 |"), std::string::npos) << t.out;
  std::filesystem::remove_all(dir);
}

TEST(CliSystematics, BadTablesAreRefusedWithTheirPosition) {
  const auto dir = test::temp_dir("syst-bad");
  test::write_text(dir / "plate.obj", kPlateObj);
  test::write_text(dir / "s.toml", plate_sensor("[materials.m]\nreflection = \"constant\"\nreflectance = 0.3\n"));
  struct Case {
    const char* text;
    const char* what;
  } cases[] = {{"[systematics]\n", "names no perturbation"},
               {"[systematics]\ndiffuse_fraction = 1.5\n", "diffuse_fraction"},
               {"[systematics]\nroughness = -0.1\n", "roughness"},
               {"[systematics]\nsource_aim_deg = 1.0\nlaser = 2\n", "laser"},
               {"[other]\n", "no [systematics]"}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.text);
    test::write_text(dir / "bad.toml", c.text);
    const auto r = test::run("trace s.toml --photons 2000 --out a.json --systematics bad.toml --quiet", dir);
    EXPECT_EQ(r.exit_code, 2);
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_NE(r.err.find(c.what), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("bad.toml"), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "a.json"));
  }
  std::filesystem::remove_all(dir);
}

// In a study: [systematics] with the generator's ports moved in their walls; the shifts land in
// absorption.json, the report and study.json's stages.
TEST(CliSystematics, AStudyMovesTheGeneratorsPortsAndReportsTheShifts) {
  const auto dir = test::temp_dir("syst-study");
  test::write_text(dir / "study.toml",
                   "[trace]\nphotons = 20000\n[emission]\nbias_V = [-1.0, 1.0]\nvtm_min_V = -1.0\nvtm_step_V = 0.05\nvtm_max_V = 1.0\n"
                   "[scenarios]\nduration_s = 20.0\nhold_s = 5.0\n"
                   "[systematics]\nport_position_mm = 0.2\ndiffuse_fraction = 0.2\nphotons = 10000\n[field]\ntransport = \"planar\"\n");
  const auto r = test::run("run study.toml --out res", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json sy = json::parse(test::read_text(dir / "res/absorption.json"))["systematics"];
  ASSERT_EQ(sy["runs"].size(), 5u);
  EXPECT_EQ(sy["photons_per_source"], 10000);
  EXPECT_NE(run_of(sy, "port_position_mm", "+u")["sources"][0]["test_mass"]["shift"].get<double>(), 0.0);
  EXPECT_NE(test::read_text(dir / "res/report.md").find("## Systematic uncertainty"), std::string::npos);
  bool stage = false;
  const json study = json::parse(test::read_text(dir / "res/study.json"));  // kept: the loop below refers into it
  for (const auto& s : study["stages"]) stage = stage || s["name"].get<std::string>() == "systematics";
  EXPECT_TRUE(stage);
  // An imported sensor has no ports to move.
  ASSERT_EQ(test::run("geometry --out mine", dir).exit_code, 0);
  test::write_text(dir / "bad.toml", "[geometry]\nsensor = \"mine/sensor.toml\"\n[systematics]\nport_position_mm = 0.2\n");
  const auto b = test::run("run bad.toml --out res2", dir);
  EXPECT_EQ(b.exit_code, 2);
  EXPECT_NE(b.err.find("bad.toml:4:"), std::string::npos) << b.err;
  std::filesystem::remove_all(dir);
}

// A study's [systematics] carried to both plants: each perturbed trace's photoelectrons flown
// through the study's field. A zero perturbation (n, k scaled by 1) is the nominal trace, so both
// plants' shifts are exactly zero; a tilted source's run is reproduced by `photocharge electrons`
// on the files it leaves (its absorption table and a sensor file with the tilted sources: the CLI
// reruns that trace, checks it bit for bit and flies the same electrons); so is a moved port's, on
// its regenerated sensor and the field solved for it.
TEST(CliSystematics, AStudysPerturbationsReachBothPlantsAndEachFieldRunIsItsOwnTracesElectrons) {
  const auto dir = test::temp_dir("syst-plants");
  test::write_text(dir / "study.toml",
                   "[trace]\nphotons = 20000\nseed = 3\n"
                   "[field]\nelectrons = 3000\nvtm_min_V = -1.0\nvtm_step_V = 0.5\nvtm_max_V = 1.0\nmax_edge_mm = 1.5\n"
                   "[scenarios]\nlinear = []\nphotoemission = []\n"
                   "[systematics]\noptical_constants_scale = 0.0\nsource_aim_deg = 4.0\nport_position_mm = 0.3\n");
  const auto r = test::run("run study.toml --out res --figures none", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("plant systematics (10 perturbations, 10 flown through the field, 4 fields solved)"), std::string::npos) << r.err;
  const auto res = dir / "res";
  const json ps = json::parse(test::read_text(res / "plant-systematics.json"));
  const json fplant = json::parse(test::read_text(res / "plant-field.json"));
  const json plant = json::parse(test::read_text(res / "plant.json"));
  ASSERT_EQ(ps["runs"].size(), 10u);
  // The nominal plants are the study's own.
  for (const char* q : {"rho_pos_mV_per_s", "rho_neg_mV_per_s"}) {
    EXPECT_EQ(ps["nominal"]["field"][q].get<double>(), fplant["actuator"][q].get<double>()) << q;
    EXPECT_EQ(ps["nominal"]["planar"][q].get<double>(), plant["actuator"][q].get<double>()) << q;
  }
  const std::string rates_nominal = test::read_text(res / "electrons/rates.csv");
  int tilted = 0;
  for (const auto& run : ps["runs"]) {
    const std::string folder = run["folder"].get<std::string>();
    ASSERT_TRUE(std::filesystem::exists(res / folder / "absorption.json")) << folder;
    for (const char* plant_name : {"planar", "field"})
      for (const char* q : {"rho_pos_mV_per_s", "rho_neg_mV_per_s"}) {
        const json& sh = run[plant_name]["shift"][q];
        if (sh.is_null()) continue;
        // shift = perturbed - nominal, to the last bit
        EXPECT_EQ(sh.get<double>(), run[plant_name][q].get<double>() - ps["nominal"][plant_name][q].get<double>()) << folder << " " << q;
        if (run["perturbation"] == "optical_constants_scale") {
          EXPECT_EQ(sh.get<double>(), 0.0) << folder << " " << plant_name << " " << q;
          EXPECT_TRUE(run[plant_name]["choice_change"].is_null());
        }
        if (std::string(plant_name) == "field") {
          const double a = ps["nominal"]["field"][std::string(q).substr(0, 7) + "_stderr_mV_per_s"].get<double>();
          const double b = run["field"][std::string(q).substr(0, 7) + "_stderr_mV_per_s"].get<double>();
          EXPECT_DOUBLE_EQ(run["field"]["shift_stat_bound"][q].get<double>(), std::hypot(a, b)) << folder;
        }
      }
    if (run["perturbation"] == "optical_constants_scale") EXPECT_EQ(test::read_text(res / folder / "electrons/rates.csv"), rates_nominal);
    if (run["perturbation"] == "port_position_mm") {
      // A moved port: its own sensor and field, on which the CLI reruns the trace and the flights.
      EXPECT_EQ(run["sensor"], folder + "/sensor/sensor.toml");
      EXPECT_TRUE(run.value("field_solved", false)) << folder;
      if (run["variant"] != "+v") continue;
      const auto e = test::run("electrons " + (res / folder / "absorption.json").string() + " --field " + (res / folder / "field/field.json").string() +
                                   " --config res/emission.toml --sensor " + (res / folder / "sensor/sensor.toml").string() +
                                   " --electrons 3000 --seed 3 --vtm -1:0.5:1 --trajectories 0 --out cli-p",
                               dir);
      ASSERT_EQ(e.exit_code, 0) << e.err;
      EXPECT_EQ(test::read_text(dir / "cli-p/rates.csv"), test::read_text(res / folder / "electrons/rates.csv"));
      continue;
    }
    if (run["perturbation"] != "source_aim_deg") continue;
    ++tilted;
    EXPECT_NE(test::read_text(res / folder / "electrons/rates.csv"), rates_nominal) << folder;  // a tilt moves the light
    ASSERT_TRUE(run.contains("sensor")) << folder;
    if (run["variant"] != "+u") continue;
    const auto e = test::run("electrons " + (res / folder / "absorption.json").string() + " --field res/field/field.json --config res/emission.toml --sensor " +
                                 (res / run["sensor"].get<std::string>()).string() + " --electrons 3000 --seed 3 --vtm -1:0.5:1 --trajectories 0 --out cli-e",
                             dir);
    ASSERT_EQ(e.exit_code, 0) << e.err;
    EXPECT_EQ(test::read_text(dir / "cli-e/rates.csv"), test::read_text(res / folder / "electrons/rates.csv"));
  }
  EXPECT_EQ(tilted, 4);
  // The CSV: every run, both plants, four quantities; the report's section.
  EXPECT_EQ(test::lines(test::read_text(res / "plant-systematics.csv")).size(), 1u + 10 * 2 * 4);
  const std::string report = test::read_text(res / "report.md");
  EXPECT_NE(report.find("### The plants under the same perturbations"), std::string::npos);
  EXPECT_NE(report.find("| optical_constants_scale | + | " + std::string()), std::string::npos);
}
