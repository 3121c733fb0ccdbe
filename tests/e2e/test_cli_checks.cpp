// The real binary: the sanity checks on a sensor, each once triggered and once not.
#include <gtest/gtest.h>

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
