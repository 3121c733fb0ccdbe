// The real binary: `geometry` and `inspect`, and every class of bad input they must reject with one
// line "photocharge: error: file:line:col: what" and exit status 2.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>
#include <regex>

#include "support.hpp"

using namespace photocharge;

namespace {
const char* kCubeObj =
    "o tm\nv -1.5 -1.5 -1.5\nv 1.5 -1.5 -1.5\nv 1.5 1.5 -1.5\nv -1.5 1.5 -1.5\nv -1.5 -1.5 1.5\nv 1.5 -1.5 1.5\nv 1.5 1.5 1.5\nv -1.5 1.5 1.5\n"
    "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\nf 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n"
    "o plate\nv -3 -3 3\nv 3 -3 3\nv 3 3 3\nv -3 3 3\nf 9 11 10\nf 9 12 11\n";

const char* kGoodSensor =
    "[mesh]\nfile = \"scene.obj\"\nunit = \"mm\"\n\n"
    "[materials.gold]\nreflection = \"fresnel\"\noptical_constants = \"Au-JC1972\"\n\n"
    "[[surfaces]]\nname = \"tm\"\nbody = \"test_mass\"\nmaterial = \"gold\"\n\n"
    "[[surfaces]]\nname = \"plate\"\nbody = \"housing\"\nelectrode = \"bias_pos\"\nmaterial = \"gold\"\n";

struct BadCase {
  const char* name;
  std::string sensor;  // SENSOR.toml text
  int line;            // expected error line (0: any)
  const char* what;    // expected fragment
};

std::string replace(std::string s, const std::string& from, const std::string& to) {
  const auto p = s.find(from);
  if (p != std::string::npos) s.replace(p, from.size(), to);
  return s;
}

void expect_one_line_error(const test::RunResult& r, const std::string& file, int line, const std::string& what) {
  EXPECT_EQ(r.exit_code, 2) << r.err;
  EXPECT_EQ(test::line_count(r.err), 1) << r.err;
  const std::string prefix = "photocharge: error: " + file + ":" + (line > 0 ? std::to_string(line) + ":" : "");
  EXPECT_EQ(r.err.rfind(prefix, 0), 0u) << r.err;
  EXPECT_NE(r.err.find(what), std::string::npos) << r.err;
}
}  // namespace

TEST(CliGeometry, GeneratesAndInspectsTheDefaultSensor) {
  const auto dir = test::temp_dir("cli-geom");
  auto r = test::run("geometry --out d", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  ASSERT_TRUE(std::filesystem::exists(dir / "d/sensor.toml"));
  ASSERT_TRUE(std::filesystem::exists(dir / "d/sensor.obj"));
  r = test::run("inspect d/sensor.toml --json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["pairs"].size(), 24u);
  EXPECT_EQ(j["surfaces"].size(), 31u);  // TM + 18 electrodes + 6 walls + 6 groove sets
  EXPECT_GT(j["capacitance_pF"].get<double>(), 30.0);
  EXPECT_LT(j["capacitance_pF"].get<double>(), 38.0);
  EXPECT_TRUE(j["checks"]["test_mass_closed"].get<bool>());
  EXPECT_EQ(j["checks"]["self_intersections"].get<int>(), 0);
  EXPECT_EQ(j["checks"]["degenerate_triangles"].get<int>(), 0);
  EXPECT_EQ(j["checks"]["non_manifold_edges"].get<int>(), 0);
  for (const auto& s : j["surfaces"]) {
    EXPECT_TRUE(s.contains("name") && s.contains("body") && s.contains("electrode") && s.contains("material") &&
                s.contains("triangles") && s.contains("area_m2"));
  }
  r = test::run("inspect d/sensor.toml", dir);
  ASSERT_EQ(r.exit_code, 0);
  EXPECT_NE(r.out.find("24 pairs"), std::string::npos);
  std::filesystem::remove_all(dir);
}

TEST(CliGeometry, PrintDefaultConfigRoundTrips) {
  const auto dir = test::temp_dir("cli-grs");
  auto r = test::run("geometry --print-default-config > grs.toml", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  r = test::run("geometry --config grs.toml --out a && '" PHOTOCHARGE_BIN "' geometry --out b", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  EXPECT_EQ(test::read_text(dir / "a/sensor.toml"), test::read_text(dir / "b/sensor.toml"));
  EXPECT_EQ(test::read_text(dir / "a/sensor.obj"), test::read_text(dir / "b/sensor.obj"));
  std::filesystem::remove_all(dir);
}

TEST(CliGeometry, GoodHandWrittenSensorInspects) {
  const auto dir = test::temp_dir("cli-good");
  test::write_text(dir / "scene.obj", kCubeObj);
  test::write_text(dir / "s.toml", kGoodSensor);
  const auto r = test::run("inspect s.toml --json", dir);
  ASSERT_EQ(r.exit_code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  ASSERT_EQ(j["pairs"].size(), 1u);  // only the TM's top face sees the plate
  EXPECT_NEAR(j["pairs"][0]["tm_area_m2"].get<double>(), 9e-6, 1e-15);
  EXPECT_NEAR(j["pairs"][0]["gap_m"].get<double>(), 1.5e-3, 1e-15);
  // Both plate triangles' centroids (at x, y = +-1 mm) lie over the TM: the whole plate takes part.
  EXPECT_NEAR(j["pairs"][0]["housing_area_m2"].get<double>(), 36e-6, 1e-15);
  std::filesystem::remove_all(dir);
}

TEST(CliGeometry, BadSensorFilesGiveOneLineAndExit2) {
  const std::string g = kGoodSensor;
  const std::vector<BadCase> cases = {
      {"unknown key", replace(g, "unit = \"mm\"\n", "unit = \"mm\"\ncolour = 3\n"), 4, "unknown key 'mesh.colour'"},
      {"wrong type", replace(g, "unit = \"mm\"", "unit = 3"), 3, "expected a string"},
      {"unknown unit", replace(g, "unit = \"mm\"", "unit = \"furlong\""), 3, "unknown unit"},
      {"unnamed part", replace(g, "name = \"plate\"", "name = \"plates\""), 2, "mesh part 'plate' is not named"},
      {"two test masses", replace(g, "body = \"housing\"", "body = \"test_mass\""), 0, "second test_mass"},
      {"unreadable mesh", replace(g, "scene.obj", "missing.obj"), 2, "missing.obj: cannot open file"},
      {"no material", replace(g, "electrode = \"bias_pos\"\nmaterial = \"gold\"", "electrode = \"bias_pos\""), 0, "has no material"},
      {"NaN", g + "\n[[sources]]\nname = \"s\"\nposition_mm = [0.0, nan, 0.0]\ndirection = [0.0, 0.0, 1.0]\n", 0, "must be finite"},
      {"zero direction", g + "\n[[sources]]\nname = \"s\"\nposition_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 0.0]\n", 0, "zero-length direction"},
      {"negative fwhm", g + "\n[[sources]]\nname = \"s\"\nposition_mm = [0.0, 0.0, 0.0]\ndirection = [0.0, 0.0, 1.0]\nfwhm_nm = -1.0\n", 0, "fwhm_nm"},
      {"bad role", replace(g, "bias_pos", "bias_up"), 0, "unknown electrode role"},
      {"syntax", replace(g, "[mesh]", "[mesh"), 1, "1:6: Error while parsing table header: expected ']'"},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const auto dir = test::temp_dir("cli-bad");
    test::write_text(dir / "scene.obj", kCubeObj);
    test::write_text(dir / "s.toml", c.sensor);
    const auto r = test::run("inspect s.toml", dir);
    expect_one_line_error(r, "s.toml", c.line, c.what);
    EXPECT_TRUE(std::regex_search(r.err, std::regex("^photocharge: error: s\\.toml:[0-9]+:[0-9]+: "))) << r.err;
    std::filesystem::remove_all(dir);
  }
}

TEST(CliGeometry, BadGrsConfigsGiveOneLineAndExit2) {
  const std::vector<std::pair<std::string, std::string>> cases = {
      {"[gaps]\nx_mm = -1.0\n", "must be positive"},
      {"[gaps]\nx_mm = 4.0\nw_mm = 1.0\n", "unknown key 'gaps.w_mm'"},
      {"[[electrodes]]\nname = \"a\"\nface = \"+z\"\ncenter_mm = [0.0, 0.0]\nsize_mm = [10.0, 10.0]\n"
       "[[electrodes]]\nname = \"b\"\nface = \"+z\"\ncenter_mm = [5.0, 0.0]\nsize_mm = [10.0, 10.0]\n", "overlap"},
      {"[[electrodes]]\nname = \"a\"\nface = \"+z\"\ncenter_mm = [25.0, 0.0]\nsize_mm = [10.0, 10.0]\n", "leaves its +z wall"},
      {"[[electrodes]]\nname = \"a\"\nface = \"+w\"\ncenter_mm = [0.0, 0.0]\nsize_mm = [10.0, 10.0]\n", "unknown face"},
  };
  for (const auto& [text, what] : cases) {
    SCOPED_TRACE(text);
    const auto dir = test::temp_dir("cli-badgrs");
    test::write_text(dir / "grs.toml", text);
    const auto r = test::run("geometry --config grs.toml --out d", dir);
    EXPECT_EQ(r.exit_code, 2) << r.err;
    EXPECT_EQ(test::line_count(r.err), 1) << r.err;
    EXPECT_EQ(r.err.rfind("photocharge: error: grs.toml:", 0), 0u) << r.err;
    EXPECT_NE(r.err.find(what), std::string::npos) << r.err;
    EXPECT_FALSE(std::filesystem::exists(dir / "d/sensor.toml"));
    std::filesystem::remove_all(dir);
  }
}

TEST(CliGeometry, UsageErrorsExit2) {
  const auto dir = test::temp_dir("cli-usage");
  EXPECT_EQ(test::run("", dir).exit_code, 2);
  EXPECT_EQ(test::run("frobnicate", dir).exit_code, 2);
  EXPECT_EQ(test::run("inspect", dir).exit_code, 2);
  EXPECT_EQ(test::run("geometry --help", dir).exit_code, 0);
  std::filesystem::remove_all(dir);
}
