// The real binary: the sanity checks on a sensor, each once triggered and once not.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include "support.hpp"

using namespace photocharge;
namespace fs = std::filesystem;

namespace {
std::string replaced(std::string s, const std::string& from, const std::string& to) {
  const auto p = s.find(from);
  EXPECT_NE(p, std::string::npos) << from;
  if (p != std::string::npos) s.replace(p, from.size(), to);
  return s;
}
fs::path sensor_dir(const std::string& tag) {
  const auto dir = test::temp_dir(tag);
  test::write_text(dir / "scene.obj", test::kCubeObj);
  test::write_text(dir / "s.toml", test::kSensor);
  return dir;
}
void expect_refused(const test::RunResult& r, const std::string& what) {
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  EXPECT_NE(r.err.find(what), std::string::npos) << r.err;
}
}  // namespace

TEST(CliChecks, TheCleanSensorDrawsNoWarning) {
  const auto dir = sensor_dir("checks-ok");
  auto r = test::run("inspect s.toml", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("warning"), std::string::npos) << r.err;
  r = test::run("trace s.toml --photons 4000 --quiet --out a.json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("warning"), std::string::npos) << r.err;
  fs::remove_all(dir);
}

TEST(CliChecks, AMeshInTheWrongUnitIsRefused) {
  const auto dir = sensor_dir("checks-unit");
  // Millimetres declared as metres: a 3 m TM.
  test::write_text(dir / "m.toml", replaced(test::kSensor, "unit = \"mm\"", "unit = \"m\""));
  expect_refused(test::run("inspect m.toml", dir), "the test mass is 3 m across (more than 1 m): is mesh.unit = \"m\" right?");
  // ... or as micrometres: a 3 um TM.
  test::write_text(dir / "u.toml", replaced(test::kSensor, "unit = \"mm\"", "unit = \"um\""));
  expect_refused(test::run("inspect u.toml", dir), "(less than 1 mm)");
  // Centimetres: a 3 cm TM is plausible (with the source moved out of it, between TM and plate).
  test::write_text(dir / "c.toml", replaced(replaced(test::kSensor, "unit = \"mm\"", "unit = \"cm\""), "position_mm = [0.0, 0.0, 2.5]",
                                            "position_mm = [0.0, 0.0, 25.0]"));
  auto r = test::run("inspect c.toml", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  fs::remove_all(dir);
}

TEST(CliChecks, ASourceInsideTheTestMassIsRefusedAndOneOutsideTheHousingWarned) {
  const auto dir = sensor_dir("checks-src");
  test::write_text(dir / "in.toml", replaced(test::kSensor, "position_mm = [0.0, 0.0, 2.5]", "position_mm = [0.5, 0.2, -0.3]"));
  expect_refused(test::run("inspect in.toml", dir), "source 'led' sits inside the test mass");
  test::write_text(dir / "far.toml", replaced(test::kSensor, "position_mm = [0.0, 0.0, 2.5]", "position_mm = [0.0, 0.0, 250.0]"));
  auto r = test::run("inspect far.toml", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: source 'led' lies outside the housing's bounding box"), std::string::npos) << r.err;
  // Just behind the plate (within half the housing's size of its box): no warning.
  test::write_text(dir / "near.toml", replaced(test::kSensor, "position_mm = [0.0, 0.0, 2.5]", "position_mm = [0.0, 0.0, 3.1]"));
  r = test::run("inspect near.toml", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(r.err.find("bounding box"), std::string::npos) << r.err;
  fs::remove_all(dir);
}

TEST(CliChecks, OverlappingNamePatternsAreRefusedAnExactNameIsNot) {
  const auto dir = sensor_dir("checks-names");
  const std::string plate = "[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nelectrode = \"bias_pos\"\nmaterial = \"gold\"\n";
  const std::string two = "[[surfaces]]\nname = \"pl*\"\nbody = \"housing\"\nmaterial = \"gold\"\n\n"
                          "[[surfaces]]\nname = \"pla*\"\nbody = \"housing\"\nelectrode = \"bias_pos\"\nmaterial = \"gold\"\n";
  test::write_text(dir / "two.toml", replaced(test::kSensor, plate, two));
  expect_refused(test::run("inspect two.toml", dir), "surface patterns 'pl*' and 'pla*' both match mesh part 'plate'");
  // An exact entry next to a pattern is not ambiguous.
  test::write_text(dir / "exact.toml", replaced(test::kSensor, plate, plate + "\n[[surfaces]]\nname = \"pl*\"\nbody = \"housing\"\nmaterial = \"gold\"\n"));
  const auto r = test::run("inspect exact.toml", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  fs::remove_all(dir);
}

TEST(CliChecks, ASourceThatLightsOneBodyOnlyIsWarned) {
  const auto dir = sensor_dir("checks-one");
  // A black plate (no reflection) and the LED aimed at it: all the light ends on the housing.
  std::string s = replaced(test::kSensor, "direction = [0.0, 0.0, -1.0]", "direction = [0.0, 0.0, 1.0]");
  s = replaced(s, "[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nelectrode = \"bias_pos\"\nmaterial = \"gold\"\n",
               "[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nelectrode = \"bias_pos\"\nmaterial = \"black\"\n");
  s += "\n[materials.black]\nreflection = \"constant\"\nreflectance = 0.0\n";
  test::write_text(dir / "one.toml", s);
  auto r = test::run("trace one.toml --photons 4000 --quiet --out a.json", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: source 'led' lights only the housing"), std::string::npos) << r.err;
  // inspect's quick probe says it before any trace.
  r = test::run("inspect one.toml", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: probe: source 'led' lights only the housing"), std::string::npos) << r.err;
  // A source aimed out of the sensor hits nothing.
  test::write_text(dir / "out.toml", replaced(replaced(test::kSensor, "position_mm = [0.0, 0.0, 2.5]", "position_mm = [0.0, 0.0, 4.0]"),
                                              "direction = [0.0, 0.0, -1.0]", "direction = [0.0, 0.0, 1.0]"));
  r = test::run("inspect out.toml", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: probe: source 'led' hits no geometry"), std::string::npos) << r.err;
  fs::remove_all(dir);
}

TEST(CliChecks, ATestMassMeshThatDoesNotFollowTheElectrodesIsWarned) {
  const auto dir = test::temp_dir("checks-pairs");
  // The plate split at x = 0.5 mm into two electrodes; the TM's top face is two triangles
  // spanning the split, so each faces both electrodes.
  std::string obj = test::kCubeObj;
  obj = obj.substr(0, obj.find("o plate"));
  obj += "o plate_a\nv -3 -3 3\nv 0.5 -3 3\nv 0.5 3 3\nv -3 3 3\nf 9 11 10\nf 9 12 11\n"
         "o plate_b\nv 0.5 -3 3\nv 3 -3 3\nv 3 3 3\nv 0.5 3 3\nf 13 15 14\nf 13 16 15\n";
  test::write_text(dir / "scene.obj", obj);
  std::string s = test::kSensor;
  s.replace(s.find("name = \"plate\""), 14, "name = \"plate_*\"");
  test::write_text(dir / "s.toml", s);
  const auto r = test::run("inspect s.toml", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_NE(r.err.find("warning: pair 'plate_a': 100 % of its TM area lies on triangles that also face a neighbouring electrode"),
            std::string::npos)
      << r.err;
  fs::remove_all(dir);
}

namespace {
using test::box_in_box_obj;
using test::kBoxSensor;

/// Every subcommand that reads a sensor refuses `sensor` (in dir, its mesh box.obj) with `what`,
/// writing nothing; `table` is an ABS.json of a good sensor for `map`.
void expect_refused_everywhere(const fs::path& dir, const std::string& sensor, const std::string& what) {
  test::write_text(dir / "study.toml", "[geometry]\nsensor = \"" + sensor + "\"\n[trace]\nphotons = 2000\n");
  for (const std::string cmd : {"inspect " + sensor, "trace " + sensor + " --photons 2000 --quiet --out t.json",
                                "capacitance " + sensor + " --quiet --out c.json", "map good.json --sensor " + sensor + " --out m",
                                "field " + sensor + " --out fl", std::string("run study.toml --out r")}) {
    SCOPED_TRACE(cmd);
    const auto r = test::run(cmd, dir);
    expect_refused(r, what);
    EXPECT_EQ(r.err.rfind("photocharge: error: " + sensor + ":", 0), 0u) << r.err;
    for (const char* out : {"t.json", "c.json", "m", "r", "fl.json", "fl.vtu"}) EXPECT_FALSE(fs::exists(dir / out)) << out;
  }
}

fs::path box_dir(const std::string& tag) {
  const auto dir = test::temp_dir(tag);
  test::write_text(dir / "box.obj", box_in_box_obj(10, 0, 14));
  test::write_text(dir / "good.toml", kBoxSensor);
  const auto r = test::run("trace good.toml --photons 2000 --quiet --out good.json", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  return dir;
}

/// The same sensor, without its source, on another mesh file.
void write_variant(const fs::path& dir, const std::string& name, const std::string& obj) {
  test::write_text(dir / (name + ".obj"), obj);
  const std::string s = replaced(kBoxSensor, "file = \"box.obj\"", "file = \"" + name + ".obj\"");
  test::write_text(dir / (name + ".toml"), s.substr(0, s.find("[[sources]]")));
}
}  // namespace

TEST(CliChecks, ATestMassFreeInItsHousingPassesEveryCheck) {
  const auto dir = box_dir("checks-fit-ok");
  // 4 mm gaps; and a TM 0.9 mm from the +x wall.
  write_variant(dir, "near", box_in_box_obj(10, 3.1, 14));
  for (const char* s : {"good.toml", "near.toml"}) {
    SCOPED_TRACE(s);
    auto r = test::run(std::string("inspect ") + s + " --json", dir);
    ASSERT_EQ(r.exit_code, 0) << r.err;
    r = test::run(std::string("map good.json --sensor ") + s + " --out m_" + s, dir);
    // The map re-traces the table's photons on the sensor: only good.toml is its mesh.
    if (std::string(s) == "good.toml") EXPECT_EQ(r.exit_code, 0) << r.err;
  }
  auto r = test::run("capacitance near.toml --quiet --target-stderr 0.05 --out c.json", dir);
  EXPECT_EQ(r.exit_code, 0) << r.err;
  fs::remove_all(dir);
}

TEST(CliChecks, ATestMassTouchingTheHousingIsRefusedByEverySubcommand) {
  const auto dir = box_dir("checks-touch");
  // The TM's +x face 0.5 um from the +x wall.
  write_variant(dir, "touch", box_in_box_obj(10, 3.9995, 14));
  expect_refused_everywhere(dir, "touch.toml", "touches the housing: their closest approach is 0.5 um, less than 1 um");
  fs::remove_all(dir);
}

TEST(CliChecks, ATestMassThroughTheHousingIsRefusedByEverySubcommand) {
  const auto dir = box_dir("checks-cross");
  // Shifted 6 mm: the TM pierces the +x wall (and one flush with the wall crosses it too).
  write_variant(dir, "cross", box_in_box_obj(10, 6, 14));
  expect_refused_everywhere(dir, "cross.toml", "TM triangles cross housing triangles");
  write_variant(dir, "flush", box_in_box_obj(10, 4, 14));
  expect_refused(test::run("inspect flush.toml", dir), "TM triangles cross housing triangles");
  // A 65 mm TM in a 60 mm cavity (the walls wholly inside its faces' box), and one shifted
  // to pierce the +x wall.
  write_variant(dir, "big", box_in_box_obj(32.5, 0, 30));
  expect_refused(test::run("inspect big.toml", dir), "the housing (60 x 60 x 60 mm) lies inside the test mass (65 x 65 x 65 mm)");
  write_variant(dir, "bigx", box_in_box_obj(32.5, 40, 30));
  expect_refused(test::run("inspect bigx.toml", dir), "TM triangles cross housing triangles");
  fs::remove_all(dir);
}

TEST(CliChecks, AHousingInsideTheTestMassIsRefusedByEverySubcommand) {
  const auto dir = box_dir("checks-inside");
  write_variant(dir, "inside", box_in_box_obj(14, 0, 10));
  expect_refused_everywhere(dir, "inside.toml", "the housing (20 x 20 x 20 mm) lies inside the test mass (28 x 28 x 28 mm)");
  fs::remove_all(dir);
}

TEST(CliChecks, ATestMassThatFacesNoHousingSurfaceIsRefusedByEverySubcommand) {
  const auto dir = box_dir("checks-nopairs");
  // A plate beside the TM, out of every face's line of sight.
  std::string obj = box_in_box_obj(10, 0, 14);
  obj = obj.substr(0, obj.find("o box")) + "o box\nv 15 -3 12\nv 21 -3 12\nv 21 3 12\nv 15 3 12\nf 9 10 11\nf 9 11 12\n";
  write_variant(dir, "aside", obj);
  expect_refused_everywhere(dir, "aside.toml", "the test mass faces no housing surface (0 pairs)");
  fs::remove_all(dir);
}

TEST(CliChecks, ATestMassOutsideOneMillimetreToOneMetreIsRefusedByEverySubcommand) {
  const auto dir = box_dir("checks-scale");
  // The millimetre mesh declared in metres, the source moved with it: a 20 m TM.
  test::write_text(dir / "m.toml", replaced(replaced(kBoxSensor, "unit = \"mm\"", "unit = \"m\""), "[0.0, 0.0, 12.5]", "[0.0, 0.0, 12500.0]"));
  expect_refused_everywhere(dir, "m.toml", "the test mass is 20 m across (more than 1 m)");
  // ... or in micrometres, and without sources: a 20 um TM.
  std::string um = replaced(kBoxSensor, "unit = \"mm\"", "unit = \"um\"");
  test::write_text(dir / "u.toml", um.substr(0, um.find("[[sources]]")));
  expect_refused_everywhere(dir, "u.toml", "(less than 1 mm)");
  fs::remove_all(dir);
}

TEST(CliChecks, EmissionAndLinearizeRefuseATableWithoutPairsOrWithAGapUnderOneMicrometre) {
  const auto dir = box_dir("checks-table");
  test::write_text(dir / "em.toml", "[electrodes]\nbias_V = 1.0\n[sources.led]\npower_nW = 20.0\n");
  std::string t = test::read_text(dir / "good.json");
  auto r = test::run("emission good.json --config em.toml --out e", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  auto j = nlohmann::json::parse(t);
  ASSERT_FALSE(j["pairs"].empty());
  j["pairs"][0]["gap_m"] = 5e-7;
  test::write_text(dir / "gap.json", j.dump());
  for (const char* cmd : {"emission gap.json --config em.toml --out e2", "linearize gap.json --config em.toml --out l.json"}) {
    SCOPED_TRACE(cmd);
    r = test::run(cmd, dir);
    expect_refused(r, "gap_m: must be in [1e-6, 1000] m");
  }
  EXPECT_FALSE(fs::exists(dir / "e2"));
  EXPECT_FALSE(fs::exists(dir / "l.json"));
  fs::remove_all(dir);
}

TEST(CliChecks, ATestMassWithAClosedShellInsideIsRefusedByEverySubcommand) {
  const auto dir = box_dir("checks-hollow");
  // A second closed, outward-wound "tm" object 2 mm inside the TM: one part of two shells.
  const auto renumbered = [](const std::string& text, int by) {  // faces' vertex numbers + by
    std::string out;
    for (const auto& l : test::lines(text)) {
      if (l.rfind("f ", 0) != 0) {
        out += l + "\n";
        continue;
      }
      std::istringstream in(l.substr(2));
      int a = 0, b = 0, c = 0;
      in >> a >> b >> c;
      out += "f " + std::to_string(a + by) + " " + std::to_string(b + by) + " " + std::to_string(c + by) + "\n";
    }
    return out;
  };
  const std::string obj = box_in_box_obj(10, 0, 14), core = box_in_box_obj(2, 0, 14);
  const std::string tm = obj.substr(0, obj.find("o box")), housing = obj.substr(obj.find("o box"));
  write_variant(dir, "hollow", tm + renumbered(core.substr(0, core.find("o box")), 8) + renumbered(housing, 8));
  expect_refused_everywhere(dir, "hollow.toml", "the test mass is 2 separate closed shells");
  fs::remove_all(dir);
}

TEST(CliChecks, AFieldWhoseTwoResolutionsDisagreeIsRefusedNotReported) {
  // A 20 mm TM in an 18 m housing: the gap's default mesh size (half the smallest gap, 4.5 m)
  // cannot resolve the TM; the two resolutions' C_T differ by tens of percent.
  const auto dir = box_dir("checks-unresolved");
  write_variant(dir, "far", box_in_box_obj(10, 0, 9000));
  auto r = test::run("field far.toml --out f", dir);
  expect_refused(r, "the field is not resolved: C_T = ");
  EXPECT_NE(r.err.find("more than 10 % apart"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(dir / "f.json"));
  // A mesh size below its range is named as itself, not as the rims' size derived from it.
  r = test::run("field good.toml --max-edge-mm 0.0001 --out f", dir);
  expect_refused(r, "--max-edge-mm must be at least 1/1000 of the smallest TM-housing gap");
  // The resolved box: its field is written.
  r = test::run("field good.toml --out f", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  fs::remove_all(dir);
}
