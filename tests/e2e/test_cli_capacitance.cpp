// The real binary: `photocharge capacitance` on the default sensor and on bad inputs; `inspect
// --capacitance`.
#include <gtest/gtest.h>

#include <cmath>
#include <nlohmann/json.hpp>

#include "support.hpp"

using namespace photocharge;
using nlohmann::json;
namespace fs = std::filesystem;

namespace {
/// The numbers of a CAP.json: everything but the wall time and the thread count.
json numbers(json j) {
  j["provenance"].erase("wall_s");
  j["provenance"].erase("threads");
  j["method"].erase("wall_s");
  j["method"].erase("threads");
  return j;
}

using test::kCubeObj;
using test::kSensor;
}  // namespace

TEST(CliCapacitance, DefaultSensorSumRuleFringeFieldsAndThreadIndependence) {
  const auto dir = test::temp_dir("cap");
  ASSERT_EQ(test::run("geometry --out sensor", dir).exit_code, 0);
  auto r = test::run("capacitance sensor/sensor.toml --target-stderr 0.01 --threads 1 --out a.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("C_T = "), std::string::npos) << r.err;
  r = test::run("capacitance sensor/sensor.toml --target-stderr 0.01 --threads 2 --out b.json --json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json a = json::parse(test::read_text(dir / "a.json")), b = json::parse(test::read_text(dir / "b.json"));
  EXPECT_EQ(numbers(a), numbers(b));  // bit-identical numbers for 1 and 2 threads
  EXPECT_EQ(json::parse(r.out), b);   // --json prints the file
  EXPECT_EQ(a["format"], "photocharge.capacitance/1");
  const double ct = a["C_T_pF"], se = a["C_T_stderr_pF"];
  EXPECT_LT(se / ct, 0.01);
  // The default, the mid-gap surface with the plates' potential along the walk, against the
  // uniform surface: the same C_T within 3 combined sigma, with a per-walk relative error of at
  // most 0.85 (the uniform surface's is about 1.5 on this sensor).
  EXPECT_EQ(a["method"]["gauss_surface"], "mid-gap");
  r = test::run("capacitance sensor/sensor.toml --target-stderr 0.01 --gauss-surface uniform --out u.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json u = json::parse(test::read_text(dir / "u.json"));
  EXPECT_EQ(u["method"]["gauss_surface"], "uniform");
  EXPECT_NEAR(u["C_T_pF"].get<double>(), ct, 3 * std::hypot(se, u["C_T_stderr_pF"].get<double>()));
  auto per_walk = [](const json& j) { return j["C_T_stderr_pF"].get<double>() / j["C_T_pF"].get<double>() * std::sqrt(j["method"]["walks"].get<double>()); };
  EXPECT_LT(per_walk(a), 0.85) << per_walk(a);
  EXPECT_GT(per_walk(u), 1.2) << per_walk(u);
  // Fringe fields: more than the parallel-plate sum; LPF's published 34.2 pF is of this order.
  EXPECT_GT(ct, a["parallel_plate_pF"].get<double>() + 3 * se);
  EXPECT_GT(ct, 30.0);
  EXPECT_LT(ct, 40.0);
  // One entry per housing surface (all but the TM), the parallel plate beside the paired ones.
  const json inspect = json::parse(test::run("inspect sensor/sensor.toml --json", dir).out);
  EXPECT_EQ(a["surfaces"].size(), inspect["surfaces"].size() - 1);
  double sum = 0;
  int paired = 0;
  for (const auto& s : a["surfaces"]) {
    sum += s["C_pF"].get<double>();
    if (!s["parallel_plate_pF"].is_null()) ++paired;
  }
  EXPECT_EQ(paired, static_cast<int>(inspect["pairs"].size()));
  EXPECT_NEAR(sum, a["sum_rule"]["housing_sum_pF"].get<double>(), 1e-9 * ct);
  // The sum rule: the housing carries C_T but for the little that leaks out of the LED ports.
  const json& rule = a["sum_rule"];
  EXPECT_LT(std::abs(rule["difference_sigma"].get<double>()), 4.0);
  EXPECT_LT(rule["outside_pF"].get<double>(), 1e-3 * ct);
  EXPECT_EQ(a["provenance"]["mesh_sha256"], inspect["mesh_sha256"]);
  // Another seed: different walks, the same capacitance within the errors.
  ASSERT_EQ(test::run("capacitance sensor/sensor.toml --target-stderr 0.01 --seed 9 --out c.json", dir).exit_code, 0);
  const json c = json::parse(test::read_text(dir / "c.json"));
  EXPECT_NE(c["C_T_pF"], a["C_T_pF"]);
  EXPECT_NEAR(c["C_T_pF"].get<double>(), ct, 4 * std::hypot(se, c["C_T_stderr_pF"].get<double>()));
  // inspect shows it next to the parallel-plate estimate.
  r = test::run("inspect sensor/sensor.toml --capacitance a.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.out.find("field capacitance C_T"), std::string::npos) << r.out;
  fs::remove_all(dir);
}

TEST(CliCapacitance, BadInputsGiveOneLineAndExit2) {
  const auto dir = test::temp_dir("cap-bad");
  test::write_text(dir / "scene.obj", kCubeObj);
  test::write_text(dir / "s.toml", kSensor);
  for (const char* bad : {"0", "-0.01", "nan", "inf", "0.9"}) {
    SCOPED_TRACE(bad);
    const auto r = test::run(std::string("capacitance s.toml --target-stderr ") + bad + " --out c.json", dir);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_FALSE(fs::exists(dir / "c.json"));
  }
  for (const char* bad : {"midgap", "", "uniform;rm"}) {
    SCOPED_TRACE(bad);
    const auto r = test::run(std::string("capacitance s.toml --gauss-surface '") + bad + "' --out c.json", dir);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_NE(r.err.find("--gauss-surface"), std::string::npos) << r.err;
    EXPECT_FALSE(fs::exists(dir / "c.json"));
  }
  // A TM under a single plate is not enclosed: the open-domain mode computes it and says so.
  auto r = test::run("capacitance s.toml --target-stderr 0.05 --out c.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("does not enclose it"), std::string::npos) << r.err;
  const json c = json::parse(test::read_text(dir / "c.json"));
  EXPECT_GT(c["sum_rule"]["outside_pF"].get<double>(), 0.1 * c["C_T_pF"].get<double>());
  EXPECT_FALSE(c["sum_rule"]["enclosed"].get<bool>());
  fs::remove_all(dir / "c.json");
  // An open TM is refused.
  std::string obj = kCubeObj;
  obj.erase(obj.find("f 4 5 8\n"), 8);
  test::write_text(dir / "scene.obj", obj);
  r = test::run("capacitance s.toml --out c.json", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(test::line_count(r.err), 2) << r.err;  // the mesh check's warning, then the error
  EXPECT_NE(r.err.find("error: "), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("not closed"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "c.json"));
  fs::remove_all(dir);
}

TEST(CliCapacitance, EmissionTakesCTAndTheCouplingsFromTheSensor) {
  const auto dir = test::temp_dir("cap-em");
  ASSERT_EQ(test::run("geometry --out sensor", dir).exit_code, 0);
  ASSERT_EQ(test::run("capacitance sensor/sensor.toml --target-stderr 0.01 --quiet --out cap.json", dir).exit_code, 0);
  ASSERT_EQ(test::run("trace sensor/sensor.toml --photons 20000 --quiet --out abs.json", dir).exit_code, 0);
  const json cap = json::parse(test::read_text(dir / "cap.json"));
  const std::string paper = test::read_text(PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml");
  // No pinned C_T, the physical coupling: C_T and the couplings come from CAP.json.
  std::string free = paper;
  free.erase(free.find("tm_capacitance_pF"), free.find('\n', free.find("tm_capacitance_pF")) - free.find("tm_capacitance_pF") + 1);
  free.replace(free.find("tm_coupling = \"none\""), 20, "tm_coupling = \"capacitive\"");
  test::write_text(dir / "free.toml", free);
  auto r = test::run("linearize abs.json --config free.toml --capacitance cap.json --out plant.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("warning"), std::string::npos) << r.err;
  const json plant = json::parse(test::read_text(dir / "plant.json"));
  EXPECT_NEAR(plant["capacitance_pF"].get<double>(), cap["C_T_pF"].get<double>(), 1e-9);
  const json& k = plant["tm_coupling"];
  EXPECT_EQ(k["mode"], "capacitive");
  EXPECT_EQ(k["C_T_source"], "field solution");
  EXPECT_EQ(k["coupling_source"], "field solution");
  // kappa_injection = sum of the injection electrodes' C_k / C_T, from the file.
  double inj = 0, pos = 0, neg = 0;
  for (const auto& s : cap["surfaces"]) {
    if (s["electrode"] == "injection") inj += s["C_pF"].get<double>();
    if (s["electrode"] == "bias_pos") pos += s["C_pF"].get<double>();
    if (s["electrode"] == "bias_neg") neg += s["C_pF"].get<double>();
  }
  // The fractions of one solution sum to at most 1: when the couplings' sum exceeds C_T within
  // the walk's statistics, they are fractions of that sum.
  double sum = 0;
  for (const auto& s : cap["surfaces"]) sum += std::max(0.0, s["C_pF"].get<double>());
  const double ct = std::max(cap["C_T_pF"].get<double>(), sum);
  EXPECT_NEAR(k["kappa_injection"].get<double>(), inj / ct, 1e-9);
  EXPECT_NEAR(k["offset_V_per_bias_V"].get<double>(), (pos - neg) / ct, 1e-9);
  EXPECT_NEAR(k["ac_amplitude_V"].get<double>(), 5.0 * inj / ct, 1e-9);
  // The paper's configuration pins LPF's 34.2 pF and the seed's decoupled TM.
  r = test::run("linearize abs.json --config " PHOTOCHARGE_SOURCE_DIR "/examples/emission-paper.toml --capacitance cap.json --out p2.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const json p2 = json::parse(test::read_text(dir / "p2.json"));
  EXPECT_EQ(p2["capacitance_pF"], 34.2);
  EXPECT_EQ(p2["tm_coupling"]["mode"], "none");
  EXPECT_EQ(p2["tm_coupling"]["offset_V_per_bias_V"], 0.0);
  // A pinned C_T 30 % from the sensor's: a warning naming both numbers.
  std::string far = paper;
  far.replace(far.find("34.2"), 4, "25.0");
  test::write_text(dir / "far.toml", far);
  r = test::run("linearize abs.json --config far.toml --capacitance cap.json --out p3.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: far.toml pins tm_capacitance_pF = 25 pF"), std::string::npos) << r.err;
  char ctext[32];
  std::snprintf(ctext, sizeof ctext, "%.4g", cap["C_T_pF"].get<double>());
  EXPECT_NE(r.err.find(ctext), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("more than three standard errors"), std::string::npos) << r.err;
  // The threshold is the sensor's own uncertainty: a pin 2 standard errors off is the sensor's
  // C_T, one 4 off is not.
  const double c_t = cap["C_T_pF"].get<double>(), se = cap["C_T_stderr_pF"].get<double>();
  for (const auto& [n_sigma, warned] : {std::pair{2.0, false}, std::pair{4.0, true}}) {
    std::string pin = paper;
    char v[32];
    std::snprintf(v, sizeof v, "%.9g", c_t + n_sigma * se);
    pin.replace(pin.find("34.2"), 4, v);
    test::write_text(dir / "pin.toml", pin);
    r = test::run("linearize abs.json --config pin.toml --capacitance cap.json --out p5.json", dir);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    EXPECT_EQ(r.err.find("pin.toml pins tm_capacitance_pF") != std::string::npos, warned) << n_sigma << ": " << r.err;
    std::filesystem::remove(dir / "p5.json");
  }
  // The old hand-typed switch is refused with a pointer to the new one.
  test::write_text(dir / "old.toml", paper + "\n");
  std::string old = paper;
  old.replace(old.find("tm_coupling = \"none\""), 20, "tm_ac_coupling = true");
  test::write_text(dir / "old.toml", old);
  r = test::run("linearize abs.json --config old.toml --out p4.json", dir);
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_NE(r.err.find("replaced by tm_coupling"), std::string::npos) << r.err;
  fs::remove_all(dir);
}
