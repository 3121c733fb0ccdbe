// The real binary: `emission` and `linearize` on a crafted ABSORPTION.json, and their bad inputs.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <map>
#include <sstream>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;

namespace {
json absorption() {
  json j;
  j["format"] = "photocharge.absorption/1";
  j["provenance"] = {{"version", "test"}, {"seed", 1}};
  j["wavelength_bins_nm"] = {248.0, 250.0, 252.0};
  j["surfaces"] = {{{"name", "tm"}, {"body", "test_mass"}, {"electrode", nullptr}, {"area_m2", 0.0127}},
                   {{"name", "zb"}, {"body", "housing"}, {"electrode", "bias_pos"}, {"area_m2", 2e-4}},
                   {{"name", "zn"}, {"body", "housing"}, {"electrode", "bias_neg"}, {"area_m2", 2e-4}},
                   {{"name", "w"}, {"body", "housing"}, {"electrode", "ground"}, {"area_m2", 1e-3}}};
  j["pairs"] = {{{"housing", "zb"}, {"tm_area_m2", 2e-4}, {"housing_area_m2", 2e-4}, {"gap_m", 0.0035}},
                {{"housing", "zn"}, {"tm_area_m2", 2e-4}, {"housing_area_m2", 2e-4}, {"gap_m", 0.0035}},
                {{"housing", "w"}, {"tm_area_m2", 1e-2}, {"housing_area_m2", 1e-2}, {"gap_m", 0.004}}};
  auto src = [](const std::string& name, double tm, double h) {
    json s = {{"name", name}, {"center_nm", 250.0}, {"fwhm_nm", 2.0}, {"photons", 1000}, {"escaped", 0.0}, {"escaped_stderr", 0.0}};
    s["surfaces"] = {{{"name", "tm"}, {"absorbed", 3 * tm}}, {{"name", "zb"}, {"absorbed", h}}, {{"name", "zn"}, {"absorbed", h}}, {{"name", "w"}, {"absorbed", h}}};
    s["pairs"] = json::array();
    for (const char* p : {"zb", "zn", "w"})
      s["pairs"].push_back({{"housing", p}, {"tm_absorbed", tm}, {"housing_absorbed", h},
                            {"tm_spectrum", {tm / 4, tm / 2, tm / 4}}, {"housing_spectrum", {h / 4, h / 2, h / 4}}});
    return s;
  };
  j["sources"] = {src("led_tm", 0.15, 0.05), src("led_eh", 0.05, 0.2)};
  return j;
}

const char* kEmission =
    "[photoemission]\nwork_function_eV = 4.2\npeak_fraction = 0.2\nquantum_yield.test_mass = 3.1e-5\nquantum_yield.housing = 1.3e-5\n"
    "[electrodes]\nbias_V = 1.0\ntm_capacitance_pF = 34.2\n[sources.led_tm]\npower_nW = 20.0\n[sources.led_eh]\npower_nW = 20.0\n";

std::filesystem::path setup(const std::string& tag, const json& abs = absorption(), const std::string& emission = kEmission) {
  const auto dir = test::temp_dir(tag);
  test::write_text(dir / "abs.json", abs.dump());
  test::write_text(dir / "em.toml", emission);
  return dir;
}
}  // namespace

TEST(CliEmission, CurvesEquilibriaAndPlantAreConsistent) {
  const auto dir = setup("emission");
  auto r = test::run("emission abs.json --config em.toml --out out --bias -1,1 --vtm -2:0.01:2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::istringstream csv(test::read_text(dir / "out/curves.csv"));
  std::string line;
  std::getline(csv, line);
  EXPECT_EQ(line, "source,bias_V,vtm_V,rate_e_per_s,dvdt_V_per_s");
  int rows = 0;
  double rate_at_0 = 0;
  while (std::getline(csv, line)) {
    ++rows;
    if (line.rfind("led_tm,1,0.1,", 0) == 0) rate_at_0 = std::stod(line.substr(13, line.find(',', 13) - 13));
  }
  EXPECT_EQ(rows, 2 * 2 * 401);
  const json eq = json::parse(test::read_text(dir / "out/equilibria.json"));
  ASSERT_TRUE(eq.contains("equilibria"));
  for (const auto& e : eq["equilibria"])
    for (const char* k : {"source", "bias_V", "equilibrium_V", "slope_per_s"}) EXPECT_TRUE(e.contains(k));
  // At exactly 0 V this crafted sensor (no injection) has zero slope: F'(0) = 0. Linearise at 0.1 V.
  r = test::run("linearize abs.json --config em.toml --out plant.json --vtm 0.1", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json p = json::parse(test::read_text(dir / "plant.json"));
  EXPECT_EQ(p["format"], "photocharge.plant/1");
  EXPECT_EQ(p["modes"].size(), 4u);
  for (const auto& m : p["modes"])
    for (const char* k : {"source", "bias_V", "power_nW", "rate_e_per_s", "dvdt_V_per_s", "A_TM_per_s", "k_bias_per_s", "equilibrium_V",
                          "A_bias_per_s", "B_bias_per_V_s", "C_V_per_s", "rate_e_per_s_per_nW"})
      EXPECT_TRUE(m.contains(k)) << k;
  // PLANT.json's rate at the operating point equals the curve's.
  EXPECT_EQ(p["modes"][0]["source"], "led_tm");
  EXPECT_EQ(p["modes"][0]["bias_V"], 1.0);
  EXPECT_NEAR(p["modes"][0]["rate_e_per_s"].get<double>(), rate_at_0, 1e-8 * std::abs(rate_at_0));
  // The switching principle: charging mode = largest positive dV/dt, discharging = most negative.
  const auto& a = p["actuator"];
  double best_pos = 0, best_neg = 0;
  for (const auto& m : p["modes"]) {
    best_pos = std::max(best_pos, m["dvdt_V_per_s"].get<double>());
    best_neg = std::min(best_neg, m["dvdt_V_per_s"].get<double>());
  }
  EXPECT_NEAR(a["rho_pos_mV_per_s"].get<double>(), best_pos * 1e3, 1e-12);
  EXPECT_NEAR(a["rho_neg_mV_per_s"].get<double>(), -best_neg * 1e3, 1e-12);
  EXPECT_GT(a["k_p_per_s"].get<double>(), 0);
  std::filesystem::remove_all(dir);
}

TEST(CliEmission, BadInputsGiveOneLineAndExit2) {
  json other = absorption();
  other["format"] = "photocharge.absorption/2";
  json foreign = absorption();
  foreign.erase("format");
  const std::string em = kEmission;
  auto replace = [](std::string s, const std::string& a, const std::string& b) { return s.replace(s.find(a), a.size(), b); };
  struct Case {
    const char* name;
    json abs;
    std::string emission, args, what;
  };
  const std::vector<Case> cases = {
      {"other version", other, em, "", "photocharge.absorption/1"},
      {"not ours", foreign, em, "", "not a photocharge absorption table"},
      {"no power", absorption(), replace(em, "[sources.led_eh]\npower_nW = 20.0\n", ""), "", "has no [sources.led_eh] power_nW"},
      {"negative QY", absorption(), replace(em, "quantum_yield.housing = 1.3e-5", "quantum_yield.housing = -1.3e-5"), "", "must be >= 0"},
      {"negative power", absorption(), replace(em, "power_nW = 20.0", "power_nW = -1.0"), "", "must be >= 0"},
      {"m = 1", absorption(), replace(em, "peak_fraction = 0.2", "peak_fraction = 1.0"), "", "(0, 1)"},
      {"m = 0", absorption(), replace(em, "peak_fraction = 0.2", "peak_fraction = 0.0"), "", "(0, 1)"},
      {"empty bias list", absorption(), em, "--bias ''", "empty list"},
      {"unknown key", absorption(), em + "[electrodes2]\nx = 1\n", "", "unknown key 'electrodes2'"},
      {"bad vtm", absorption(), em, "--vtm 1:0:2", "STEP must be positive"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const auto dir = setup("emission-bad", c.abs, c.emission);
    const auto r = test::run("emission abs.json --config em.toml --out out " + c.args, dir);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_EQ(r.err.rfind("photocharge: error: ", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(c.what), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "out/curves.csv"));
    std::filesystem::remove_all(dir);
  }
}

// The actuator's authority: at the configured powers in every PLANT.json, and at a power cap
// with --max-power-nW. The rates are linear in the LED power (photons per second), so the
// chosen modes' rates at the cap are the configured ones times cap / configured power.
TEST(CliEmission, LinearizeStatesTheAuthorityAtACap) {
  const auto dir = test::temp_dir("authority");
  const std::string abs = PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/absorption.json";
  const std::string em = PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml";
  auto r = test::run("linearize " + abs + " --config " + em + " --max-power-nW 30 --out p.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json p = json::parse(test::read_text(dir / "p.json"));
  const json& a = p["authority"];
  const json& cap = p["authority_at_cap"];
  double power_pos = 0, power_neg = 0;
  for (const auto& m : p["modes"]) {
    if (m["source"] == p["actuator"]["positive_mode"]["source"] && m["bias_V"] == p["actuator"]["positive_mode"]["bias_V"]) power_pos = m["power_nW"];
    if (m["source"] == p["actuator"]["negative_mode"]["source"] && m["bias_V"] == p["actuator"]["negative_mode"]["bias_V"]) power_neg = m["power_nW"];
  }
  ASSERT_GT(power_pos, 0);
  ASSERT_GT(power_neg, 0);
  EXPECT_NEAR(cap["charging_e_per_s"].get<double>(), a["charging_e_per_s"].get<double>() * 30 / power_pos, 1e-9 * a["charging_e_per_s"].get<double>());
  EXPECT_NEAR(cap["discharging_e_per_s"].get<double>(), a["discharging_e_per_s"].get<double>() * 30 / power_neg,
              1e-9 * std::abs(a["discharging_e_per_s"].get<double>()));
  EXPECT_LT(cap["discharging_e_per_s"].get<double>(), 0);
  r = test::run("linearize " + abs + " --config " + em + " --max-power-nW -3 --out q.json", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_FALSE(std::filesystem::exists(dir / "q.json"));
  std::filesystem::remove_all(dir);
}

// yield_model: a Fowler yield moves the equilibria (every bin's yield scales with (E - phi)^2),
// and bad yield inputs are refused with one line.
TEST(CliEmission, YieldModelsChangeTheCurvesAndBadYieldInputsAreRefused) {
  const auto dir = test::temp_dir("yield");
  const std::string abs = PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/absorption.json";
  const std::string base = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml");
  auto with = [&](const std::string& keys) {
    std::string s = base;
    s.replace(s.find("[photoemission]\n"), 16, "[photoemission]\n" + keys);
    return s;
  };
  test::write_text(dir / "c.toml", base);
  test::write_text(dir / "f.toml", with("yield_model = \"fowler\"\n"));
  ASSERT_EQ(test::run("emission " + abs + " --config c.toml --out c --bias 1 --vtm -2:0.01:2", dir).exit_code, 0);
  const auto r = test::run("emission " + abs + " --config f.toml --out f --bias 1 --vtm -2:0.01:2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(test::read_text(dir / "c/curves.csv"), test::read_text(dir / "f/curves.csv"));
  struct Case {
    const char* keys;
    const char* csv;
    const char* what;
  } cases[] = {
      {"yield_model = \"quadratic\"\n", nullptr, "must be constant, fowler or table"},
      {"yield_model = \"table\"\n", nullptr, "needs yield_table"},
      {"yield_model = \"table\"\nyield_table = \"y.csv\"\n", "wavelength_nm,relative_yield\n200,1.0\n250,-0.5\n300,1.0\n", "y.csv:3:1: relative_yield must be >= 0"},
      {"yield_model = \"table\"\nyield_table = \"y.csv\"\n", "wavelength_nm,relative_yield\n245,1.0\n255,1.0\n", "outside the table"},
      {"yield_model = \"table\"\nyield_table = \"y.csv\"\n", "wavelength,yield\n200,1\n300,1\n", "expected the header 'wavelength_nm,relative_yield'"},
      {"yield_model = \"fowler\"\nyield_reference_nm = 320.0\n", nullptr, "not above the work function"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.keys);
    if (c.csv) test::write_text(dir / "y.csv", c.csv);
    test::write_text(dir / "bad.toml", with(c.keys));
    const auto b = test::run("emission " + abs + " --config bad.toml --out bad", dir);
    EXPECT_EQ(b.exit_code, 2);
    EXPECT_EQ(test::line_count(b.err), 1) << b.err;
    EXPECT_NE(b.err.find(c.what), std::string::npos) << b.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "bad/curves.csv"));
  }
  std::filesystem::remove_all(dir);
}

// Energy/angle distributions and pulsed light through the binary: duty 1 is continuous light
// byte for byte; two complementary half-duty windows of the phase scan add up to the continuous
// rate; a cosine law changes the curves; bad inputs are one line, exit 2, no outputs.
TEST(CliEmission, PulsesAndDistributionsEndToEnd) {
  const auto dir = test::temp_dir("pulse");
  const std::string abs = PHOTOCHARGE_SOURCE_DIR "/examples/default-sensor/absorption.json";
  const std::string base = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml");
  auto with = [&](const std::string& pe, const std::string& led_tm) {
    std::string s = base;
    s.replace(s.find("[photoemission]\n"), 16, "[photoemission]\n" + pe);
    s.replace(s.find("power_nW = 25.0\n"), 16, "power_nW = 25.0\n" + led_tm);
    return s;
  };
  test::write_text(dir / "c.toml", base);
  test::write_text(dir / "d1.toml", with("", "pulse = { phase_deg = 77.0, duty = 1.0 }\n"));
  test::write_text(dir / "cos.toml", with("angular_distribution = \"cosine\"\n", ""));
  const std::string args = " --bias 1,-1 --vtm -2:0.01:2";
  ASSERT_EQ(test::run("emission " + abs + " --config c.toml --out c" + args, dir).exit_code, 0);
  ASSERT_EQ(test::run("emission " + abs + " --config d1.toml --out d1" + args, dir).exit_code, 0);
  ASSERT_EQ(test::run("emission " + abs + " --config cos.toml --out cos" + args, dir).exit_code, 0);
  EXPECT_EQ(test::read_text(dir / "c/curves.csv"), test::read_text(dir / "d1/curves.csv"));
  EXPECT_NE(test::read_text(dir / "c/curves.csv"), test::read_text(dir / "cos/curves.csv"));

  const auto r = test::run("emission " + abs + " --config c.toml --out scan --bias 1,-1 --vtm -2:0.01:2 --phase-scan 0.5 --phase-step-deg 30", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  // Continuous rates at V_TM = 0 from curves.csv, by source and bias.
  std::map<std::string, double> cont;
  for (const auto& line : test::lines(test::read_text(dir / "c/curves.csv"))) {
    const auto f = test::split(line, ',');
    if (f.size() == 5 && f[2] == "0") cont[f[0] + "," + f[1]] = std::stod(f[3]);
  }
  std::map<std::string, double> scan;  // source,bias,phase -> rate
  int rows = 0;
  for (const auto& line : test::lines(test::read_text(dir / "scan/phase_scan.csv"))) {
    const auto f = test::split(line, ',');
    if (f.size() < 8 || f[0] == "source") continue;
    ++rows;
    scan[f[0] + "," + f[1] + "," + f[3]] = std::stod(f[4]);
  }
  EXPECT_EQ(rows, 2 * 2 * 12);
  ASSERT_EQ(cont.size(), 4u);
  for (const auto& [key, c] : cont)
    for (int ph = 0; ph < 180; ph += 30) {
      const double sum = scan.at(key + "," + std::to_string(ph)) + scan.at(key + "," + std::to_string(ph + 180));
      EXPECT_NEAR(sum, c, 1e-6 * std::abs(c)) << key << " at " << ph;  // 10-digit CSV and the 1 meV Hermite tables
    }

  struct Case {
    std::string pe, led, what;
  } cases[] = {
      {"energy_distribution = \"maxwell\"\n", "", "must be triangular, uniform or fowler_dubridge"},
      {"angular_distribution = \"isotropic\"\n", "", "must be normal or cosine"},
      {"temperature_K = 300.0\n", "", "parameter of energy_distribution = \"fowler_dubridge\" only"},
      {"energy_distribution = \"fowler_dubridge\"\ntemperature_K = -3.0\n", "", "must be in [1, 5000] K"},
      {"", "pulse = { phase_deg = 0.0, duty = 0.0 }\n", "must be in (0, 1]"},
      {"", "pulse = { phase_deg = 0.0, duty = 1.5 }\n", "must be in (0, 1]"},
      {"", "pulse = { phase_deg = 0.0 }\n", "missing required key 'duty'"},
      {"", "pulse = { phase_deg = 0.0, duty = 0.5, width = 1 }\n", "unknown key"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.pe + c.led);
    test::write_text(dir / "bad.toml", with(c.pe, c.led));
    const auto b = test::run("emission " + abs + " --config bad.toml --out bad", dir);
    EXPECT_EQ(b.exit_code, 2);
    EXPECT_EQ(test::line_count(b.err), 1) << b.err;
    EXPECT_NE(b.err.find(c.what), std::string::npos) << b.err;
    EXPECT_NE(b.err.find("bad.toml:"), std::string::npos) << b.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "bad/curves.csv"));
  }
  const auto d = test::run("emission " + abs + " --config c.toml --out bad --phase-scan 1.5", dir);
  EXPECT_EQ(d.exit_code, 2);
  EXPECT_NE(d.err.find("--phase-scan: the duty must be in (0, 1)"), std::string::npos) << d.err;
  std::filesystem::remove_all(dir);
}

// A mode of several sources: [combinations.both] lights led_tm and led_eh at 3:1. The model is
// linear in each source's power, so the combination's rate at power P is, at every bias and V_TM,
// 0.75 P led_tm's rate per watt + 0.25 P led_eh's (each read from the same curves.csv at its own
// configured power); PLANT.json lists both of its modes and the switching principle chooses among
// single and combined modes. Bad combinations are refused with one line.
TEST(CliEmission, AModeOfSeveralSourcesIsTheSumOfItsSourcesAtTheirShares) {
  const std::string em = std::string(kEmission) + "[combinations.both]\nsources = { led_tm = 3.0, led_eh = 1.0 }\npower_nW = 40.0\n";
  const auto dir = setup("emission-combined", absorption(), em);
  auto r = test::run("emission abs.json --config em.toml --out out --bias -1,1 --vtm -1:0.25:1", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::map<std::string, double> rate;  // "source bias vtm" -> e/s
  for (const auto& line : test::lines(test::read_text(dir / "out/curves.csv"))) {
    const auto c = test::split(line, ',');
    if (c[0] == "source") continue;
    rate[c[0] + " " + c[1] + " " + c[2]] = std::stod(c[3]);
  }
  int checked = 0;
  for (const auto& [key, v] : rate) {
    if (key.rfind("both ", 0) != 0) continue;
    const std::string rest = key.substr(5);
    const double expect = 40.0 * (0.75 * rate.at("led_tm " + rest) / 20.0 + 0.25 * rate.at("led_eh " + rest) / 20.0);
    EXPECT_NEAR(v, expect, 1e-9 * std::abs(expect) + 1e-9) << key;
    ++checked;
  }
  EXPECT_EQ(checked, 2 * 9);
  r = test::run("linearize abs.json --config em.toml --out plant.json --vtm 0.1", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json p = json::parse(test::read_text(dir / "plant.json"));
  EXPECT_EQ(p["modes"].size(), 6u);
  int both = 0;
  for (const auto& m : p["modes"]) both += m["source"] == "both";
  EXPECT_EQ(both, 2);
  // Refused: one source, a source the table lacks, a name a source has, no power.
  const char* bad[][2] = {{"[combinations.one]\nsources = { led_tm = 1.0 }\npower_nW = 10.0\n", "at least two sources"},
                          {"[combinations.x]\nsources = { led_tm = 1.0, uv9 = 1.0 }\npower_nW = 10.0\n", "names no source of the absorption table"},
                          {"[combinations.led_tm]\nsources = { led_tm = 1.0, led_eh = 1.0 }\npower_nW = 10.0\n", "is the name of a source"},
                          {"[combinations.y]\nsources = { led_tm = 1.0, led_eh = 1.0 }\n", "missing required key 'power_nW'"},
                          {"[combinations.z]\nsources = { led_tm = 1.0, led_eh = 0.0 }\npower_nW = 10.0\n", "must be > 0"}};
  for (const auto& b : bad) {
    test::write_text(dir / "bad.toml", std::string(kEmission) + b[0]);
    r = test::run("linearize abs.json --config bad.toml --out bad.json", dir);
    EXPECT_EQ(r.exit_code, 2) << b[0] << r.err;
    EXPECT_NE(r.err.find("bad.toml:"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(b[1]), std::string::npos) << r.err;
    EXPECT_EQ(test::lines(r.err).size(), 1u) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "bad.json"));
  }
  std::filesystem::remove_all(dir);
}
