// The real binary: `photocharge electrons` on the default sensor with a coarse P1 field (its
// outputs, their invariants and their independence of the thread count) and on bad inputs (one
// line, exit 2, nothing written).
#include <gtest/gtest.h>

#include <cmath>
#include <map>
#include <nlohmann/json.hpp>

#include "../capacitance_meshes.hpp"
#include "support.hpp"

using namespace photocharge;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {
const std::string kConfig = PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml";

/// rates.csv as "source bias vtm" -> (rate, stderr), the keys as curves.csv's rows name them.
std::map<std::string, std::pair<double, double>> rates_by_point(const fs::path& csv) {
  std::map<std::string, std::pair<double, double>> m;
  for (const auto& line : test::lines(test::read_text(csv))) {
    const auto c = test::split(line, ',');
    if (c[0] == "mode") continue;
    m[c[1] + " " + std::to_string(std::stod(c[2])) + " " + std::to_string(std::stod(c[3]))] = {std::stod(c[4]), std::stod(c[5])};
  }
  return m;
}
/// curves.csv's rows as (its "source bias vtm" key, the rate).
std::vector<std::pair<std::string, double>> curve_points(const fs::path& csv) {
  std::vector<std::pair<std::string, double>> v;
  for (const auto& line : test::lines(test::read_text(csv))) {
    const auto c = test::split(line, ',');
    if (c[0] == "source") continue;
    v.push_back({c[0] + " " + std::to_string(std::stod(c[1])) + " " + std::to_string(std::stod(c[2])), std::stod(c[3])});
  }
  return v;
}

fs::path prepared() {
  const auto dir = test::temp_dir("electrons");
  EXPECT_EQ(test::run("geometry --out sensor", dir).exit_code, 0);
  auto r = test::run("trace sensor/sensor.toml --out abs.json --photons 40000", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  r = test::run("field sensor/sensor.toml --order 1 --out f", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  return dir;
}
}  // namespace

TEST(CliElectrons, DefaultSensorOutputsAreConsistentAndIndependentOfThreads) {
  const auto dir = prepared();
  const std::string base = "electrons abs.json --field f.json --config " + kConfig + " --electrons 4000 --vtm -1:1:1";
  auto r = test::run(base + " --out e1 --threads 1", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run(base + " --out e2 --threads 2", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  for (const char* f : {"rates.csv", "fates.csv", "fates.md", "trajectories.vtp"})
    EXPECT_EQ(test::read_text(dir / "e1" / f), test::read_text(dir / "e2" / f)) << f;
  EXPECT_TRUE(fs::exists(dir / "e1" / "rates.png"));
  const json j = json::parse(test::read_text(dir / "e1" / "electrons.json"));
  EXPECT_EQ(j["schema"], "photocharge.electrons/1");
  EXPECT_EQ(j["electrons_per_source"], 4000);
  EXPECT_EQ(j["stuck"], 0);
  EXPECT_LE(j["energy"]["max_error_eV"].get<double>(), 1e-9);
  ASSERT_EQ(j["modes"].size(), 4u);  // two sources, two bias signs
  // rates.csv: one row per mode and potential, the error positive, the planar rate beside it.
  const auto rows = test::lines(test::read_text(dir / "e1" / "rates.csv"));
  ASSERT_EQ(rows.size(), 1u + 4 * 3) << rows.size();
  EXPECT_EQ(rows[0], "mode,source,bias_V,vtm_V,rate_e_per_s,stderr_e_per_s,planar_field_couplings_rate_e_per_s,discretisation_e_per_s");
  for (std::size_t i = 1; i < rows.size(); ++i) {
    const auto c = test::split(rows[i], ',');
    ASSERT_EQ(c.size(), 8u) << rows[i];
    EXPECT_TRUE(std::isfinite(std::stod(c[4])));
    EXPECT_GT(std::stod(c[5]), 0) << rows[i];
  }
  // Each mode's rate falls as the TM's potential rises (more electrons held back, more drawn in),
  // well beyond its errors from -1 V to +1 V.
  for (std::size_t k = 0; k < 4; ++k) {
    const auto lo = test::split(rows[1 + 3 * k], ','), hi = test::split(rows[3 + 3 * k], ',');
    EXPECT_GT(std::stod(lo[4]) - std::stod(hi[4]), 3 * std::hypot(std::stod(lo[5]), std::stod(hi[5]))) << rows[1 + 3 * k];
  }
  // fates.csv: every group's fractions sum to 1 (every electron lands somewhere or is stuck).
  const auto fates = test::lines(test::read_text(dir / "e1" / "fates.csv"));
  ASSERT_GT(fates.size(), 4u);
  for (std::size_t i = 1; i < fates.size(); ++i) {
    const auto c = test::split(fates[i], ',');
    ASSERT_EQ(c.size(), 16u) << fates[i];
    double sum = 0;
    for (std::size_t k = 6; k < c.size(); ++k) sum += std::stod(c[k]);
    EXPECT_NEAR(sum, 1.0, 1e-5) << fates[i];
  }
  // 200 trajectories for ParaView.
  EXPECT_NE(test::read_text(dir / "e1" / "trajectories.vtp").find("NumberOfLines=\"200\""), std::string::npos);

  // [electrons] control = "none": the counts alone, which the controlled run records beside its
  // estimate (the same electrons), and the planar control shrinks the TM light's error.
  EXPECT_EQ(j["control"], "planar");
  test::write_text(dir / "none.toml", test::read_text(kConfig) + "\n[electrons]\ncontrol = \"none\"\n");
  r = test::run("electrons abs.json --field f.json --config none.toml --electrons 4000 --vtm -1:1:1 --out none", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json none = json::parse(test::read_text(dir / "none" / "electrons.json"));
  EXPECT_EQ(none["control"], "none");
  for (std::size_t k = 0; k < 4; ++k) {
    const json &c = j["modes"][k], &p = none["modes"][k];
    EXPECT_EQ(p["rate_e_per_s"].get<double>(), c["counts_rate_e_per_s"].get<double>()) << c["mode"];
    EXPECT_EQ(p["stderr_e_per_s"].get<double>(), c["counts_stderr_e_per_s"].get<double>()) << c["mode"];
    EXPECT_EQ(p["variance_reduction"].get<double>(), 1.0);
  }
  EXPECT_GT(j["modes"][0]["variance_reduction"].get<double>(), 2.0) << j["modes"][0];

  // --mode: one mode alone gives that mode's rows of the full run, to the last digit.
  r = test::run(base + " --out one --mode 'led_eh -'", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto one = test::lines(test::read_text(dir / "one" / "rates.csv"));
  ASSERT_EQ(one.size(), 4u);
  for (std::size_t i = 1; i < 4; ++i) EXPECT_EQ(one[i], rows[9 + i]);
  EXPECT_EQ(json::parse(test::read_text(dir / "one" / "electrons.json"))["modes"].size(), 1u);

  // Sites from every photon against those of the first 4000 photons (the trace has 40000): each
  // surface's emission is the whole trace's either way (the ratio estimator: equal to rounding
  // where the prefix reached the surface), the
  // rates agree within 3.5 combined standard errors (12 comparisons; 3.5 sigma keeps the
  // family-wise false alarm below 1 %).
  r = test::run(base + " --out all --site-photons 0", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run(base + " --out few --site-photons 4000", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json all = json::parse(test::read_text(dir / "all" / "electrons.json"));
  const json few = json::parse(test::read_text(dir / "few" / "electrons.json"));
  for (std::size_t s = 0; s < 2; ++s) {
    const json &a = all["sources"][s], &f = few["sources"][s];
    EXPECT_EQ(a["site_photons"], 40000);
    EXPECT_EQ(f["site_photons"], 4000);
    EXPECT_LT(f["sites"].get<double>(), 0.2 * a["sites"].get<double>());
    // All of it but the emission of surfaces the prefix never reached (stated, and small).
    const double missed = f["unsampled_emission_fraction"].get<double>();
    EXPECT_LT(missed, 1e-4);
    EXPECT_NEAR(f["emission_e_per_s"].get<double>(), a["emission_e_per_s"].get<double>() * (1 - missed), 1e-9 * a["emission_e_per_s"].get<double>());
    EXPECT_NEAR(f["tm_emission_fraction"].get<double>(), a["tm_emission_fraction"].get<double>(), missed + 1e-9);
  }
  const auto ra = test::lines(test::read_text(dir / "all" / "rates.csv")), rf = test::lines(test::read_text(dir / "few" / "rates.csv"));
  ASSERT_EQ(ra.size(), rf.size());
  for (std::size_t i = 1; i < ra.size(); ++i) {
    const auto a = test::split(ra[i], ','), f = test::split(rf[i], ',');
    EXPECT_LE(std::abs(std::stod(a[4]) - std::stod(f[4])), 3.5 * std::hypot(std::stod(a[5]), std::stod(f[5]))) << ra[i] << " / " << rf[i];
    EXPECT_EQ(a[6], f[6]);  // the planar model's rate: the table's
  }
}

TEST(CliElectrons, BadInputsGetOneLineExitTwoAndNothingWritten) {
  const auto dir = prepared();
  json other = json::parse(test::read_text(dir / "f.json"));
  other["provenance"]["mesh_sha256"] = std::string(64, '0');
  fs::copy_file(dir / "f.vtu", dir / "other.vtu");
  other["mesh_file"] = "other.vtu";
  test::write_text(dir / "other.json", other.dump());
  test::write_text(dir / "phases.toml", test::read_text(kConfig) + "\n[electrons]\nphases = 8\n");
  test::write_text(dir / "count.toml", test::read_text(kConfig) + "\n[electrons]\nelectrons = 1e12\n");
  test::write_text(dir / "control.toml", test::read_text(kConfig) + "\n[electrons]\ncontrol = \"regression\"\n");
  const std::string tail = " --config " + kConfig + " --out out";
  struct Case {
    std::string args, expect;
  };
  for (const Case& c : std::vector<Case>{
           {"electrons abs.json --field other.json" + tail, "another mesh"},
           {"electrons abs.json --field f.json --electrons 5" + tail, "--electrons"},
           {"electrons abs.json --field f.json --vtm 1:0.5:0" + tail, "--vtm"},
           {"electrons abs.json --field f.json --vtm 0.5" + tail, "at least two"},
           {"electrons abs.json --field f.json --vtm a,b" + tail, "--vtm"},
           {"electrons missing.json --field f.json" + tail, "missing.json"},
           {"electrons abs.json --field missing.json" + tail, "missing.json"},
           {"electrons abs.json --field f.json --trajectories -1" + tail, "--trajectories"},
           {"electrons abs.json --field f.json --site-photons -5" + tail, "--site-photons"},
           {"electrons abs.json --field f.json --config phases.toml --out out", "phases.toml:"},
           {"electrons abs.json --field f.json --config count.toml --out out", "electrons"},
           {"electrons abs.json --field f.json --config control.toml --out out", "control.toml:"},
           {"electrons abs.json --field f.json --mode 'led_tm' --out out --config " + kConfig, "--mode: no mode 'led_tm'"},
       }) {
    const auto r = test::run(c.args, dir);
    EXPECT_EQ(r.exit_code, 2) << c.args << "\n" << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << c.args << "\n" << r.err;
    EXPECT_NE(r.err.find("photocharge: error:"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.args << "\n" << r.err;
    EXPECT_FALSE(fs::exists(dir / "out")) << c.args;
  }
}

// [electrons.reflection] through the binary: "none" (and a constant law with zero probabilities)
// writes the very files of a config without the key; with Furman-Pivi's law on every surface and
// a per-surface constant law the same electrons' first landings are the fates without reflection
// (each mode's rate_without_reflection is the reflection-free run's counts estimate, bit for bit),
// the change is the difference of the two with its paired error, every reflected flight is
// counted, and a plant refuses the reflection-free run's rates for the reflecting config. Bad
// reflection keys: one line at their file and line, exit 2.
TEST(CliElectrons, ReflectionAtTheSurfacesIsItsOwnConfigAndNoneChangesNothing) {
  const auto dir = prepared();
  const std::string paper = test::read_text(kConfig);
  test::write_text(dir / "none.toml", paper + "\n[electrons.reflection]\nmodel = \"none\"\n");
  test::write_text(dir / "zero.toml", paper + "\n[electrons.reflection]\nmodel = \"constant\"\nelastic = 0.0\n");
  test::write_text(dir / "fp.toml", paper + "\n[electrons.reflection]\nmodel = \"furman_pivi\"\nmax_reflections = 50\n"
                                           "[electrons.reflection.surfaces.tm]\nmodel = \"constant\"\nelastic = 0.2\nrediffused = 0.1\n"
                                           "elastic_direction = \"lambertian\"\n");
  const std::string base = "electrons abs.json --field f.json --electrons 4000 --vtm -1:1:1 --trajectories 0";
  for (const char* c : {"plain", "none", "zero", "fp"}) {
    const auto r = test::run(base + " --config " + (std::string(c) == "plain" ? kConfig : std::string(c) + ".toml") + " --out " + c, dir);
    ASSERT_EQ(r.exit_code, 0) << c << r.err;
  }
  for (const char* c : {"none", "zero"})
    for (const char* f : {"rates.csv", "fates.csv", "fates.md"}) EXPECT_EQ(test::read_text(dir / c / f), test::read_text(dir / "plain" / f)) << c << " " << f;
  const json plain = json::parse(test::read_text(dir / "plain/electrons.json"));
  const json fp = json::parse(test::read_text(dir / "fp/electrons.json"));
  EXPECT_EQ(plain["reflection"]["model"], "none");
  EXPECT_EQ(plain["provenance"]["emission_sha256"], json::parse(test::read_text(dir / "none/electrons.json"))["provenance"]["emission_sha256"]);
  EXPECT_NE(plain["provenance"]["emission_sha256"], fp["provenance"]["emission_sha256"]);
  const json& laws = fp["reflection"]["surfaces"];
  EXPECT_EQ(laws["tm"]["model"], "constant");
  EXPECT_EQ(laws["tm"]["elastic"], 0.2);
  EXPECT_EQ(laws["tm"]["elastic_direction"], "lambertian");
  EXPECT_EQ(laws["wall_x_pos"]["model"], "furman_pivi");
  EXPECT_EQ(fp["reflection"]["max_reflections"], 50);
  EXPECT_GT(fp["reflection"]["reflected_flights"].get<long long>(), 0);
  EXPECT_GE(fp["reflection"]["reflections"].get<long long>(), fp["reflection"]["reflected_flights"].get<long long>());
  ASSERT_EQ(plain["modes"].size(), fp["modes"].size());
  for (std::size_t k = 0; k < fp["modes"].size(); ++k) {
    const json &a = plain["modes"][k], &b = fp["modes"][k];
    SCOPED_TRACE(b["mode"].get<std::string>());
    ASSERT_TRUE(b.contains("reflection")) << b.dump();
    EXPECT_FALSE(a.contains("reflection"));
    const json& rf = b["reflection"];
    EXPECT_EQ(rf["rate_without_reflection_e_per_s"].get<double>(), a["counts_rate_e_per_s"].get<double>());
    EXPECT_EQ(rf["rate_without_reflection_stderr_e_per_s"].get<double>(), a["counts_stderr_e_per_s"].get<double>());
    EXPECT_NEAR(rf["change_e_per_s"].get<double>(), b["counts_rate_e_per_s"].get<double>() - a["counts_rate_e_per_s"].get<double>(),
                1e-9 * std::abs(a["counts_rate_e_per_s"].get<double>()) + 1e-6);
    EXPECT_GT(rf["change_stderr_e_per_s"].get<double>(), 0);
    EXPECT_GT(rf["reflected_fraction"].get<double>(), 0);
    EXPECT_LT(rf["reflected_fraction"].get<double>(), 1);
    // The rate by generation adds up to the counts' rate with reflection.
    const json& gen = rf["by_generation"];
    const double sum = gen["primary_e_per_s"].get<double>() + gen["reflected_e_per_s"].get<double>() + gen["secondaries_e_per_s"].get<double>();
    EXPECT_NEAR(sum, b["counts_rate_e_per_s"].get<double>(), 1e-9 * std::abs(b["counts_rate_e_per_s"].get<double>()) + 1e-6);
    EXPECT_GT(gen["reflected_stderr_e_per_s"].get<double>(), 0);
  }
  // A plant for the reflecting config refuses the rates flown without reflection.
  test::write_text(dir / "fp-plant.toml", test::read_text(dir / "fp.toml") + "\n");
  std::string cfg = test::read_text(dir / "fp.toml");
  cfg.replace(cfg.find("[photoemission]"), 15, "[photoemission]\ntransport = \"field\"\nrates = \"plain/rates.csv\"");
  test::write_text(dir / "fp-plant.toml", cfg);
  auto r = test::run("linearize abs.json --config fp-plant.toml --out p.json", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  EXPECT_NE(r.err.find("emission"), std::string::npos) << r.err;
  struct Case {
    std::string toml, expect;
  };
  for (const Case& c : std::vector<Case>{
           {"model = \"gold\"\n", "model: must be \"none\", \"constant\""},
           {"model = \"constant\"\nelastic = 1.5\n", "elastic: must be in [0, 1]"},
           {"model = \"constant\"\nelastic = 0.7\nrediffused = 0.5\n", "elastic + rediffused must be at most 1"},
           {"model = \"furman_pivi\"\nelastic = 0.1\n", "elastic: is the constant law's"},
           {"model = \"clean\"\nelastic_direction = \"mirror\"\n", "elastic_direction: must be \"specular\" or \"lambertian\""},
           {"model = \"clean\"\nmax_reflections = 0\n", "max_reflections: must be in [1, 10000]"},
           {"model = \"clean\"\nmax_reflections = 2.5\n", "max_reflections: must be a whole number"},
           {"model = \"constant\"\nelastic = nan\n", "elastic"},
           {"model = \"constant\"\nsecondary_yield = 11.0\n", "secondary_yield: must be in [0, 10]"},
           {"model = \"constant\"\nelastic = 1.0\nsecondary_yield = 1.0\n", "secondary_yield: needs absorbed impacts"},
           {"model = \"step\"\nsecondary_yield = 1.0\n", "secondary_yield: is the constant law's"},
           {"model = \"clean\"\nspecular = true\n", "unknown key"},
           {"model = \"clean\"\n[electrons.reflection.surfaces.no_such]\nmodel = \"none\"\n", "names no surface of the absorption table"},
       }) {
    test::write_text(dir / "bad.toml", paper + "\n[electrons.reflection]\n" + c.toml);
    r = test::run(base + " --config bad.toml --out bad", dir);
    EXPECT_EQ(r.exit_code, 2) << c.toml << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << c.toml << r.err;
    EXPECT_NE(r.err.find("bad.toml:"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(c.expect), std::string::npos) << c.toml << r.err;
    EXPECT_FALSE(fs::exists(dir / "bad")) << c.toml;
  }
  fs::remove_all(dir);
}

// field_in_time = "changing": the electrons fly through the injection drive's potentials at the
// times they pass. Beside them each mode carries the same electrons' quasi-static flights, which
// are the quasi-static run's bit for bit; the change is the counts' difference, the rate against
// the light's phase has one row per phase; a drive far slower than the flights changes nothing
// beyond its error; the config is its own fingerprint and a bad value is refused.
TEST(CliElectrons, FlightsThroughTheChangingFieldCarryTheirQuasiStaticTwin) {
  const auto dir = prepared();
  const std::string paper = test::read_text(kConfig);
  test::write_text(dir / "changing.toml", paper + "\n[electrons]\nfield_in_time = \"changing\"\n");
  test::write_text(dir / "slow.toml", paper + "\n[electrons]\nfield_in_time = \"changing\"\ndrive_frequency_Hz = 1.0\n");
  const std::string base = "electrons abs.json --field f.json --electrons 4000 --vtm -1:1:1 --trajectories 5";
  for (const char* c : {"changing", "slow"}) {
    const auto r = test::run(base + " --config " + c + ".toml --out " + c, dir);
    ASSERT_EQ(r.exit_code, 0) << c << r.err;
  }
  auto r = test::run(base + " --config " + kConfig + " --out qs", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto r2 = test::run(base + " --config changing.toml --out changing2 --threads 1", dir);
  ASSERT_EQ(r2.exit_code, 0) << r2.err;
  EXPECT_EQ(test::read_text(dir / "changing/rates.csv"), test::read_text(dir / "changing2/rates.csv"));
  const json qs = json::parse(test::read_text(dir / "qs/electrons.json"));
  for (const char* c : {"changing", "slow"}) {
    const json j = json::parse(test::read_text(dir / c / "electrons.json"));
    SCOPED_TRACE(c);
    EXPECT_EQ(j["transit"]["field_in_time"], "changing");
    EXPECT_NE(j["transit"]["static_field_assumption"].get<std::string>().find("is not made"), std::string::npos);
    EXPECT_NE(j["provenance"]["emission_sha256"], qs["provenance"]["emission_sha256"]);
    EXPECT_LE(j["energy"]["max_error_eV"].get<double>(), 1e-9);
    ASSERT_EQ(j["modes"].size(), qs["modes"].size());
    for (std::size_t k = 0; k < j["modes"].size(); ++k) {
      const json &a = qs["modes"][k], &b = j["modes"][k];
      SCOPED_TRACE(b["mode"].get<std::string>());
      ASSERT_TRUE(b.contains("field_in_time")) << b.dump();
      EXPECT_FALSE(a.contains("field_in_time"));
      const json& t = b["field_in_time"];
      EXPECT_EQ(t["quasi_static_rate_e_per_s"].get<double>(), a["rate_e_per_s"].get<double>());
      EXPECT_EQ(t["quasi_static_stderr_e_per_s"].get<double>(), a["stderr_e_per_s"].get<double>());
      const double change = b["counts_rate_e_per_s"].get<double>() - a["counts_rate_e_per_s"].get<double>();
      EXPECT_NEAR(t["change_e_per_s"].get<double>(), change, 1e-9 * std::abs(a["counts_rate_e_per_s"].get<double>()) + 1e-6);
      ASSERT_EQ(t["by_phase"].size(), 16u);  // the paper's 16 drive phases
      long long electrons = 0;
      double mean = 0;
      for (const json& p : t["by_phase"]) {
        electrons += p["electrons"].get<long long>();
        mean += p["changing_e_per_s"].get<double>() / 16;
        EXPECT_GE(p["changing_stderr_e_per_s"].get<double>(), 0);
      }
      EXPECT_EQ(electrons, 4000);
      EXPECT_NEAR(mean, b["counts_rate_e_per_s"].get<double>(), 1e-9 * std::abs(mean) + 1e-6);  // equal phases: the mean of the phases' rates
      if (std::string(c) == "slow") {
        // 1 Hz: the field moves by 2 pi f A T = 2e-5 V during a 550 ns flight.
        EXPECT_LE(std::abs(t["change_e_per_s"].get<double>()), 3 * t["change_stderr_e_per_s"].get<double>() + 1e-9);
      }
    }
  }
  // Nothing changes in time (no amplitude): said once, and the flights are the static ones.
  std::string still = paper;
  const auto amp = still.find("injection_amplitude_V");
  ASSERT_NE(amp, std::string::npos);
  still.replace(amp, still.find('\n', amp) - amp, "injection_amplitude_V = 0.0");
  test::write_text(dir / "still.toml", still + "\n[electrons]\nfield_in_time = \"changing\"\n");
  r = test::run(base + " --config still.toml --out still", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("field_in_time = \"changing\" has nothing to follow: the injection amplitude is 0"), std::string::npos) << r.err;
  EXPECT_FALSE(json::parse(test::read_text(dir / "still/electrons.json"))["modes"][0].contains("field_in_time"));
  for (const char* bad : {"field_in_time = \"dynamic\"\n", "field_in_time = 1.0\n"}) {
    test::write_text(dir / "bad.toml", paper + "\n[electrons]\n" + bad);
    r = test::run(base + " --config bad.toml --out bad", dir);
    EXPECT_EQ(r.exit_code, 2) << bad << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_NE(r.err.find("bad.toml:"), std::string::npos) << r.err;
    EXPECT_NE(r.err.find("field_in_time"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir / "bad"));
  }
  fs::remove_all(dir);
}

// transport = "field": emission and linearize read the traced rates (the curve passes through the
// traced points), PLANT.json says so, and a bias it was not traced at or rates of another mesh
// are refused.
TEST(CliElectrons, TheFieldTransportFeedsEmissionAndLinearize) {
  const auto dir = prepared();
  auto r = test::run("electrons abs.json --field f.json --config " + kConfig + " --electrons 2000 --vtm -1:0.5:1 --trajectories 0 --out e", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::string cfg = test::read_text(kConfig);
  const auto at = cfg.find("[photoemission]\n");
  ASSERT_NE(at, std::string::npos);
  cfg.insert(at + 16, "transport = \"field\"\nrates = \"e/rates.csv\"\n");
  test::write_text(dir / "field.toml", cfg);
  r = test::run("emission abs.json --config field.toml --vtm -1:0.5:1 --out em", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto traced = rates_by_point(dir / "e" / "rates.csv");
  ASSERT_EQ(traced.size(), 20u);  // 2 sources x 2 biases x 5 potentials
  int matched = 0;
  for (const auto& [key, rate] : curve_points(dir / "em" / "curves.csv")) {
    const auto it = traced.find(key);
    ASSERT_NE(it, traced.end()) << key;
    EXPECT_NEAR(rate, it->second.first, 1e-6 * std::abs(it->second.first) + 1e-6) << key;
    ++matched;
  }
  EXPECT_EQ(matched, 20);
  r = test::run("linearize abs.json --config field.toml --out plant.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(json::parse(test::read_text(dir / "plant.json"))["provenance"]["transport"], "field");
  // Refusals: a bias the rates were not traced at; no rates; rates of another mesh.
  r = test::run("emission abs.json --config field.toml --bias 2 --out x", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("traced at bias"), std::string::npos) << r.err;
  std::string none = test::read_text(kConfig);
  none.insert(none.find("[photoemission]\n") + 16, "transport = \"field\"\n");
  test::write_text(dir / "none.toml", none);
  r = test::run("emission abs.json --config none.toml --out x", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("needs rates"), std::string::npos) << r.err;
  json e = json::parse(test::read_text(dir / "e" / "electrons.json"));
  e["provenance"]["mesh_sha256"] = std::string(64, '1');
  test::write_text(dir / "e" / "electrons.json", e.dump());
  r = test::run("linearize abs.json --config field.toml --out p2.json", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("another mesh"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "x"));
  EXPECT_FALSE(fs::exists(dir / "p2.json"));
}

// transport = "field" with field = "FIELD.json" and no rates: emission and linearize fly the
// photoelectrons of the table they are given through that field ([electrons] count and seed),
// so the plant is that table's: its rates equal those of `photocharge electrons` on the same
// inputs within 3 sigma; PLANT.json records the flight's fingerprints; a scenario's plant (which
// cannot fly them) and a field of another mesh are refused with one line.
TEST(CliElectrons, AFieldWithoutRatesMakesThePlantFlyItsOwnElectrons) {
  const auto dir = prepared();
  auto r = test::run("electrons abs.json --field f.json --config " + kConfig + " --electrons 2000 --seed 5 --vtm -1:0.5:1 --trajectories 0 --out e", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  std::string cfg = test::read_text(kConfig);
  cfg.insert(cfg.find("[photoemission]\n") + 16, "transport = \"field\"\nfield = \"f.json\"\n");
  cfg += "\n[electrons]\nelectrons = 2000\nseed = 5\n";
  test::write_text(dir / "own.toml", cfg);
  r = test::run("emission abs.json --config own.toml --vtm -1:0.5:1 --out em", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto traced = rates_by_point(dir / "e" / "rates.csv");
  ASSERT_EQ(traced.size(), 20u);
  int matched = 0;
  for (const auto& [key, rate] : curve_points(dir / "em" / "curves.csv")) {
    const auto it = traced.find(key);
    ASSERT_NE(it, traced.end()) << key;
    EXPECT_LE(std::abs(rate - it->second.first), 3 * std::sqrt(2.0) * it->second.second + 1e-6 * std::abs(it->second.first)) << key;
    ++matched;
  }
  EXPECT_EQ(matched, 20);
  r = test::run("linearize abs.json --config own.toml --out plant.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json pv = json::parse(test::read_text(dir / "plant.json"))["provenance"];
  EXPECT_EQ(pv["transport"], "field");
  EXPECT_EQ(pv["electrons"]["field_sha256"].get<std::string>().size(), 64u) << pv.dump();
  // A scenario's plant cannot fly them: refused, naming what to give instead.
  std::string sc = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/photoemission/normal.toml");
  sc.replace(sc.find("absorption = "), sc.find('\n', sc.find("absorption = ")) - sc.find("absorption = "), "absorption = \"abs.json\"");
  sc.replace(sc.find("emission = "), sc.find('\n', sc.find("emission = ")) - sc.find("emission = "), "emission = \"own.toml\"");
  sc.replace(sc.find("capacitance = "), sc.find('\n', sc.find("capacitance = ")) - sc.find("capacitance = "), "");
  sc.replace(sc.find("duration_s = 9000.0"), 19, "duration_s = 10.0");
  test::write_text(dir / "sc.toml", sc);
  r = test::run("simulate sc.toml --out sim", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("rates = \"DIR/rates.csv\""), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "sim"));
  // A study builds its field plant itself: such a config is refused at the key.
  test::write_text(dir / "study.toml", "[emission]\nconfig = \"own.toml\"\n");
  r = test::run("run study.toml --out st", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("own.toml:"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("a study builds its field plant itself"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "st"));
  // A field of another mesh than the table's.
  json f = json::parse(test::read_text(dir / "f.json"));
  f["provenance"]["mesh_sha256"] = std::string(64, '2');
  test::write_text(dir / "g.json", f.dump());
  std::string other = cfg;
  other.replace(other.find("field = \"f.json\""), 16, "field = \"g.json\"");
  test::write_text(dir / "other.toml", other);
  r = test::run("emission abs.json --config other.toml --out x", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(test::lines(r.err).size(), 1u) << r.err;
  EXPECT_FALSE(fs::exists(dir / "x"));
}

// A plates-only sensor, the planar model's own geometry: a 40 x 40 x 10 mm TM slab 2 mm inside
// a box at the bias (one surface), lit by a 1-degree cone along the normal of its top face's
// centre (light reflects between that face and the housing's above it, within 0.3 mm of the
// axis: the field there is the plates' to exp(-pi 18 / 2)). With the normal law every electron
// moves along the axis, so through the field it crosses the gap iff its energy exceeds the
// plates' barrier: the field plant's rate is the planar model's at every V_TM and bias sign,
// within the counts' Monte Carlo error (the planar control off, so the comparison is not the
// closed form against itself), and so are the plants' rho+- from `linearize`.
TEST(CliElectrons, OnPlatesTheFieldPlantIsThePlanarPlant) {
  const auto dir = test::temp_dir("electrons-plates");
  std::string obj;
  const int faces[12][3] = {{1, 3, 2}, {1, 4, 3}, {5, 6, 7}, {5, 7, 8}, {1, 2, 6}, {1, 6, 5}, {2, 3, 7}, {2, 7, 6}, {3, 4, 8}, {3, 8, 7}, {4, 1, 5}, {4, 5, 8}};
  auto box = [&](const char* name, double hx, double hz, int base, bool inward) {
    obj += std::string("o ") + name + "\n";
    for (int k = 0; k < 8; ++k) {
      const double x = (k == 1 || k == 2 || k == 5 || k == 6) ? hx : -hx, y = (k == 2 || k == 3 || k == 6 || k == 7) ? hx : -hx, z = k >= 4 ? hz : -hz;
      obj += "v " + std::to_string(x) + " " + std::to_string(y) + " " + std::to_string(z) + "\n";
    }
    for (const auto& f : faces)
      obj += "f " + std::to_string(base + f[0]) + " " + std::to_string(base + (inward ? f[2] : f[1])) + " " + std::to_string(base + (inward ? f[1] : f[2])) + "\n";
  };
  box("tm", 20, 5, 0, false);
  box("box", 22, 7, 8, true);
  test::write_text(dir / "box.obj", obj);
  std::string sensor = test::kBoxSensor;
  sensor = sensor.substr(0, sensor.find("[[sources]]")) +
           "[[sources]]\nname = \"led\"\nposition_mm = [0.0, 0.0, 6.0]\ndirection = [0.0, 0.0, -1.0]\nprofile = \"cone\"\n"
           "half_angle_deg = 1.0\ncenter_nm = 250.0\nfwhm_nm = 0.0\n";
  test::write_text(dir / "sensor.toml", sensor);
  const std::string emission =
      "[photoemission]\nwork_function_eV = 4.2\nangular_distribution = \"normal\"\nquantum_yield.test_mass = 3.1e-5\nquantum_yield.housing = 1.3e-5\n"
      "[electrodes]\nbias_V = 0.7\ninjection_amplitude_V = 0.0\ntm_coupling = \"none\"\ntm_capacitance_pF = 30.0\n"
      "[sources.led]\npower_nW = 100.0\n";
  test::write_text(dir / "planar.toml", emission + "[electrons]\nelectrons = 20000\ncontrol = \"none\"\n");
  auto r = test::run("trace sensor.toml --out abs.json --photons 20000", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("field sensor.toml --order 1 --out f", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("electrons abs.json --field f.json --config planar.toml --vtm -0.8:0.2:0.8 --trajectories 0 --out e", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  int compared = 0, crossing = 0;
  for (const auto& line : test::lines(test::read_text(dir / "e" / "rates.csv"))) {
    const auto c = test::split(line, ',');
    if (c[0] == "mode") continue;
    const double rate = std::stod(c[4]), err = std::stod(c[5]), planar = std::stod(c[6]);
    EXPECT_LE(std::abs(rate - planar), 3 * err + 1e-9 * std::abs(planar)) << line;
    crossing += std::abs(planar) > 10 * err;
    ++compared;
  }
  EXPECT_EQ(compared, 2 * 9);
  EXPECT_GE(crossing, 6);  // the comparison is of rates the errors resolve
  // The plants: the planar one and the one that flies its own electrons through f.json.
  std::string field = emission;
  field.insert(field.find("[photoemission]\n") + 16, "transport = \"field\"\nfield = \"f.json\"\n");
  test::write_text(dir / "field.toml", field + "[electrons]\nelectrons = 20000\ncontrol = \"none\"\n");
  r = test::run("linearize abs.json --config planar.toml --out p.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("linearize abs.json --config field.toml --out q.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json p = json::parse(test::read_text(dir / "p.json")), q = json::parse(test::read_text(dir / "q.json"));
  const auto rates = rates_by_point(dir / "e" / "rates.csv");
  const double e_over_C_mV = 1.602176634e-19 / 30e-12 / 1e-3;
  for (const char* key : {"rho_pos_mV_per_s", "rho_neg_mV_per_s"}) {
    const double a = p.at("actuator").at(key).get<double>(), b = q.at("actuator").at(key).get<double>();
    // The rate's error at V_TM = 0 (the larger of the two modes'), as dV/dt.
    const double err = std::max(rates.at("led 0.700000 0.000000").second, rates.at("led -0.700000 0.000000").second) * e_over_C_mV;
    EXPECT_GT(a, 10 * err) << key;
    EXPECT_LE(std::abs(a - b), 3 * std::sqrt(2.0) * err) << key << " planar " << a << " field " << b;
  }
  // Each mode's equilibrium: sigma_V = sigma_rate / |d rate / d V_TM| at the root (the planar
  // plant's exact slope, A_TM C_T / e; the rate's error at the nearest traced potential).
  int equilibria = 0;
  for (std::size_t i = 0; i < p["modes"].size(); ++i) {
    const json &a = p["modes"][i], &b = q["modes"][i];
    ASSERT_EQ(a["bias_V"], b["bias_V"]);
    if (a["equilibrium_V"].is_null() || std::abs(a["equilibrium_V"].get<double>()) > 0.8) continue;
    const double v = a["equilibrium_V"].get<double>(), slope = std::abs(a["A_TM_per_s"].get<double>()) / e_over_C_mV / 1e-3;
    char key[64];
    std::snprintf(key, sizeof key, "led %f %f", a["bias_V"].get<double>(), 0.2 * std::round(v / 0.2) + 0.0);
    const double sigma_V = rates.at(key).second / slope;
    ASSERT_FALSE(b["equilibrium_V"].is_null()) << b.dump();
    EXPECT_LE(std::abs(b["equilibrium_V"].get<double>() - v), 3 * sigma_V) << key << " planar " << v << " field " << b["equilibrium_V"];
    ++equilibria;
  }
  EXPECT_GE(equilibria, 1);
  std::filesystem::remove_all(dir);
}

// Concentric spheres (the TM of radius a = 10 mm inside a housing of b = 20 mm at the bias), lit by
// a cone onto the TM's pole; every triangle of either sphere faces the other, so the planar model
// pairs all the light. With the normal law an electron leaves along its facet's normal: were the
// facets the sphere, it would move radially and cross iff its energy exceeds the barrier, the
// planar model's escape fraction F exactly. A facet's normal is off the radius by at most alpha
// (at its corners: tan alpha = circumradius / plane distance), and angular momentum then holds
// back what the radial energy alone would let cross: an electron from radius r0 with angle theta
// to the radius reaches r1 iff eps (1 - (r0/r1)^2 sin^2 theta) >= e barrier (energy and angular
// momentum, the potential a + b / r; derivation in the spheres validation). So the field's net
// rate lies between E_T F(B / (1 - s_T)) - E_H F(-B) and E_T F(B) - E_H F(-B / (1 - s_H)), with
// s_T = (a/b)^2 sin^2 alpha_TM and s_H = (b/a)^2 sin^2 alpha_housing, E_T and E_H the TM's and the
// housing's emission: checked at every V_TM and bias sign within 3 of the counts' errors (the
// planar control off), and the plant that flies its own electrons through FIELD.json
// (transport = "field", field = "f.json") gives the same rates.
TEST(CliElectrons, OnConcentricSpheresTheNormalLawFieldPlantIsThePlanarPlant) {
  const auto dir = test::temp_dir("electrons-spheres");
  const double a_mm = 10, b_mm = 20;
  const auto [v, f] = test::unit_icosphere(4);
  std::string obj;
  double sin2_alpha = 0;  // the largest facet-to-radius angle, the same for both spheres (scaled copies)
  for (const auto& t : f) {
    const Eigen::Vector3d A = v[t[0]], B = v[t[1]], C = v[t[2]];
    const Eigen::Vector3d n = (B - A).cross(C - A).normalized();
    const double d = std::abs(n.dot(A));  // the plane's distance from the centre
    for (const Eigen::Vector3d& P : {A, B, C}) {
      const double foot = (P - d * n).norm();  // the corner's distance from the foot of the normal
      sin2_alpha = std::max(sin2_alpha, foot * foot / (foot * foot + d * d));
    }
  }
  auto sphere = [&](const char* name, double r, int base, bool inward) {
    obj += std::string("o ") + name + "\n";
    for (const auto& p : v) obj += "v " + std::to_string(r * p.x()) + " " + std::to_string(r * p.y()) + " " + std::to_string(r * p.z()) + "\n";
    for (const auto& t : f)
      obj += "f " + std::to_string(base + t[0] + 1) + " " + std::to_string(base + (inward ? t[2] : t[1]) + 1) + " " +
             std::to_string(base + (inward ? t[1] : t[2]) + 1) + "\n";
  };
  sphere("tm", a_mm, 0, false);
  sphere("box", b_mm, static_cast<int>(v.size()), true);
  test::write_text(dir / "box.obj", obj);
  std::string sensor = test::kBoxSensor;
  sensor = sensor.substr(0, sensor.find("[[sources]]")) +
           "[[sources]]\nname = \"led\"\nposition_mm = [0.0, 0.0, 15.0]\ndirection = [0.0, 0.0, -1.0]\nprofile = \"cone\"\n"
           "half_angle_deg = 5.0\ncenter_nm = 250.0\nfwhm_nm = 0.0\n";
  test::write_text(dir / "sensor.toml", sensor);
  const double peak = 0.2, bias = 0.3;
  const std::string emission =
      "[photoemission]\nwork_function_eV = 4.2\npeak_fraction = 0.2\nangular_distribution = \"normal\"\nquantum_yield.test_mass = 3.1e-5\n"
      "quantum_yield.housing = 1.3e-5\n[electrodes]\nbias_V = 0.3\ninjection_amplitude_V = 0.0\ntm_coupling = \"none\"\ntm_capacitance_pF = 2.2\n"
      "[sources.led]\npower_nW = 100.0\n";
  const std::string electrons = "[electrons]\nelectrons = 50000\nseed = 4\ncontrol = \"none\"\n";
  test::write_text(dir / "planar.toml", emission + electrons);
  auto r = test::run("trace sensor.toml --out abs.json --photons 20000", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("field sensor.toml --order 1 --out f", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("electrons abs.json --field f.json --config planar.toml --vtm -0.6:0.2:0.6 --trajectories 0 --out e", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json ej = json::parse(test::read_text(dir / "e" / "electrons.json"));
  const double emitted = ej["sources"][0]["emission_e_per_s"].get<double>(), tm_share = ej["sources"][0]["tm_emission_fraction"].get<double>();
  const double E_T = emitted * tm_share, E_H = emitted * (1 - tm_share);
  ASSERT_GT(E_T, 0);
  ASSERT_GT(E_H, 0);
  // The normal law's escape over a barrier B (V) for the triangular energy law on [0, E_max] with
  // its peak at peak E_max: 1 - its CDF at e B.
  const double e_max = 1239.84198 / 250.0 - 4.2;
  auto F = [&](double B) {
    if (B <= 0) return 1.0;
    if (B >= e_max) return 0.0;
    const double p = peak * e_max;
    return B <= p ? 1 - B * B / (p * e_max) : (e_max - B) * (e_max - B) / ((e_max - p) * e_max);
  };
  const double s_T = (a_mm / b_mm) * (a_mm / b_mm) * sin2_alpha, s_H = (b_mm / a_mm) * (b_mm / a_mm) * sin2_alpha;
  int compared = 0, resolved = 0;
  for (const auto& line : test::lines(test::read_text(dir / "e" / "rates.csv"))) {
    const auto c = test::split(line, ',');
    if (c[0] == "mode") continue;
    const double V_b = std::stod(c[2]), V = std::stod(c[3]), rate = std::stod(c[4]), err = std::stod(c[5]), planar = std::stod(c[6]);
    const double B = V - V_b;  // the TM's electrons climb V_TM - V_housing
    EXPECT_NEAR(planar, E_T * F(B) - E_H * F(-B), 1e-6 * (E_T + E_H)) << line;  // the planar column is that closed form
    const double lo = E_T * F(B / (1 - s_T)) - E_H * F(-B), hi = E_T * F(B) - E_H * F(-B / (1 - s_H));
    EXPECT_GE(rate, lo - 3 * err) << line << " bracket [" << lo << ", " << hi << "]";
    EXPECT_LE(rate, hi + 3 * err) << line << " bracket [" << lo << ", " << hi << "]";
    resolved += std::abs(planar) > 10 * err;
    ++compared;
  }
  EXPECT_EQ(compared, 2 * 7);
  EXPECT_GE(resolved, 6);
  EXPECT_LT(s_H, 0.02);  // the bracket is narrow: the comparison is of the physics, not of the facets
  // The plant that flies its own electrons through f.json: its curve is those rates.
  std::string field = emission;
  field.insert(field.find("[photoemission]\n") + 16, "transport = \"field\"\nfield = \"f.json\"\n");
  test::write_text(dir / "field.toml", field + electrons);
  r = test::run("emission abs.json --config field.toml --vtm -0.6:0.2:0.6 --out em", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto traced = rates_by_point(dir / "e" / "rates.csv");
  int matched = 0;
  for (const auto& [key, rate] : curve_points(dir / "em" / "curves.csv")) {
    const auto it = traced.find(key);
    ASSERT_NE(it, traced.end()) << key;
    EXPECT_NEAR(rate, it->second.first, 1e-6 * std::abs(it->second.first) + 1e-9) << key;
    ++matched;
  }
  EXPECT_EQ(matched, 2 * 7);
  fs::remove_all(dir);
}
